"""Where a shells frame's time goes on a CUDA device: per-kernel GPU times of one uncaptured frame.

    python bench/device/shells_profile.py OUT_DIR [--meshes horse,bar-200k] [--solvers supernodal,cudss]

Per mesh and solver: the ARAP frame and the ``refine="shells"`` frame on the
device (medians of graph launches), then one uncaptured shells frame under
``wp.timing_begin``: every Warp kernel's launches and GPU milliseconds summed
by name (kernels of other libraries, cuDSS's solve, are not seen by Warp's
timer: they are the frame's wall time less the listed kernels). Writes
OUT_DIR/shells_profile.json and .md after every case.
"""

import argparse
import json
import pathlib
import sys
import time

import numpy as np
import warp as wp

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import meshes  # noqa: E402

import warpmorph as wm  # noqa: E402
from warpmorph.frame import stages as frame_stages  # noqa: E402
from warpmorph.runtime import median_seconds as median  # noqa: E402
from warpmorph.solve import cudss as cudss_module  # noqa: E402

T = 0.37
CASES = {
    "horse": meshes.horse,
    "bar-200k": lambda: meshes.bent_bar(200_000),
    "tube-200k": lambda: meshes.capped_tube(100_000),
}


def uncaptured_frame(morph, device):
    """Run one shells frame's stages outside any graph (the buffers of one frame)."""
    buffers = morph._buffers(1)
    buffers.times_view[:] = [T]
    frame_stages.upload_times(buffers, device)
    morph._refiner.prepare(1)
    if hasattr(morph.solver, "prepare"):
        morph.solver.prepare(1)
    points = buffers.points if buffers.points is not None else wp.empty((1, morph._source_dev.shape[0]), dtype=wp.vec3d, device=device)
    morph._stages(buffers, points)


def kernel_table(morph, device):
    """{kernel name: [launches, GPU ms]} of one uncaptured frame, and its wall ms."""
    uncaptured_frame(morph, device)
    wp.synchronize_device(device)
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_MEMCPY | wp.TIMING_MEMSET)
    start = time.perf_counter()
    uncaptured_frame(morph, device)
    wp.synchronize_device(device)
    wall = (time.perf_counter() - start) * 1e3
    results = wp.timing_end()
    table = {}
    for r in results:
        entry = table.setdefault(r.name, [0, 0.0])
        entry[0] += 1
        entry[1] += r.elapsed
    return dict(sorted(table.items(), key=lambda kv: -kv[1][1])), wall


def markdown(results):
    lines = [f"# shells frame on {results['device']} ({results['when']})", ""]
    for case, e in results["cases"].items():
        lines += [f"## {case}: {e['faces']} faces, solver {e['solver']}", "",
                  f"ARAP frame on device {e['arap_ms']:.3f} ms; shells frame {e['shells_ms']:.3f} ms "
                  f"({e['shells_ms'] / e['arap_ms']:.1f}x); one uncaptured shells frame {e['uncaptured_wall_ms']:.3f} ms wall, "
                  f"Warp kernels {e['kernels_ms']:.3f} ms in {e['launches']} launches",
                  "", "| kernel | launches | GPU ms |", "|---|---:|---:|"]
        lines += [f"| {name} | {n} | {ms:.3f} |" for name, (n, ms) in list(e["kernels"].items())[:30]]
        lines.append("")
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out")
    parser.add_argument("--meshes", default="horse,bar-200k")
    parser.add_argument("--solvers", default="supernodal,cudss")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    wp.init()
    device = wp.get_device("cuda:0") if wp.get_cuda_device_count() else wp.get_device("cpu")
    results = {"device": device.name, "when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "cases": {}}
    for mesh in args.meshes.split(","):
        _, V, W, F = CASES[mesh]()
        for solver in args.solvers.split(","):
            if solver == "cudss" and not (device.is_cuda and cudss_module.cudss_available()):
                continue
            arap = wm.ARAPMorph(V, W, F, device=device, solver=solver)
            shells = wm.ARAPMorph(V, W, F, device=device, solver=solver, refine="shells")
            frame = wp.empty(V.shape[0], dtype=wp.vec3d, device=device)
            arap_s = median(lambda: arap.frame_on_device(T, out=frame), args.repeats, device)
            shells_s = median(lambda: shells.frame_on_device(T, out=frame), args.repeats, device)
            kernels, wall = kernel_table(shells, device)
            entry = {"faces": int(F.shape[0]), "solver": shells.solver.name, "arap_ms": arap_s * 1e3,
                     "shells_ms": shells_s * 1e3, "uncaptured_wall_ms": wall, "kernels": kernels,
                     "kernels_ms": sum(ms for _, ms in kernels.values()),
                     "launches": sum(n for n, _ in kernels.values()),
                     "max_abs_diff_arap_vs_shells": float(np.abs(arap(T) - shells(T)).max())}
            errors = getattr(shells.solver, "capture_errors", None)
            if errors:
                entry["capture_errors"] = {str(k): v for k, v in errors.items()}
            results["cases"][f"{mesh}/{solver}"] = entry
            print(f"{mesh}/{solver}: arap {entry['arap_ms']:.3f} ms shells {entry['shells_ms']:.3f} ms "
                  f"kernels {entry['kernels_ms']:.3f} ms / {entry['launches']} launches", flush=True)
            (out / "shells_profile.json").write_text(json.dumps(results, indent=1))
            (out / "shells_profile.md").write_text(markdown(results))
    print(markdown(results))


if __name__ == "__main__":
    main()
