"""The whole frame on a CUDA device: stages, end-to-end rates, batches, memory,
and the level-scheduled substitution against cholespy's GPU solve.

    python bench/gpu.py [--meshes horse,bar-200k,bar-1m] [--out DIR]

Writes DIR/gpu.json after every mesh (a run cut short keeps what it
measured) and DIR/gpu.md at the end. cholespy is timed only where it imports
(a bench-only dependency; torch supplies its CUDA tensors).
"""

import argparse
import json
import pathlib
import sys
import time

import numpy as np
import warp as wp

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

import meshes  # noqa: E402
from run import copy_bandwidth, machine  # noqa: E402

import warpmorph as wm  # noqa: E402
import warpmorph.arap  # noqa: E402
from warpmorph.runtime import median_seconds as median  # noqa: E402

T_FRAME = 0.37
CASES = {
    "horse": meshes.horse,
    "bar-200k": lambda: meshes.bent_bar(200_000),
    "bar-1m": lambda: meshes.bent_bar(1_000_000),
}


def capture_free_block():
    """Keep the last H_ff handed to a solver (for the cholespy comparison)."""
    seen = {}
    make = warpmorph.arap.make_solver

    def recording(kind, matrix, device, points=None):
        seen["matrix"] = matrix
        return make(kind, matrix, device, points=points)

    warpmorph.arap.make_solver = recording
    return seen


def solve_variants(morph, matrix, device, repeats, with_mmd):
    """The chain-scheduled solve (3 columns, and 48 = 16 frames) for other
    block widths, and in the minimum-degree order instead of nested dissection."""
    from warpmorph.solve.levels import LevelScheduledLDL

    solvers = {"nd": morph.solver}
    if with_mmd:
        start = time.perf_counter()
        solvers["mmd"] = LevelScheduledLDL(matrix, device, points=None)
        mmd_setup = time.perf_counter() - start
    out = {}
    for label, solver in solvers.items():
        m = solver.size
        for k in (1, 16):
            rhs = wp.array(np.random.default_rng(2).standard_normal((m, k, 3)), dtype=wp.vec3d, device=device)
            for block in (32, 64, 128):
                solver.block_dim = block
                out[f"{label}_k{k}_block{block}"] = median(lambda: solver.solve(rhs), repeats, device)
        solver.block_dim = 32
        out[f"{label}_factor_nnz"] = solver.factor_nnz
        out[f"{label}_levels"] = solver.levels
        out[f"{label}_longest_chain"] = solver.longest_chain
    if with_mmd:
        out["mmd_setup"] = mmd_setup
    return out


def cholespy_gpu(matrix, repeats):
    """cholespy's CUDA solve of ``matrix`` for 3 columns (seconds), or the reason it did not run."""
    try:
        import cholespy
        import torch
    except ImportError as exc:
        return {"skipped": str(exc)}
    coo = matrix.tocoo()
    dev = torch.device("cuda")
    start = time.perf_counter()
    solver = cholespy.CholeskySolverD(
        matrix.shape[0], torch.tensor(coo.row, dtype=torch.int32, device=dev),
        torch.tensor(coo.col, dtype=torch.int32, device=dev), torch.tensor(coo.data, dtype=torch.float64, device=dev),
        cholespy.MatrixType.COO,
    )
    setup = time.perf_counter() - start
    b = torch.randn(matrix.shape[0], 3, dtype=torch.float64, device=dev)
    x = torch.empty_like(b)
    solver.solve(b, x)
    torch.cuda.synchronize()
    runs = []
    for _ in range(repeats):
        torch.cuda.synchronize()
        start = time.perf_counter()
        solver.solve(b, x)
        torch.cuda.synchronize()
        runs.append(time.perf_counter() - start)
    residual = float((torch.tensor(matrix @ x.cpu().numpy()) - b.cpu()).abs().max() / b.abs().max().cpu())
    return {"solve_3_columns": float(np.median(runs)), "setup": setup, "relative_residual": residual}


