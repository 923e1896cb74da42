"""The morph the ``warpmorph`` command asks for: mesh files read, kernels loaded (with a note while they
compile), the library morph built with its warnings printed as one line each."""

import sys
import threading
import warnings

from ..errors import InvertedFacesWarning
from . import stops
from .options import arap_options, is_sequence, key_times
from .output import warn

#: Say that Warp is compiling when loading the kernels takes longer than this
#: (from the cache it takes milliseconds).
COMPILE_NOTE_AFTER_S = 1.0


def load_poses(paths):
    """:func:`warpmorph.io.meshes.load_poses`, then a stop a library swallowed is raised."""
    from ..io.meshes import load_poses as read

    poses, faces = read(paths)
    stops.check()
    return poses, faces


def build_morph(method, poses, faces, args):
    """The library morph the command line asks for.

    Two poses: :class:`LinearMorph` or :class:`ARAPMorph`. More, or
    ``--times`` / ``--timing``: :class:`KeyframeMorph` with that method.
    """
    from ..arap import ARAPMorph
    from ..keyframes import KeyframeMorph
    from ..linear import LinearMorph

    options = arap_options(args) if method == "arap" else {}
    if not is_sequence(args, poses):
        if method == "linear":
            return LinearMorph(poses[0], poses[1], faces)
        return ARAPMorph(poses[0], poses[1], faces, **options)
    return KeyframeMorph(poses, faces, times=key_times(args, len(poses)), timing=args.timing or "linear",
                         method=method, **options)


def build_quietly(method, poses, faces, args):
    """build_morph with inverted-face warnings printed as one line each."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", InvertedFacesWarning)
        morph = build_morph(method, poses, faces, args)
    for w in caught:
        if issubclass(w.category, InvertedFacesWarning):
            warn(str(w.message))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    stops.check()
    return morph


def load_kernels(args):
    """Compile (first run) or load Warp's kernels before anything is timed.

    Returns the seconds it took when that was long enough to be a compile
    (a note says so on stderr while it runs), else None.
    """
    from ..arap import load_kernels as load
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
        seconds = load(args.device)
    finally:
        timer.cancel()
    stops.check()
    return seconds if noted else None


def compile_note(compiled):
    """The summary's note on a compile (``load_kernels``' result), or ""."""
    return "" if compiled is None else f" (not counted: {compiled:.1f} s compiling kernels, once)"
