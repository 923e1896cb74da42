"""Stage-by-stage benchmark of warpmorph against the numpy reference.

    python bench/run.py [--device cpu|cuda:0] [--max-faces N] [--out DIR]

For every mesh (bars and icospheres from about 1k to 1M faces, the horse) it
times each setup stage and each frame stage of the Warp path and of the numpy
reference side by side, `batch` over 64 and 1024 times, the peak memory, and the
per-face kernels' share of the memory-bandwidth floor. Medians over repeats
after a warm-up; kernel compilation is kept out. Writes DIR/results.json,
DIR/results.md and (with matplotlib) DIR/time-vs-faces.png.
"""

import argparse
import json
import os
import pathlib
import platform
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

import meshes  # noqa: E402
import report  # noqa: E402
import warp as wp  # noqa: E402

import warpmorph as wm  # noqa: E402
from warpmorph.reference import ReferenceARAP  # noqa: E402
from warpmorph.runtime import median_seconds  # noqa: E402

T_FRAME = 0.37


def peak_rss_reset():
    """Reset the kernel's peak-resident-set counter of this process (Linux)."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
    except OSError:
        pass


def rss_mb(field="VmHWM"):
    """Resident memory of this process in MiB: 'VmHWM' (peak) or 'VmRSS' (now)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def gpu_mb_high(device):
    """High-water mark of Warp's memory pool on a CUDA device, MiB (None on the CPU)."""
    if not device.is_cuda or not hasattr(wp, "get_mempool_used_mem_high"):
        return None
    return wp.get_mempool_used_mem_high(device) / 2**20


def copy_bandwidth(device, megabytes):
    """Measured device-to-device copy bandwidth in bytes/s (read + write)."""
    n = megabytes * 2**20 // 8
    a = wp.zeros(n, dtype=wp.float64, device=device)
    b = wp.zeros(n, dtype=wp.float64, device=device)
    wp.copy(b, a)
    seconds = median_seconds(lambda: wp.copy(b, a), 7, device)
    return 2 * n * 8 / seconds


def face_kernel_bytes(morph):
    """Bytes each per-face kernel must read and write once, for one frame."""
    f = morph.faces.shape[0]
    rows = 3 if morph.system == "reduced" else 4
    m = morph.solver.size
    slots = f * rows
    return {
        # faces (3 int32), six gathered corners (vec3d), P^-1 and A out (mat33d)
        "fits": f * (12 + 6 * 24 + 2 * 72),
        # A in; axis, angle, S, V, sigma, det out
        "polar": f * (72 + 24 + 8 + 72 + 72 + 24 + 8),
        # axis, angle, c_k and S c_k in; A(t) c_k out
        "face_rhs": f * (24 + 8 + 2 * rows * 24 + rows * 24),
        # offsets, slot indices and shares in, anchor terms in, g out
        "gather": m * (8 + 48 + 24) + slots * (4 + 24),
    }


def bench_warp(case, device, args, bandwidth):
    name, V, T, F = case
    out = {"faces": int(F.shape[0]), "vertices": int(V.shape[0])}
    wp.synchronize_device(device)
    peak_rss_reset()
    base = rss_mb("VmRSS")
    start = time.perf_counter()
    morph = wm.ARAPMorph(V, T, F, device=device)
    out["setup_total"] = time.perf_counter() - start
    out["setup"] = dict(morph.setup_times)
    out["setup_peak_rss_mb"] = rss_mb() - base
    out["gpu_pool_high_mb"] = gpu_mb_high(device)
    out["factor_nnz"] = morph.solver.factor_nnz
    out["unknowns"] = morph.solver.size
    out["solver"] = morph.solver.name

    repeats = args.repeats if F.shape[0] <= 300_000 else 3
    morph(T_FRAME)  # warm-up
    frame = morph.time_stages(T_FRAME, repeats=repeats)
    peak_rss_reset()
    base = rss_mb("VmRSS")
    scratch = np.empty(V.shape)
    frame["whole"] = median_seconds(lambda: morph(T_FRAME, out=scratch), repeats, device)
    out["frame_peak_rss_extra_mb"] = rss_mb() - base
    out["frame"] = frame
    out["solve_superlu"] = median_seconds(
        lambda: morph.solver.factor.solve_superlu(np.ones((morph.solver.size, 3))), repeats, device
    )

    out["batch_per_frame"] = {}
    for k in (64, 1024):
        if k * F.shape[0] > args.max_batch_face_frames:
            continue
        ts = np.linspace(0.0, 1.0, k)
        morph.batch(ts[:2])  # warm-up of the chunk buffers
        out["batch_per_frame"][str(k)] = median_seconds(lambda: morph.batch(ts), 1 if k > 64 else 2, device) / k

    nbytes = face_kernel_bytes(morph)
    timed = {"fits": out["setup"]["fits"], "polar": out["setup"]["polar"],
             "face_rhs": frame["face_rhs"], "gather": frame["gather"]}
    out["bandwidth_fraction"] = {
        stage: (nbytes[stage] / bandwidth) / timed[stage] for stage in nbytes if timed[stage] > 0
    }
    out["kernel_bytes"] = nbytes
    return out


