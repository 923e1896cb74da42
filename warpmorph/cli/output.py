"""What the ``warpmorph`` command prints and writes: lines, warnings, progress bars, frame files and
animation files (computed in chunks, so that a stop is seen between them)."""

import os
import sys
import time

from . import stops
from .stops import print_line

#: Frames computed per ``morph.batch`` call while writing.
CHUNK = 16


def say(args, *parts):
    """Print one line on stdout unless ``--quiet``."""
    if not getattr(args, "quiet", False):
        print_line(*parts)


def warn(message):
    """One ``warpmorph: warning: ...`` line on stderr."""
    print(f"warpmorph: warning: {message}", file=sys.stderr, flush=True)


def progress(total, args, desc):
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


def check_parent_folder(path):
    """FileNotFoundError unless the folder of the file ``path`` exists (it is not made, as in the library)."""
    import errno

    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise FileNotFoundError(errno.ENOENT, "no such folder for --out (make it first)", parent)


def span(paths):
    """``DIR/frame_0000.obj ... frame_0007.obj``: the first and last of a list of files."""
    names = [os.path.basename(p) for p in paths]
    folder = os.path.dirname(paths[0]) if paths else "."
    return os.path.join(folder, names[0]) + (f" ... {names[-1]}" if len(names) > 1 else "")


def write_morph_frames(morph, times, faces, out, file_format, args, desc="writing frames", chunk=CHUNK):
    """Compute frames in chunks and write them; returns (paths, compute seconds, write seconds)."""
    from ..io.frames import write_frames

    bar = progress(len(times), args, desc)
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
            stops.check()
    finally:
        bar.close()
    return paths, compute, write


class _Timed:
    """A morph whose ``batch`` calls are timed and followed by a check for a stop."""

    def __init__(self, morph):
        self.morph, self.n_vertices, self.seconds = morph, morph.n_vertices, 0.0

    def batch(self, ts):
        t0 = time.perf_counter()
        frames = self.morph.batch(ts)
        self.seconds += time.perf_counter() - t0
        stops.check()
        return frames


def write_animation_file(morph, times, faces, path, fps, fmt, args):
    """One animation file, its frames computed and written a chunk at a time (memory does not grow
    with the frames); returns (frames, compute seconds, write seconds)."""
    import warnings

    from ..io.animation import ManyTargetsWarning, write_animation

    timed = _Timed(morph)
    t0 = time.perf_counter()
    bar = progress(len(times), args, f"writing {fmt}")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ManyTargetsWarning)
            write_animation(path, timed, faces, times, fps=fps, file_format=fmt, on_frame=lambda _i: bar.update(1))
    finally:
        bar.close()
    for w in caught:
        if issubclass(w.category, ManyTargetsWarning):
            warn(f"{w.message}: --frames 256 or fewer plays everywhere")
    stops.check()
    total = time.perf_counter() - t0
    return len(times), timed.seconds, total - timed.seconds
