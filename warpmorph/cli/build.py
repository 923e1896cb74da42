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


class Meshes:
    """The poses a command morphs, and how its frames go back to the files.

    Attributes
    ----------
    poses : list of (m, 3) float64, welded with ``--weld``
    faces : (f, 3) int, of ``poses``
    file_faces : (f, 3) int, the first file's faces (its own vertex numbers)
    welded : WeldedPoses or None (no --weld, or nothing to weld)
    seams : Seams of the first file
    """

    def __init__(self, poses, faces, file_faces, welded, seams):
        self.poses, self.faces, self.file_faces, self.welded, self.seams = poses, faces, file_faces, welded, seams

    @property
    def n_file_vertices(self):
        return self.seams.labels.size

    def in_file_order(self, morph):
        """``morph`` with frames in the first file's vertex order."""
        return morph if self.welded is None else self.welded.in_file_order(morph)


def load_meshes(args):
    """The mesh files of the command line, welded with ``--weld`` (one map for every pose)."""
    from ..io.seams import find_seams, weld_poses

    poses, faces = load_poses(args.meshes)
    seams = find_seams(poses[0], faces)
    if getattr(args, "weld", False) and seams.count:
        welded = weld_poses(poses, faces, names=args.meshes)
        return Meshes(welded.poses, welded.faces, faces, welded, seams)
    return Meshes(poses, faces, faces, None, seams)


def warn_of_seams(meshes, morph, t, args):
    """One warning line when the first file has seams that ``--weld`` would close:
    how many vertices, and how wide the widest crack is at ``t`` (a share of the diagonal)."""
    import numpy as np

    seams = meshes.seams
    if meshes.welded is not None or seams.count == 0:
        return
    frame = morph(t)
    width, i, j = seams.crack(frame)
    diagonal = float(np.linalg.norm(frame.max(axis=0) - frame.min(axis=0))) or 1.0
    pieces = (f"{seams.pieces} pieces, {seams.welded_pieces} once welded" if seams.pieces != seams.welded_pieces
              else f"{seams.pieces} piece{'s' * (seams.pieces != 1)}")
    warn(f"{args.meshes[0]}: {seams.count} vertices sit at the place of another vertex but no face joins them "
         f"(seams or a triangle soup; {pieces}): the morph opens cracks there, up to {100 * width / diagonal:.3g} % "
         f"of the diagonal at t = {t:g} (vertices {i} and {j}); --weld merges them")


def build_morph(method, poses, faces, args):
    """The library morph the command line asks for.

    Two poses: :class:`LinearMorph` or :class:`ARAPMorph` (``"shells"``: with
    ``refine="shells"``). More, or ``--times`` / ``--timing``:
    :class:`KeyframeMorph` with that method.
    """
    from ..arap import ARAPMorph
    from ..keyframes import KeyframeMorph
    from ..linear import LinearMorph

    options = arap_options(args) if method != "linear" else {}
    if method == "shells":
        options.update(refine="shells", refine_iterations=getattr(args, "refine_iterations", None),
                       bending_weight=getattr(args, "bending_weight", None),
                       volume_weight=getattr(args, "volume_weight", None))
    if not is_sequence(args, poses):
        if method == "linear":
            return LinearMorph(poses[0], poses[1], faces)
        return ARAPMorph(poses[0], poses[1], faces, **options)
    return KeyframeMorph(poses, faces, times=key_times(args, len(poses)), timing=args.timing or "linear",
                         method="linear" if method == "linear" else "arap", **options)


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
        seconds = load(args.device, refine="shells" if getattr(args, "method", None) == "shells" else None)
    finally:
        timer.cancel()
    stops.check()
    return seconds if noted else None


def compile_note(compiled):
    """The summary's note on a compile (``load_kernels``' result), or ""."""
    return "" if compiled is None else f" (not counted: {compiled:.1f} s compiling kernels, once)"