def bench_reference(case, args):
    name, V, T, F = case
    out = {}
    peak_rss_reset()
    base = rss_mb("VmRSS")
    start = time.perf_counter()
    ref = ReferenceARAP(V, T, F)
    out["setup_total"] = time.perf_counter() - start
    out["setup"] = dict(ref.setup_times)
    out["setup_peak_rss_mb"] = rss_mb() - base
    cpu = wp.get_device("cpu")
    repeats = max(3, args.repeats // 2)
    A = ref.transforms(T_FRAME)
    g = ref.rhs(A)
    out["frame"] = {
        "face_rhs": median_seconds(lambda: ref.transforms(T_FRAME), repeats, cpu),
        "gather": median_seconds(lambda: ref.rhs(A), repeats, cpu),
        "solve": median_seconds(lambda: ref.solve(g, T_FRAME), repeats, cpu),
        "whole": median_seconds(lambda: ref(T_FRAME), repeats, cpu),
    }
    return out


def machine(device):
    cpu = platform.processor() or "unknown CPU"
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    import scipy

    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "device": device.alias,
        "device_name": device.name,
        "warp": wp.config.version,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "python": platform.python_version(),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu", help="Warp device for the kernels (cpu, cuda:0)")
    parser.add_argument("--max-faces", type=int, default=1_400_000, help="largest mesh to run")
    parser.add_argument("--min-faces", type=int, default=0, help="smallest mesh to run (the horse always runs)")
    parser.add_argument("--only", default="", help="comma-separated mesh families to run (horse, bar, icosphere)")
    parser.add_argument("--reference-max-faces", type=int, default=350_000,
                        help="largest mesh for the numpy reference (its full system grows fast)")
    parser.add_argument("--max-batch-face-frames", type=float, default=2.2e8,
                        help="skip a batch whose frames x faces exceed this")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--out", default="bench/out", help="folder for results.json, results.md, the plot")
    args = parser.parse_args(argv)

    device = wm.runtime.resolve_device(args.device)
    # compile (or load) every kernel once, outside the timings
    warm = meshes.bent_bar(500)
    morph = wm.ARAPMorph(*warm[1:], device=device)
    morph(0.5)
    morph.batch([0.0, 0.5, 1.0])

    results = {"machine": machine(device), "copy_bandwidth_gb_s": None, "meshes": {}}
    bandwidth = copy_bandwidth(device, 256 if device.is_cuda else 128)
    results["copy_bandwidth_gb_s"] = bandwidth / 1e9
    print(f"# {results['machine']['cpu']} / {device.name}: copy bandwidth {bandwidth / 1e9:.1f} GB/s", flush=True)
    outdir = pathlib.Path(args.out)
    outdir.mkdir(parents=True, exist_ok=True)
    for build in meshes.suite(args.max_faces):
        case = build()
        name = case[0]
        if case[3].shape[0] < args.min_faces and not name.startswith("horse"):
            continue
        if args.only and name.split("-")[0] not in args.only.split(","):
            continue
        entry = {"warp": bench_warp(case, device, args, bandwidth)}
        if case[3].shape[0] <= args.reference_max_faces:
            entry["reference"] = bench_reference(case, args)
        results["meshes"][name] = entry
        print(report.one_line(name, entry), flush=True)
        # written after every mesh, so a run cut short keeps what it measured
        (outdir / "results.json").write_text(json.dumps(results, indent=1))
        (outdir / "results.md").write_text(report.markdown(results))
    report.plot(results, outdir / "time-vs-faces.png")
    print(f"wrote {outdir}/results.json, results.md")


if __name__ == "__main__":
    main()
