"""The ``warpmorph`` command: morph mesh files into frames, animations, pictures and numbers.

Sub-commands: ``morph`` (frame files or one animation file), ``render``
(side-by-side GIF or PNG strip), ``demo`` (the built-in horse), ``info``
(checks and quality numbers). Run ``warpmorph CMD --help`` for the options of
each. This module parses, reports progress and prints; the work is the
library's.

How a run ends: 0 done; 2 an error, one line ``warpmorph: error: ...`` on
stderr (``--debug`` adds the traceback); 128 + the signal number when
stopped by SIGINT (130, Ctrl-C), SIGTERM (143) or SIGHUP (129), one line on
stderr, no partial output file left; 141 (128 + SIGPIPE), silently, when
stdout is closed early (``warpmorph info ... | head -3``).
"""

import argparse
import math
import os
import re
import signal
import sys
import threading
import time
import traceback
import warnings

from .. import __version__
from ..errors import InvertedFacesWarning, MeshError
from .stops import (
    EXIT_PIPE_CLOSED,
    StdoutClosed,
    Stopped,
    StopSignals,
    print_line,
    stdout_to_devnull,
    stop_message,
)

# numpy, Warp, trimesh and the morph modules are imported once the signal
# handlers are in place (see main): together they take about 2 s to load.

EXIT_ERROR = 2

DEFAULT_GIF_FRAMES = 24
DEFAULT_STRIP_TIMES = (0.0, 0.25, 0.5, 0.75, 1.0)
DEMO_FILE_FRAMES = 8
DEMO_GIF_FRAMES = 16
DEMO_GIF_HEIGHT = 200
DEMO_GIF_NAME = "horse-morph.gif"
DEMO_FRAMES_DIR = "frames"

FRAME_FORMATS = ("obj", "ply", "glb")
#: ``--out`` suffixes that mean one animation file, and the format each writes.
ANIMATION_SUFFIXES = {".glb": "glb", ".usd": "usd", ".usda": "usd", ".usdc": "usd", ".npz": "npz"}
DEFAULT_FPS = 24.0

#: ``render`` limits. A panel is drawn at twice its size (about 450 bytes of
#: working memory per pixel of height squared, measured), and every picture of
#: a GIF is kept until it is encoded (4 bytes a pixel, panels up to 2.5 times
#: as wide as high).
MAX_PICTURE_HEIGHT = 2048
MAX_PICTURE_PIXELS = 200_000_000

#: Say that Warp is compiling when loading the kernels takes longer than this
#: (from the cache it takes milliseconds).
COMPILE_NOTE_AFTER_S = 1.0


_stop = StopSignals()


def _say(args, *parts):
    if not getattr(args, "quiet", False):
        print_line(*parts)


def _warn(message):
    print(f"warpmorph: warning: {message}", file=sys.stderr, flush=True)


