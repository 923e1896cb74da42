"""Sizes and write times of one-file animations (glb, usd, npz).

Two meshes: the built-in horse (gallop-0001 -> gallop-0012, ARAP frames) and a
bar of about 100k vertices (198k faces) bent by 90 degrees (linear frames, so
the set-up is quick), each at 24 and 240 frames. The frames are computed
first; the times are for ``warpmorph.io.animation.write_animation`` alone (the
median of ``--repeat`` writes; a write includes the checks of the input, the
fsync and the rename). Prints a markdown table and writes it to
``bench/results/animation_sizes.md``.

Run: ``python bench/animation_sizes.py [--repeat 3] [--dir /tmp]``
"""

import argparse
import os
import pathlib
import platform
import statistics
import tempfile
import time

import numpy as np

import warpmorph as wm
from warpmorph import shapes
from warpmorph.io import datasets
from warpmorph.io.animation import write_animation

ROOT = pathlib.Path(__file__).resolve().parent.parent
FRAME_COUNTS = (24, 240)


def meshes():
    """name -> (morph, faces)."""
    src, tgt, faces = datasets.horse_pair()
    bar, bar_faces = shapes.bar_with_faces(198_000)
    return {
        "horse (ARAP)": (wm.ARAPMorph(src, tgt, faces), faces),
        "bent bar (linear)": (wm.LinearMorph(bar, shapes.bend(bar, np.pi / 2), bar_faces), bar_faces),
    }


def formats():
    names = ["glb", "npz"]
    try:
        import pxr  # noqa: F401

        names.insert(1, "usd")
    except ImportError:
        print("usd-core is not installed: usd skipped")
    return names


def cpu_name():
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="writes per case (the median is reported)")
    parser.add_argument("--dir", default=None, help="folder for the files (default: the system's temporary folder)")
    args = parser.parse_args()

    rows = []
    for name, (morph, faces) in meshes().items():
        for k in FRAME_COUNTS:
            times = np.linspace(0.0, 1.0, k)
            frames = morph.batch(times)
            for fmt in formats():
                with tempfile.TemporaryDirectory(dir=args.dir) as folder:
                    path = os.path.join(folder, f"anim.{fmt}")
                    seconds = []
                    for _ in range(args.repeat):
                        start = time.perf_counter()
                        write_animation(path, frames, faces, times, fps=24)
                        seconds.append(time.perf_counter() - start)
                    size = os.path.getsize(path)
                n = frames.shape[1]
                rows.append((name, n, k, fmt, size, statistics.median(seconds), size / (n * k)))
                print(rows[-1], flush=True)
            del frames

    lines = [
        f"Machine: {cpu_name()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}; median of {args.repeat} writes.",
        "",
        "| mesh | vertices | frames | format | size | bytes per vertex and frame | write time |",
        "|---|---:|---:|---|---:|---:|---:|",
    ]
    for name, n, k, fmt, size, seconds, per in rows:
        lines.append(f"| {name} | {n} | {k} | {fmt} | {size / 2**20:.1f} MiB | {per:.1f} | {seconds:.2f} s |")
    table = "\n".join(lines) + "\n"
    print(table)
    out = ROOT / "bench" / "results" / "animation_sizes.md"
    out.write_text("# One-file animation sizes and write times\n\nFrom `python bench/animation_sizes.py`.\n\n" + table)
    print(f"written to {out}")


if __name__ == "__main__":
    main()