def bench(name, build, device, bandwidth, repeats, seen):
    _, V, T, F = build()
    out = {"vertices": int(V.shape[0]), "faces": int(F.shape[0])}
    wp.synchronize_device(device)
    if device.is_cuda and hasattr(wp, "reset_mempool_used_mem_high"):
        wp.reset_mempool_used_mem_high(device)
    start = time.perf_counter()
    morph = wm.ARAPMorph(V, T, F, device=device, solver="levels")
    out["setup_total"] = time.perf_counter() - start
    out["setup"] = dict(morph.setup_times)
    s = morph.solver
    out["solver"] = {"name": s.name, "factor_nnz": s.factor_nnz, "levels": s.levels, "launches": s.launches}
    # the substitution against SuperLU's own solve on the same factor
    rng = np.random.default_rng(0)
    b = rng.standard_normal((s.size, 3))
    rhs = wp.array(b[s.position][:, None, :].copy(), dtype=wp.vec3d, device=device)
    s.solve(rhs)
    x = rhs.numpy()[:, 0, :][s.position]
    x_ref = s.factor.solve_superlu(b)
    out["solve_relative_error_vs_superlu"] = float(np.abs(x - x_ref).max() / np.abs(x_ref).max())
    # stages (each launched and synchronised alone) and whole frames
    out["stages"] = morph.time_stages(T_FRAME, repeats=repeats)
    host = np.empty((V.shape[0], 3))
    out["frames_per_s_host"] = 1.0 / out["stages"]["whole"]
    out["stages"].setdefault("whole_on_device", out["stages"]["whole"])  # the CPU backend: one and the same
    out["frames_per_s_device"] = 1.0 / out["stages"]["whole_on_device"]
    frame_dev = wp.empty(V.shape[0], dtype=wp.vec3d, device=device)
    out["frame_on_device"] = median(lambda: morph.frame_on_device(T_FRAME, out=frame_dev), repeats, device)
    ts = np.linspace(0.0, 1.0, 64)
    batch_out = np.empty((64,) + V.shape)
    morph.batch(ts, out=batch_out)
    out["batch64_per_frame"] = median(lambda: morph.batch(ts, out=batch_out), max(3, repeats // 3), device) / 64
    out["batch64_per_frame_vs_frame"] = out["batch64_per_frame"] / out["stages"]["whole"]
    if F.shape[0] <= 250_000:  # the frame against the CPU path
        cpu = wm.ARAPMorph(V, T, F, device="cpu")
        out["max_abs_diff_vs_cpu"] = float(np.abs(morph(T_FRAME, out=host) - cpu(T_FRAME)).max())
        del cpu
    out["gpu_pool_high_mb"] = (wp.get_mempool_used_mem_high(device) / 2**20
                               if device.is_cuda and hasattr(wp, "get_mempool_used_mem_high") else None)
    f, rows = F.shape[0], 3
    slots = f * rows
    nbytes = {"face_rhs": f * (24 + 8 + 2 * rows * 24 + rows * 24 + 72 + 24),
              "gather": s.size * (8 + 48 + 24) + slots * (4 + 24)}
    out["bandwidth_fraction"] = {k: (v / bandwidth) / out["stages"][k] for k, v in nbytes.items()}
    out["solve_variants"] = solve_variants(morph, seen["matrix"], device, repeats, with_mmd=F.shape[0] <= 250_000)
    out["cholespy_gpu"] = cholespy_gpu(seen["matrix"], repeats)
    if "solve_3_columns" in out["cholespy_gpu"]:
        out["levels_vs_cholespy"] = out["stages"]["solve"] / out["cholespy_gpu"]["solve_3_columns"]
    return out


def markdown(results):
    lines = [f"# GPU frame, {results['machine']['device_name']} ({results['machine']['date']})", "",
             "| mesh | faces | setup s | face_rhs ms | gather ms | solve ms | scatter ms | frame (host) ms |"
             " frame (device) ms | fps host | fps device | batch64/frame | cholespy solve ms | levels/cholespy |"
             " pool MiB |", "|" + "---|" * 15]
    for name, e in results["meshes"].items():
        st = e["stages"]
        ch = e["cholespy_gpu"].get("solve_3_columns")
        lines.append(
            f"| {name} | {e['faces']} | {e['setup_total']:.2f} | {st['face_rhs'] * 1e3:.3f} | {st['gather'] * 1e3:.3f} | "
            f"{st['solve'] * 1e3:.3f} | {st['scatter'] * 1e3:.3f} | {st['whole'] * 1e3:.3f} | "
            f"{st['whole_on_device'] * 1e3:.3f} | {e['frames_per_s_host']:.0f} | {e['frames_per_s_device']:.0f} | "
            f"{e['batch64_per_frame_vs_frame']:.2f} | {'' if ch is None else f'{ch * 1e3:.3f}'} | "
            f"{e.get('levels_vs_cholespy', float('nan')):.2f} | {e['gpu_pool_high_mb'] or 0:.0f} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--meshes", default="horse,bar-200k,bar-1m")
    parser.add_argument("--device", default="cuda:0")
    parser.add_argument("--repeats", type=int, default=21)
    parser.add_argument("--out", default="bench/results/gpu")
    args = parser.parse_args(argv)
    device = wm.runtime.resolve_device(args.device)
    seen = capture_free_block()
    warm = meshes.bent_bar(500)
    wm.ARAPMorph(*warm[1:], device=device)(0.5)
    results = {"machine": machine(device), "meshes": {}}
    bandwidth = copy_bandwidth(device, 256 if device.is_cuda else 64)
    results["copy_bandwidth_gb_s"] = bandwidth / 1e9
    outdir = pathlib.Path(args.out)
    outdir.mkdir(parents=True, exist_ok=True)
    for name in args.meshes.split(","):
        results["meshes"][name] = bench(name, CASES[name], device, bandwidth, args.repeats, seen)
        print(name, json.dumps(results["meshes"][name]), flush=True)
        (outdir / "gpu.json").write_text(json.dumps(results, indent=1))
        (outdir / "gpu.md").write_text(markdown(results))
    print(markdown(results))


if __name__ == "__main__":
    main()