# -- argument parsing ------------------------------------------------------


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line and exits 2."""

    def error(self, message):
        self.exit(EXIT_ERROR, f"warpmorph: error: {message} (see '{self.prog} --help')\n")


def _int_at_least(minimum, maximum=None):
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


_frame_count = _int_at_least(1)


def _finite_float(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def _positive_float(text):
    value = _finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def _unit_float(text):
    value = _finite_float(text)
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
    values = []
    for p in parts:
        try:
            value = float(p)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{p!r} is not a number (in {text!r})") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{p!r} is not finite (in {text!r})")
        values.append(value)
    return values


#: Options that take numbers: a value with a minus sign ("--t -0.5,0,1") is
#: theirs, not an option (and a negative count gets the count's own message).
_NUMBER_OPTIONS = ("--t", "--times", "--azimuth", "--elevation", "--anchor", "--frames", "--gif-frames", "--size",
                   "--fps")
_LOOKS_NEGATIVE = re.compile(r"^-(\d|\.\d)")


def _join_negative_values(argv):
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


def _add_times(p, what, default_help):
    """``--frames N`` or ``--t T1,T2,...``, not both."""
    group = p.add_mutually_exclusive_group()
    group.add_argument("--frames", type=_frame_count, default=None, metavar="N",
                       help=f"number of {what}, t evenly spaced from the first key time to the last "
                            f"(0 to 1 unless --times) inclusive; N = 1 gives the first ({default_help})")
    group.add_argument("--t", type=parse_times, default=None, metavar="T1,T2,...",
                       help="exactly these times instead of --frames, e.g. 0.25,0.5 or --t -0.5,0,1 "
                            "(two meshes: t outside [0, 1] goes on past the source or target; "
                            "a key sequence holds its end poses)")


def _add_keys(p):
    p.add_argument("--times", type=parse_times, default=None, metavar="T0,T1,...",
                   help="the time of each mesh file, strictly increasing, e.g. 0,1,3 for three files "
                        "(default: evenly spaced from 0 to 1); makes a keyframe sequence "
                        "(warpmorph.KeyframeMorph), held at its end poses outside the key times")
    p.add_argument("--timing", choices=("linear", "ease"), default=None,
                   help="how time runs between two keys: linear (default; the velocity jumps at a key) or "
                        "ease (slows into each key and out again, no jerk); makes a keyframe sequence")


def _arap_parent():
    p = _Parser(add_help=False)
    g = p.add_argument_group("ARAP options (not with --method linear)")
    g.add_argument("--anchor", type=_int_at_least(0), default=None, metavar="V",
                   help="vertex that moves on its straight line; every other connected piece is anchored "
                        "at its lowest vertex (default: 0)")
    g.add_argument("--area-weighted", action="store_true",
                   help="weight each face by its source area, so fine and coarse parts of a mesh count "
                        "alike (default: every face counts the same)")
    g.add_argument("--no-consistent-rotations", dest="consistent_rotations", action="store_false",
                   help="every face takes the short arc of its rotation (the paper's plain form) instead of "
                        "the branch its neighbours agree on")
    g.add_argument("--system", choices=("reduced", "full"), default=None,
                   help="reduced (default: extra vertices eliminated, n x n) or full (the paper's literal "
                        "(n + f) x (n + f) system); the frames agree to round-off")
    return p


def build_parser():
    """The argparse parser of the ``warpmorph`` command."""
    common = _Parser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the full traceback when something fails")

    device = _Parser(add_help=False)
    device.add_argument("--device", default=None, metavar="DEV",
                        help="Warp device for the ARAP per-face kernels: cpu, cuda:0, ... "
                             "(default: Warp's default device)")

    quiet = _Parser(add_help=False)
    quiet.add_argument("-q", "--quiet", action="store_true",
                       help="no progress bar, no notes and no summary (the bar is also off when stderr is "
                            "not a terminal)")

    camera = _Parser(add_help=False)
    camera.add_argument("--up", default="y", metavar="AXIS",
                        help="world axis drawn upwards: x, y, z, -x, -y or -z (default: y)")
    camera.add_argument("--azimuth", type=_finite_float, default=30.0, metavar="DEG",
                        help="turn the camera about the up axis, degrees (default: 30)")
    camera.add_argument("--elevation", type=_finite_float, default=12.0, metavar="DEG",
                        help="raise the camera above the horizon, degrees (default: 12)")

    arap = _arap_parent()

    parser = _Parser(
        prog="warpmorph",
        description="Morph between conforming triangle meshes (same faces, same vertex order): "
                    "linear or as-rigid-as-possible (ARAP).",
        epilog="Run 'warpmorph CMD --help' for the options of each command. Exit status: 0 done, 2 error, "
               "130/143/129 stopped by SIGINT/SIGTERM/SIGHUP, 141 stdout closed.",
        parents=[common],
    )
    parser.add_argument("--version", action="version", version=f"warpmorph {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="CMD", parser_class=_Parser)
    sub.required = True

    meshes_help = ("two or more mesh files (OBJ, PLY, OFF, STL, GLB, ...) with the same faces and vertex "
                   "order: SRC TGT, or SRC KEY ... TGT for a keyframe sequence (keys at evenly spaced t "
                   "from 0 to 1 unless --times)")

    p = sub.add_parser(
        "morph", parents=[common, device, quiet, arap],
        help="write the frames of a morph: one mesh file per frame, or one animation file",
        description="Write the frames of a morph from SRC to TGT, with the faces and vertex order of SRC. "
                    "--out DIR: one mesh file per frame, DIR/frame_0000.EXT ... DIR/frame_{N-1}.EXT "
                    "(--format obj, ply or glb). --out FILE.glb, FILE.usd (.usda, .usdc) or FILE.npz: "
                    "one animation file holding every frame (the suffix decides: an --out ending in "
                    ".glb is one animated glTF, never a directory). Every file is written under a "
                    "temporary name and renamed when complete.",
    )
    p.add_argument("meshes", nargs="+", metavar="MESH", help=meshes_help)
    p.add_argument("--out", required=True, metavar="DIR|FILE",
                   help="output directory (created if missing) for frame files, or an animation file "
                        "ending in .glb, .usd, .usda, .usdc or .npz")
    _add_times(p, "frames", "default: 24")
    _add_keys(p)
    p.add_argument("--method", choices=("arap", "linear"), default="arap", help="interpolation (default: arap)")
    p.add_argument("--format", choices=FRAME_FORMATS + ("usd", "npz"), default=None, type=str.lower,
                   help="with --out DIR: the frame file format, obj (default), ply or glb (ply and glb "
                        "store float32). With an animation --out it may repeat what the suffix says: "
                        "glb (morph targets played by a glTF animation, float32), usd (time-sampled "
                        "points; needs pip install \"warpmorph[usd]\") or npz (arrays frames (k, n, 3) "
                        "float64, times, faces, fps)")
    p.add_argument("--fps", type=_positive_float, default=None,
                   help=f"frames per second of an animation file (default: {DEFAULT_FPS:g}); frame i plays "
                        f"at i / fps seconds")
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty DIR (frame_NNNN.obj|ply|glb files already there, and "
                        "temporary files an interrupted run left, are removed first), or replace an "
                        "existing animation file")
    p.set_defaults(func=cmd_morph)

    p = sub.add_parser(
        "render", parents=[common, device, quiet, camera, arap],
        help="draw linear and ARAP side by side: an animated GIF or a PNG strip",
        description="Draw the morph headless, under one camera fitted to every frame. FILE.gif: an "
                    "animation, linear left and ARAP right. FILE.png: a strip, linear on top and ARAP "
                    "below, one column per t. An existing FILE is replaced (atomically).",
    )
    p.add_argument("meshes", nargs="+", metavar="MESH", help=meshes_help)
    p.add_argument("--out", required=True, metavar="FILE", help="output picture, .gif or .png")
    _add_times(p, "times", f"default: {DEFAULT_GIF_FRAMES} for a GIF, {len(DEFAULT_STRIP_TIMES)} "
                           f"(0, .25, .5, .75, 1) for a PNG")
    _add_keys(p)
    p.add_argument("--method", choices=("linear", "arap", "both"), default="both",
                   help="what to draw: both side by side (default), or one method alone")
    p.add_argument("--size", type=_int_at_least(16, MAX_PICTURE_HEIGHT), default=None, metavar="PX",
                   help=f"height of one picture in pixels, 16 to {MAX_PICTURE_HEIGHT} (default: 320 for a GIF, "
                        f"240 for a PNG); the width follows the mesh's shape. Pictures times size is "
                        f"bounded too: at most {MAX_PICTURE_PIXELS // 10**6} million pixels in all")
    p.add_argument("--fps", type=_positive_float, default=12.0, help="GIF frames per second (default: 12)")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser(
        "demo", parents=[common, device, quiet],
        help="morph the built-in horse: frames and a side-by-side GIF",
        description=f"Morph the built-in horse (gallop-0001 to gallop-0012, 8431 vertices) with ARAP: "
                    f"writes DIR/{DEMO_FRAMES_DIR}/frame_0000.obj ... and DIR/{DEMO_GIF_NAME} (linear and "
                    f"ARAP side by side), and prints where they are and how long a frame took. "
                    f"Re-running over its own earlier output is fine; a DIR holding anything else "
                    f"is refused unless --force.",
    )
    p.add_argument("--out", default="warpmorph-demo", metavar="DIR",
                   help="output directory (default: ./warpmorph-demo)")
    p.add_argument("--frames", type=_frame_count, default=DEMO_FILE_FRAMES, metavar="N",
                   help=f"frame files to write (default: {DEMO_FILE_FRAMES})")
    p.add_argument("--gif-frames", type=_frame_count, default=DEMO_GIF_FRAMES, metavar="N",
                   help=f"GIF frames (default: {DEMO_GIF_FRAMES})")
    p.add_argument("--force", action="store_true", help="write into a DIR that holds other files")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser(
        "info", parents=[common, device, arap],
        help="check two meshes and print their quality numbers",
        description="Check that SRC and TGT conform and print vertices, faces, components, degenerate "
                    "and inverted faces, the largest per-face rotation, and the edge-length error "
                    "(against linearly blended rest lengths) and enclosed volume of linear and ARAP at t.",
    )
    p.add_argument("meshes", nargs=2, metavar="MESH", help="the source and target mesh files")
    p.add_argument("--t", type=_unit_float, default=0.5, metavar="T",
                   help="time to measure at, in [0, 1] (default: 0.5)")
    p.set_defaults(func=cmd_info, method="both")
    return parser


# -- shared pieces ---------------------------------------------------------


def _progress(total, args, desc):
    """A tqdm bar on stderr when it is a terminal and not --quiet; else a do-nothing stand-in."""
    if getattr(args, "quiet", False) or not sys.stderr.isatty():
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", desc=desc, file=sys.stderr, leave=False, dynamic_ncols=True)


class _NoBar:
    def update(self, n=1):
        pass

    def close(self):
        pass


def _import_library():
    """Load numpy, Warp, trimesh and the morph modules (the slow part of starting)."""
    import numpy  # noqa: F401

    from .. import (
        arap,  # noqa: F401
        )


def load_poses(paths):
    """Read two or more conforming mesh files.

    Returns
    -------
    poses : list of (n, 3) float64, one per file
    faces : (f, 3) int32, from the first file
    """
    from ..io.meshes import load_pair

    if len(paths) < 2:
        raise ValueError(f"need at least two mesh files (SRC TGT), got {len(paths)}")
    poses = []
    faces = None
    for other in paths[1:]:
        src, tgt, faces = load_pair(paths[0], other)
        if not poses:
            poses.append(src)
        poses.append(tgt)
        _stop.check()
    return poses, faces


def _arap_options(args):
    """The ARAPMorph options given on the command line (those left out keep the library's defaults)."""
    options = {}
    if args.device is not None:
        options["device"] = args.device
    if getattr(args, "anchor", None) is not None:
        options["anchor"] = args.anchor
    if getattr(args, "system", None) is not None:
        options["system"] = args.system
    if getattr(args, "area_weighted", False):
        options["area_weighted"] = True
    if not getattr(args, "consistent_rotations", True):
        options["consistent_rotations"] = False
    return options


def _check_method_options(args):
    """ARAP options with --method linear are a usage error, not silently ignored."""
    if args.method != "linear":
        return
    given = [flag for flag, on in (("--anchor", args.anchor is not None), ("--area-weighted", args.area_weighted),
                                   ("--no-consistent-rotations", not args.consistent_rotations),
                                   ("--system", args.system is not None)) if on]
    if given:
        raise ValueError(f"{', '.join(given)} {'applies' if len(given) == 1 else 'apply'} to ARAP, "
                         f"not to --method linear")


def _is_sequence(args, poses):
    return len(poses) > 2 or getattr(args, "times", None) is not None or getattr(args, "timing", None) is not None


def build_morph(method, poses, faces, args):
    """The library morph the command line asks for.

    Two poses: :class:`LinearMorph` or :class:`ARAPMorph`. More, or
    ``--times`` / ``--timing``: :class:`KeyframeMorph` with that method.
    """
    from ..arap import ARAPMorph
    from ..keyframes import KeyframeMorph
    from ..linear import LinearMorph

    options = _arap_options(args) if method == "arap" else {}
    if not _is_sequence(args, poses):
        if method == "linear":
            return LinearMorph(poses[0], poses[1], faces)
        return ARAPMorph(poses[0], poses[1], faces, **options)
    return KeyframeMorph(poses, faces, times=_key_times(args, len(poses)), timing=args.timing or "linear",
                         method=method, **options)


def _key_times(args, k):
    import numpy as np

    if getattr(args, "times", None) is not None:
        return np.asarray(args.times, dtype=np.float64)
    return np.linspace(0.0, 1.0, k)


def _build_quietly(method, poses, faces, args):
    """build_morph with inverted-face warnings printed as one line each."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", InvertedFacesWarning)
        morph = build_morph(method, poses, faces, args)
    for w in caught:
        if issubclass(w.category, InvertedFacesWarning):
            _warn(str(w.message))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    _stop.check()
    return morph


def _load_kernels(args):
    """Compile (first run) or load Warp's kernels before anything is timed.

    Returns the seconds it took when that was long enough to be a compile
    (a note says so on stderr while it runs), else None.
    """
    from ..arap import load_kernels
    from ..runtime import kernel_cache_dir

    noted = []

    def note():
        noted.append(True)
        if not getattr(args, "quiet", False):
            print(f"warpmorph: compiling kernels, once (first run; they are then cached in {kernel_cache_dir()}) ...",
                  file=sys.stderr, flush=True)

    timer = threading.Timer(COMPILE_NOTE_AFTER_S, note)
    timer.daemon = True
    timer.start()
    try:
        seconds = load_kernels(args.device)
    finally:
        timer.cancel()
    _stop.check()
    return seconds if noted else None


def _compile_note(compiled):
    return "" if compiled is None else f" (not counted: {compiled:.1f} s compiling kernels, once)"


def _times(args, default_count, key_range=(0.0, 1.0)):
    import numpy as np

    if args.t is not None:
        return np.asarray(args.t, dtype=np.float64)
    n = args.frames if args.frames is not None else default_count
    return np.linspace(key_range[0], key_range[1], n)


def _key_range(args):
    times = getattr(args, "times", None)
    return (0.0, 1.0) if times is None else (times[0], times[-1])


def _write_morph_frames(morph, times, faces, out, file_format, args, desc="writing frames", chunk=16):
    """Compute frames in chunks and write them; returns (paths, compute seconds, write seconds)."""
    from ..io.frames import write_frames

    bar = _progress(len(times), args, desc)
    compute = write = 0.0
    paths = []
    try:
        for start in range(0, len(times), chunk):
            ts = times[start:start + chunk]
            t0 = time.perf_counter()
            frames = morph.batch(ts)
            t1 = time.perf_counter()
            paths += write_frames(out, frames, faces, file_format, times=ts, start=start,
                                  on_frame=lambda _path: bar.update(1))
            t2 = time.perf_counter()
            compute += t1 - t0
            write += t2 - t1
            _stop.check()
    finally:
        bar.close()
    return paths, compute, write


def _span(paths):
    names = [os.path.basename(p) for p in paths]
    folder = os.path.dirname(paths[0]) if paths else "."
    return os.path.join(folder, names[0]) + (f" ... {names[-1]}" if len(names) > 1 else "")


def _output_kind(args):
    """("animation", fmt) for an --out ending in an animation suffix, else ("frames", fmt)."""
    suffix = os.path.splitext(args.out.rstrip("/\\"))[1].lower()
    if suffix in ANIMATION_SUFFIXES and not args.out.endswith(("/", os.sep)):
        fmt = ANIMATION_SUFFIXES[suffix]
        if args.format is not None and args.format != fmt:
            fix = (f"for one {args.format} file per frame give --out a directory" if args.format in FRAME_FORMATS
                   else f"end --out in {_suffixes(args.format)} for a {args.format} file")
            raise ValueError(f"--out {args.out} names one {fmt} animation file (by its suffix) but --format is "
                             f"{args.format}; {fix}")
        return "animation", fmt
    fmt = args.format or "obj"
    if fmt not in FRAME_FORMATS:
        raise ValueError(f"--format {fmt} writes one animation file: give --out a name ending in {_suffixes(fmt)}")
    if args.fps is not None:
        raise ValueError("--fps applies to an animation file (--out FILE.glb, .usd or .npz), "
                         "not to one file per frame")
    return "frames", fmt


def _suffixes(fmt):
    return " or ".join(s for s, f in ANIMATION_SUFFIXES.items() if f == fmt)


def _check_animation_path(path, fmt, force):
    from ..io.animation import animation_format

    animation_format(path, fmt)  # e.g. usd-core missing: say so before the work
    if os.path.isdir(path):
        raise FileExistsError(f"{path} is a directory; an animation --out is a file (or give --format obj|ply|glb "
                              f"for one file per frame)")
    if os.path.exists(path) and not force:
        raise FileExistsError(f"{path} exists; pass --force to replace it")


# -- commands --------------------------------------------------------------


def cmd_morph(args):
    """``warpmorph morph``: frame files or one animation file."""
    from ..io.frames import check_directory, prepare_directory

    kind, fmt = _output_kind(args)
    _check_method_options(args)
    times = _times(args, 24, _key_range(args))
    poses, faces = load_poses(args.meshes)
    if kind == "frames":
        check_directory(args.out, args.force)  # before the (possibly long) set-up
    else:
        _check_animation_path(args.out, fmt, args.force)
    compiled = _load_kernels(args) if args.method == "arap" else None
    t0 = time.perf_counter()
    morph = _build_quietly(args.method, poses, faces, args)
    setup = time.perf_counter() - t0
    if kind == "frames":
        prepare_directory(args.out, args.force)
        paths, compute, write = _write_morph_frames(morph, times, faces, args.out, fmt, args)
        k = len(paths)
        _say(args, f"wrote {k} frame{'s' * (k != 1)}: {_span(paths)}")
    else:
        k, compute, write = _write_animation(morph, times, poses[0].shape[0], faces, args, fmt)
        _say(args, f"wrote {args.out}: {k} frame{'s' * (k != 1)}, {fmt}, {args.fps or DEFAULT_FPS:g} fps, "
                   f"{os.path.getsize(args.out) / 1024:.0f} KiB")
    _say(args, f"{args.method}: setup {setup:.2f} s, {1e3 * compute / k:.1f} ms per frame to compute, "
               f"{1e3 * write / k:.1f} ms per frame to write ({fmt}){_compile_note(compiled)}")
    return 0


def _write_animation(morph, times, n_vertices, faces, args, fmt, chunk=16):
    """Every frame, then one animation file; returns (frames, compute seconds, write seconds)."""
    import numpy as np

    from ..io.animation import write_animation

    parent = os.path.dirname(os.path.abspath(args.out))
    os.makedirs(parent, exist_ok=True)
    t0 = time.perf_counter()
    frames = np.empty((len(times), n_vertices, 3))
    bar = _progress(len(times), args, "computing")
    try:
        for start in range(0, len(times), chunk):
            frames[start:start + chunk] = morph.batch(times[start:start + chunk])
            bar.update(len(times[start:start + chunk]))
            _stop.check()
    finally:
        bar.close()
    t1 = time.perf_counter()
    bar = _progress(len(times), args, f"writing {fmt}")
    try:
        write_animation(args.out, frames, faces, times, fps=args.fps or DEFAULT_FPS, file_format=fmt,
                        on_frame=lambda _i: bar.update(1))
    finally:
        bar.close()
    _stop.check()
    return len(times), t1 - t0, time.perf_counter() - t1


def _check_picture(args, times, methods):
    ext = os.path.splitext(args.out)[1].lower()
    if ext not in (".gif", ".png"):
        raise ValueError(f"--out must end in .gif or .png, got {args.out!r}")
    height = args.size or (320 if ext == ".gif" else 240)
    # widest panels: 2.5 times their height (render.fit_camera)
    pixels = len(times) * len(methods) * 2.5 * height * height
    if pixels > MAX_PICTURE_PIXELS:
        raise ValueError(f"{len(times)} times x {len(methods)} method{'s' * (len(methods) > 1)} at --size {height} "
                         f"is up to {pixels / 1e6:.0f} million pixels, more than the {MAX_PICTURE_PIXELS // 10**6} "
                         f"million render draws: use fewer --frames or a smaller --size")
    return ext, height


def cmd_render(args):
    """``warpmorph render``: a side-by-side GIF or a PNG strip."""
    from ..io import render

    methods = ("linear", "arap") if args.method == "both" else (args.method,)
    _check_method_options(args)
    if os.path.splitext(args.out)[1].lower() == ".png" and args.t is None and args.frames is None:
        import numpy as np

        lo, hi = _key_range(args)
        times = lo + (hi - lo) * np.asarray(DEFAULT_STRIP_TIMES)
    else:
        times = _times(args, DEFAULT_GIF_FRAMES, _key_range(args))
    ext, height = _check_picture(args, times, methods)
    render.parse_axis(args.up)  # fail on a bad --up before the work
    camera = {"up": args.up, "azimuth": args.azimuth, "elevation": args.elevation}
    poses, faces = load_poses(args.meshes)
    if "arap" in methods:
        _load_kernels(args)
    frames = {}
    for method in methods:
        frames[method] = _build_quietly(method, poses, faces, args).batch(times)
    _stop.check()
    parent = os.path.dirname(os.path.abspath(args.out))
    os.makedirs(parent, exist_ok=True)
    t0 = time.perf_counter()
    if ext == ".gif":
        bar = _progress(len(times), args, "drawing")
        try:
            size = render.write_gif(args.out, frames, faces, times, height, args.fps,
                                    on_frame=lambda: bar.update(1), **camera)
        finally:
            bar.close()
    else:
        size = render.write_strip(args.out, frames, faces, times, height, **camera)
    elapsed = time.perf_counter() - t0
    _say(args, f"wrote {args.out} ({len(times)} time{'s' * (len(times) != 1)}, {size / 1024:.0f} KiB, "
               f"drawn in {elapsed:.1f} s)")
    return 0


def _demo_directory_ok(out):
    """True when ``out`` is missing, empty, or holds only an earlier demo's output."""
    from ..io.frames import existing_frames, leftover_temporary_frames

    if not os.path.exists(out):
        return True
    if not os.path.isdir(out):
        return False
    for name in os.listdir(out):
        full = os.path.join(out, name)
        if name == DEMO_GIF_NAME and os.path.isfile(full):
            continue
        if name == DEMO_FRAMES_DIR and os.path.isdir(full):
            if set(os.listdir(full)) <= set(existing_frames(full) + leftover_temporary_frames(full)):
                continue
        return False
    return True


def cmd_demo(args):
    """``warpmorph demo``: the built-in horse, frames and a GIF."""
    import numpy as np

    from ..arap import ARAPMorph
    from ..io import render
    from ..io.datasets import horse_pair
    from ..io.frames import prepare_directory
    from ..linear import LinearMorph

    out = args.out
    if not args.force and not _demo_directory_ok(out):
        raise FileExistsError(
            f"{out} holds files that are not an earlier demo's output; pass --force or choose another --out"
        )
    frames_dir = os.path.join(out, DEMO_FRAMES_DIR)
    src, tgt, faces = horse_pair()
    compiled = _load_kernels(args)
    t0 = time.perf_counter()
    arap = ARAPMorph(src, tgt, faces, device=args.device)
    setup = time.perf_counter() - t0
    prepare_directory(frames_dir, force=True)
    times = np.linspace(0.0, 1.0, args.frames)
    paths, compute, write = _write_morph_frames(arap, times, faces, frames_dir, "obj", args)
    k = len(paths)

    gif_times = np.linspace(0.0, 1.0, args.gif_frames)
    t1 = time.perf_counter()
    frames = {"linear": LinearMorph(src, tgt, faces).batch(gif_times), "arap": arap.batch(gif_times)}
    gif_path = os.path.join(out, DEMO_GIF_NAME)
    bar = _progress(len(gif_times), args, "drawing")
    try:
        size = render.write_gif(gif_path, frames, faces, gif_times, DEMO_GIF_HEIGHT, fps=10,
                                on_frame=lambda: bar.update(1))
    finally:
        bar.close()
    drawn = time.perf_counter() - t1

    _say(args, f"horse gallop-0001 -> gallop-0012: {src.shape[0]} vertices, {faces.shape[0]} faces")
    _say(args, f"frames: {k} OBJ files, {_span(paths)}")
    _say(args, f"gif:    {gif_path} ({args.gif_frames} frames, linear left, ARAP right, {size / 1024:.0f} KiB)")
    _say(args, f"ARAP setup {setup:.2f} s (factorise once); one frame took {1e3 * compute / k:.1f} ms to compute "
               f"and {1e3 * write / k:.1f} ms to write; the GIF took {drawn:.1f} s to draw{_compile_note(compiled)}")
    return 0


def _pct(x):
    return f"{100 * x:.3g} %"


def _listing(indices, limit=10):
    if len(indices) == 0:
        return "none"
    shown = ", ".join(str(int(j)) for j in indices[:limit])
    return f"{len(indices)}, first: {shown}" + (" ..." if len(indices) > limit else "")


def _capped_volume(points, faces):
    """Enclosed volume with holes capped, or None where it has none (see quality.enclosed_volume)."""
    from ..quality import enclosed_volume

    try:
        return enclosed_volume(points, faces, cap_holes=True)
    except ValueError:
        return None


def cmd_info(args):
    """``warpmorph info``: checks and quality numbers."""
    import numpy as np

    from ..arap import ARAPMorph
    from ..io.meshes import load_pair
    from ..mesh_checks import degenerate_faces
    from ..quality import boundary_edges, frame_quality, hole_count, is_closed
    from ..setup.topology import face_components

    path_a, path_b = args.meshes
    src, tgt, faces = load_pair(path_a, path_b, allow_degenerate=True)  # degenerate faces are reported here
    t = args.t
    print_line(f"source:      {path_a}")
    print_line(f"target:      {path_b}")
    print_line("conform:     yes (same faces, same vertex order)")
    print_line(f"vertices:    {src.shape[0]}")
    print_line(f"faces:       {faces.shape[0]}")
    _, n_components = face_components(faces, src.shape[0])
    print_line(f"components:  {n_components}")
    end_volumes = [_capped_volume(p, faces) for p in (src, tgt)]
    has_volume = end_volumes[0] is not None
    if is_closed(faces):
        print_line("closed:      yes")
    elif has_volume:
        holes = hole_count(faces)
        print_line(f"closed:      no, {holes} hole{'s' * (holes != 1)} ({len(boundary_edges(faces))} boundary edges); "
               f"volumes below cap each hole with a fan from the mean of its boundary vertices")
    else:
        print_line("closed:      no (inconsistent orientation or non-manifold edges: no enclosed volume)")
    degenerate = 0
    for name, pts in (("source", src), ("target", tgt)):
        bad = degenerate_faces(pts, faces)
        degenerate += bad.size
        print_line(f"degenerate faces ({name}): {_listing(bad)}")

    arap = None
    arap_note = None
    if not degenerate:
        _load_kernels(args)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", InvertedFacesWarning)
            arap = ARAPMorph(src, tgt, faces, **_arap_options(args))
        _stop.check()
    else:
        arap_note = "ARAP cannot morph zero-area or collinear faces"
    if arap is not None:
        inv = arap.inverted_faces
        print_line(f"inverted faces (det < 0 from source to target): {_listing(inv) if inv.size else 0}")
        folded, robust = arap.folded_faces, arap.robust_faces
        print_line(f"folded faces (folded over between source and target): {_listing(folded) if folded.size else 0}")
        print_line(f"robust faces (folded, thin or stretched: transform blended linearly, weight lowered): "
                   f"{_listing(robust) if robust.size else 0}")
        angles = arap.rotation_angles
        j = int(np.argmax(angles))
        print_line(f"largest per-face rotation: {np.degrees(angles[j]):.1f} deg ({angles[j]:.3f} rad) at face {j}; "
               f"median {np.degrees(np.median(angles)):.1f} deg")
    else:
        print_line("inverted faces, rotations: not available (ARAP cannot be built)")

    rows = [("linear", (1.0 - t) * src + t * tgt)]  # LinearMorph's frame; it would refuse degenerate faces
    if arap is not None:
        rows.append(("arap", arap(t)))
    print_line()
    print_line(f"quality at t = {t:g}: edge length error |l - L| / L against blended rest lengths "
           f"L = (1-t) l0 + t l1" + (", enclosed volume" if has_volume else ""))
    header = f"  {'method':<8}{'mean':>12}{'p99':>12}{'max':>12}"
    if has_volume:
        header += f"{'volume':>14}{'vs blend':>10}"
    print_line(header)
    blend_volume = None
    if has_volume:
        blend_volume = (1.0 - t) * end_volumes[0] + t * end_volumes[1]
    notes = []
    for name, frame in rows:
        try:
            q = frame_quality(frame, src, tgt, faces, t)
        except ValueError as exc:  # e.g. an edge of zero length in both meshes
            print_line(f"  {name:<8}{'n/a':>12}{'n/a':>12}{'n/a':>12}")
            notes.append(f"{name}: {exc}")
            continue
        stats = q["edge_error"]
        line = f"  {name:<8}{_pct(stats.mean):>12}{_pct(stats.p99):>12}{_pct(stats.max):>12}"
        if has_volume and q["volume"] is not None:
            change = (q["volume"] - blend_volume) / abs(blend_volume) if blend_volume else float("nan")
            line += f"{q['volume']:>14.6g}{100 * change:>+9.2f}%"
        print_line(line)
    if has_volume:
        print_line(f"  (volume: source {end_volumes[0]:.6g}, target {end_volumes[1]:.6g}, "
               f"blend {blend_volume:.6g}; cubic units of the files)")
    for note in notes:
        print_line(f"  n/a: {note}")
    if arap is None:
        print_line(f"  arap: skipped, {arap_note}")
    return 0


# -- entry point -----------------------------------------------------------


def _one_line(exc):
    text = str(exc) or type(exc).__name__
    if isinstance(exc, OSError) and exc.filename and exc.strerror:
        text = f"{exc.filename}: {exc.strerror}"
    return " ".join(text.split())


def _run(args):
    debug = getattr(args, "debug", False)
    try:
        _import_library()
        _stop.check()
        if getattr(args, "device", None) is not None:
            from ..runtime import resolve_device

            resolve_device(args.device)  # a bad --device is an error for either method
        code = int(args.func(args) or 0)
        _stop.check()
        try:
            sys.stdout.flush()
        except BrokenPipeError:
            raise StdoutClosed from None
        return code
    except BaseException as exc:
        if isinstance(exc, SystemExit):
            raise
        if _stop.received is not None or isinstance(exc, (KeyboardInterrupt, Stopped)):
            # a stop, even one a library swallowed and turned into some other error
            signum = _stop.received or getattr(exc, "signum", signal.SIGINT)
            if debug:
                traceback.print_exc()
            print(stop_message(signum), file=sys.stderr, flush=True)
            return 128 + int(signum)
        if isinstance(exc, StdoutClosed):
            stdout_to_devnull()
            return EXIT_PIPE_CLOSED
        if isinstance(exc, (MeshError, ValueError, OSError)):
            if debug:
                traceback.print_exc()
            print(f"warpmorph: error: {_one_line(exc)}", file=sys.stderr, flush=True)
            return EXIT_ERROR
        raise


def main(argv=None):
    """Run the ``warpmorph`` command; returns the exit status (see the module docstring).

    Parameters
    ----------
    argv : list of str or None, the arguments after the program name (None: ``sys.argv[1:]``)
    """
    global _stop
    parser = build_parser()
    argv = _join_negative_values(sys.argv[1:] if argv is None else [str(a) for a in argv])
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else EXIT_ERROR)
    _stop = StopSignals()
    with _stop:
        return _run(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
