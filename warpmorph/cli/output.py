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


def write_animation_file(morph, times, n_vertices, faces, path, fps, fmt, args, chunk=CHUNK):
    """Every frame, then one animation file; returns (frames, compute seconds, write seconds)."""
    import numpy as np

    from ..io.animation import write_animation

    parent = os.path.dirname(os.path.abspath(path))
    os.makedirs(parent, exist_ok=True)
    t0 = time.perf_counter()
    frames = np.empty((len(times), n_vertices, 3))
    bar = progress(len(times), args, "computing")
    try:
        for start in range(0, len(times), chunk):
            frames[start:start + chunk] = morph.batch(times[start:start + chunk])
            bar.update(len(times[start:start + chunk]))
            stops.check()
    finally:
        bar.close()
    t1 = time.perf_counter()
    bar = progress(len(times), args, f"writing {fmt}")
    try:
        write_animation(path, frames, faces, times, fps=fps, file_format=fmt, on_frame=lambda _i: bar.update(1))
    finally:
        bar.close()
    stops.check()
    return len(times), t1 - t0, time.perf_counter() - t1
