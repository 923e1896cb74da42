"""Argument values of the ``warpmorph`` command: numbers checked as they are parsed, and negative numbers kept
as values (``--t -0.5,0,1``)."""

import argparse
import math
import re


def int_at_least(minimum, maximum=None):
    """An argparse type: a whole number in [minimum, maximum]."""
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a whole number >= {minimum}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(f"must be <= {maximum}, got {value}")
        return value

    return parse


def output_path(text):
    """An argparse type: a path to write to, not empty (``--out=`` or ``--out ""``: else
    a bare "No such file or directory: ''")."""
    if not text:
        raise argparse.ArgumentTypeError("is empty: give a file or directory to write")
    return text


#: The most frames one run may ask for (--frames, --gif-frames): checked before any time is made.
MAX_FRAMES = 10_000_000

frame_count = int_at_least(1, MAX_FRAMES)


def _finite(text, not_a_number, not_finite):
    """float(text), finite; ArgumentTypeError with one of the two messages otherwise."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(not_a_number) from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(not_finite)
    return value


def finite_float(text):
    return _finite(text, f"must be a number, got {text!r}", f"must be finite, got {text!r}")


def positive_float(text):
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def weight_float(maximum):
    """An argparse type: a finite number in [0, maximum]."""

    def parse(text):
        value = finite_float(text)
        if not 0.0 <= value <= maximum:
            raise argparse.ArgumentTypeError(f"must be in [0, {maximum:g}], got {text!r}")
        return value

    return parse


def unit_float(text):
    value = finite_float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(
            f"must be in [0, 1], got {text!r} (the quality numbers compare against rest lengths blended "
            f"between the two meshes, which are not defined past them)"
        )
    return value


def parse_times(text):
    """``"0.25,0.5"`` -> ``[0.25, 0.5]``; every value finite (ArgumentTypeError otherwise)."""
    parts = [p.strip() for p in str(text).split(",")]
    if not parts or any(p == "" for p in parts):
        raise argparse.ArgumentTypeError(f"must be comma-separated numbers such as 0.25,0.5, got {text!r}")
    return [_finite(p, f"{p!r} is not a number (in {text!r})", f"{p!r} is not finite (in {text!r})") for p in parts]


#: Options that take numbers: a value with a minus sign ("--t -0.5,0,1") is
#: theirs, not an option (and a negative count gets the count's own message).
_NUMBER_OPTIONS = ("--t", "--times", "--azimuth", "--elevation", "--anchor", "--frames", "--gif-frames", "--size",
                   "--fps")
_LOOKS_NEGATIVE = re.compile(r"^-(\d|\.\d|inf|nan)", re.IGNORECASE)


def join_negative_values(argv):
    """``--t -0.5,0,1`` -> ``--t=-0.5,0,1``: argparse would take the value for an option."""
    out = []
    argv = list(argv)
    i = 0
    while i < len(argv):
        arg = argv[i]
        if arg in _NUMBER_OPTIONS and i + 1 < len(argv) and _LOOKS_NEGATIVE.match(argv[i + 1]):
            out.append(f"{arg}={argv[i + 1]}")
            i += 2
            continue
        if arg == "--":
            out += argv[i:]
            break
        out.append(arg)
        i += 1
    return out
