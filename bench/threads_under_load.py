"""The CPU frame and batch with the other core free and with it busy: one or
two threads chosen by measurement (the default) against always one and
always two, side by side.

    python bench/threads_under_load.py [--meshes horse,face,tube] [--out bench/results/cpu/threads_under_load.json]

For each mesh three morphs: the default (each two-thread loop takes one or two
threads by its measured time, ``warpmorph.solve.timed_choice``), every loop on
two threads, every loop on one. Their frames (and batches of 64) are timed
interleaved in one process, first as the machine is, then while a spinning
process (``while True: pass``) keeps one core busy, then as the machine is
again (the default must come back to two threads). Medians of wall time.
"""

import os
import pathlib
import subprocess
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from solve_vs_cholmod import fix_threads, run_from_command_line  # noqa: E402
from timing import interleaved_medians  # noqa: E402

import warpmorph as wm  # noqa: E402

KINDS = ("adaptive", "two", "one")


def phase(morphs, repeats, ts):
    """Median frame and batch(64)-per-frame seconds of each morph, interleaved."""
    out = np.empty((morphs["adaptive"].n_vertices, 3))
    for morph in morphs.values():  # the adaptive choice settles on this phase's load
        for _ in range(3 * repeats):
            morph(0.37, out=out)
    frames = interleaved_medians({k: (lambda m=m: m(0.37, out=out)) for k, m in morphs.items()}, repeats)
    batches = interleaved_medians({k: (lambda m=m: m.batch(ts)) for k, m in morphs.items()}, max(3, repeats // 4))
    return {"frame_ms": {k: 1e3 * v for k, v in frames.items()},
            "batch64_per_frame_ms": {k: 1e3 * v / ts.size for k, v in batches.items()},
            "load_average": os.getloadavg()[0]}


def bench(case, repeats):
    name, V, T, F = case
    morphs = {k: wm.ARAPMorph(V, T, F, device="cpu") for k in KINDS}
    fix_threads(morphs["two"], 2)
    fix_threads(morphs["one"], 1)
    ts = np.linspace(0.0, 1.0, 64)
    result = {"free": phase(morphs, repeats, ts)}
    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        result["busy"] = phase(morphs, repeats, ts)
    finally:
        spinner.kill()
        spinner.wait()
    result["free_again"] = phase(morphs, repeats, ts)
    return name, result


def markdown(results):
    m = results["machine"]
    lines = [f"Machine: {m['cpu']}, {m['cores']} cores, {m['date']}; "
             "wall-clock medians, interleaved in one process; 'busy': a spinning process on the other core.", "",
             "| mesh | phase | load | frame: chosen / always 2 / always 1 | batch(64) per frame: chosen / 2 / 1 |",
             "|---|---|---:|---|---|"]
    for name, entry in results["meshes"].items():
        for label, p in entry.items():
            f, b = p["frame_ms"], p["batch64_per_frame_ms"]
            lines.append(f"| {name} | {label} | {p['load_average']:.1f} | "
                         f"{f['adaptive']:.2f} / {f['two']:.2f} / {f['one']:.2f} ms | "
                         f"{b['adaptive']:.2f} / {b['two']:.2f} / {b['one']:.2f} ms |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    run_from_command_line(__doc__, bench, markdown, "horse,face,tube", "bench/results/cpu/threads_under_load.json",
                          lambda entry: entry, argv)


if __name__ == "__main__":
    main()
