"""The whole frame on a CUDA device, per solver, against the CPU frame on the same host.

    python bench/gpu.py [--meshes horse,bar-200k,tube-200k,tube-1m] [--out DIR] [--repeats 9] [--budget 420]

Per mesh:

- the frame with the default Warp substitution (``--solver``, "supernodal"):
  stages, frame kept on the device (one graph launch), frame with the copy
  to a host array, ``batch(64)`` per frame, set-up times;
- the same with ``solver="cudss"`` where nvmath-python and cuDSS import,
  with and without the CUDA graph;
- the 3-column solve of the same ``H_ff`` by every solver, each captured in a
  graph and replayed (no Python launch cost in it): supernodal (both orders
  and three block widths where the budget allows), levels, cuDSS, and
  cholespy's CUDA solve (a bench-only yardstick; torch supplies its tensors);
- the CPU frame on the same host (Warp's CPU backend, the default solver).

Each solve is checked against SuperLU's (relative error). Writes
DIR/gpu.json and DIR/gpu.md after every mesh (a run cut short keeps what it
measured). Optional variants are skipped once ``--budget`` seconds have
passed. ``--device cpu`` dry-runs the whole script on Warp's CPU backend.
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
from warpmorph.solve import cudss as cudss_module  # noqa: E402
from warpmorph.solve.levels import LevelScheduledLDL  # noqa: E402
from warpmorph.solve.supernodal_gpu import SupernodalLDL  # noqa: E402

T_FRAME = 0.37
CASES = {
    "horse": meshes.horse,
    "bar-20k": lambda: meshes.bent_bar(20_000),
    "bar-200k": lambda: meshes.bent_bar(200_000),
    "bar-1m": lambda: meshes.bent_bar(1_000_000),
    "tube-20k": lambda: meshes.capped_tube(10_000),
    "tube-200k": lambda: meshes.capped_tube(100_000),
    "tube-1m": lambda: meshes.capped_tube(500_000),
}
START = time.perf_counter()


def elapsed():
    return time.perf_counter() - START


def capture_free_block():
    """Keep the last H_ff (and unknown positions) handed to a solver."""
    seen = {}
    make = warpmorph.arap.make_solver

    def recording(kind, matrix, device, points=None):
        seen["matrix"], seen["points"] = matrix, points
        return make(kind, matrix, device, points=points)

    warpmorph.arap.make_solver = recording
    return seen


def graph_seconds(fn, device, repeats):
    """Median seconds of ``fn``'s launches replayed as one CUDA graph (on the CPU: run directly)."""
    fn()
    if not device.is_cuda:
        return median(fn, repeats, device)
    with wp.ScopedCapture(device=device) as capture:
        fn()
    return median(lambda: wp.capture_launch(capture.graph), repeats, device)


def check_solve(solver, factor_or_matrix, device):
    """Relative error of ``solver``'s 3-column solve against SuperLU's."""
    m = solver.size
    b = np.random.default_rng(0).standard_normal((m, 3))
    rows = np.empty_like(b)
    rows[solver.position] = b
    rhs = wp.array(rows[:, None, :], dtype=wp.vec3d, device=device)
    solver.solve(rhs)
    x = rhs.numpy()[:, 0, :][solver.position]
    x_ref = factor_or_matrix.solve_superlu(b)
    return float(np.abs(x - x_ref).max() / np.abs(x_ref).max())


def solve_3(solver, device, repeats):
    rhs = wp.array(np.random.default_rng(2).standard_normal((solver.size, 1, 3)), dtype=wp.vec3d, device=device)
    return graph_seconds(lambda: solver.solve(rhs), device, repeats)


def frame_numbers(morph, V, device, repeats, batch=True):
    """Stages, device frame, host frame, batch(64) of ``morph`` (seconds)."""
    out = {"stages": morph.time_stages(T_FRAME, repeats=repeats)}
    frame_dev = wp.empty(V.shape[0], dtype=wp.vec3d, device=device)
    out["frame_on_device"] = median(lambda: morph.frame_on_device(T_FRAME, out=frame_dev), repeats, device)
    host = np.empty((V.shape[0], 3))
    out["frame_host"] = median(lambda: morph(T_FRAME, out=host), repeats, device)
    if batch:
        ts = np.linspace(0.0, 1.0, 64)
        batch_out = np.empty((64,) + V.shape)
        morph.batch(ts, out=batch_out)
        out["batch64_per_frame"] = median(lambda: morph.batch(ts, out=batch_out), max(3, repeats // 3), device) / 64
        out["batch64_vs_frame"] = out["batch64_per_frame"] / out["frame_host"]
    return out


def cholespy_gpu(matrix, repeats):
    """cholespy's CUDA solve of ``matrix`` for 3 columns (seconds), or why it did not run."""
    try:
        import cholespy
        import torch

        if not torch.cuda.is_available():
            return {"skipped": "no CUDA for torch"}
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
    runs = []
    for _ in range(repeats):
        torch.cuda.synchronize()
        start = time.perf_counter()
        solver.solve(b, x)
        torch.cuda.synchronize()
        runs.append(time.perf_counter() - start)
    residual = float(np.abs(matrix @ x.cpu().numpy() - b.cpu().numpy()).max() / b.abs().max().item())
    return {"solve_3_columns": float(np.median(runs)), "setup": setup, "relative_residual": residual}


def timed(fn):
    start = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - start


def bench(name, build, device, repeats, seen, args, log):
    parts = set(args.parts.split(","))
    _, V, T, F = build()
    big = F.shape[0] > 500_000
    out = {"vertices": int(V.shape[0]), "faces": int(F.shape[0])}
    # 1. the default Warp substitution, the whole frame
    morph, out["setup_total"] = timed(lambda: wm.ARAPMorph(V, T, F, device=device, solver=args.solver))
    out["setup"] = dict(morph.setup_times)
    matrix, points = seen["matrix"], seen["points"]
    s = morph.solver
    out["solver"] = {"name": s.name, "factor_nnz": s.factor_nnz, "launches": s.launches,
                     **{key: getattr(s, key) for key in ("levels", "order", "supernodes", "largest_supernode")
                        if hasattr(s, key)}}
    if hasattr(s, "order_costs"):
        out["solver"]["order_costs"] = {k: {"model_s": c, "nnz": n, "levels": lv}
                                        for k, (c, n, lv) in s.order_costs.items()}
    out["solve_error_vs_superlu"] = check_solve(s, s.factor, device)
    out[args.solver] = frame_numbers(morph, V, device, repeats)
    log(name, f"{args.solver} frame", out[args.solver])
    solves = out["solve_3_columns"] = {args.solver: solve_3(s, device, repeats)}
    if device.is_cuda and hasattr(s, "block_dim"):
        default_block = s.block_dim
        for block in (64, 128, 512):
            s.block_dim = block
            solves[f"{args.solver}_block{block}"] = solve_3(s, device, repeats)
        s.block_dim = default_block
    # 2. the other order of the supernodal solve (its own factorisation)
    if ("orders" in parts and args.solver == "supernodal" and points is not None and elapsed() < args.budget
            and not big):
        other = "mmd" if s.order == "nd" else "nd"
        alt, t_alt = timed(lambda: SupernodalLDL(matrix, device, points=points, order=other))
        solves[f"supernodal_{other}"] = solve_3(alt, device, repeats)
        out[f"supernodal_{other}"] = {"setup": t_alt, "factor_nnz": alt.factor_nnz, "levels": alt.levels,
                                      "error_vs_superlu": check_solve(alt, alt.factor, device)}
        del alt
    # 3. levels (the 0.2 CUDA default): its solve alone
    if "levels" in parts and elapsed() < args.budget:
        lv, t_lv = timed(lambda: LevelScheduledLDL(matrix, device, points=points))
        solves["levels"] = solve_3(lv, device, max(3, repeats // 3) if big else repeats)
        out["levels"] = {"setup": t_lv, "factor_nnz": lv.factor_nnz, "levels": lv.levels,
                         "error_vs_superlu": check_solve(lv, lv.factor, device)}
        del lv
    # 4. cuDSS: the whole frame, with and without the graph
    if "cudss" not in parts:
        out["cudss"] = {"skipped": "not asked for (--parts)"}
    elif device.is_cuda and cudss_module.cudss_available():
        cm, t_c = timed(lambda: wm.ARAPMorph(V, T, F, device=device, solver="cudss"))
        cs = cm.solver
        out["cudss"] = {"setup_total": t_c, "setup": dict(cm.setup_times), "capturable": cs.capturable}
        cs.prepare(16)
        out["cudss"]["captures_16_frames"] = cs.captures(16)
        x_ref = s.factor.solve_superlu
        b = np.random.default_rng(0).standard_normal((cs.size, 3))
        rhs = wp.array(b[:, None, :], dtype=wp.vec3d, device=device)
        cs.solve(rhs)
        x = rhs.numpy()[:, 0, :]
        out["cudss"]["error_vs_superlu"] = float(np.abs(x - x_ref(b)).max() / np.abs(x_ref(b)).max())
        rhs3 = wp.array(np.random.default_rng(2).standard_normal((cs.size, 1, 3)), dtype=wp.vec3d, device=device)
        solves["cudss_direct"] = median(lambda: cs.solve(rhs3), repeats, device)
        if cs.capturable:
            solves["cudss"] = solve_3(cs, device, repeats)
        out["cudss"]["frame"] = frame_numbers(cm, V, device, repeats)
        if cs.capturable:
            cs.captures = lambda k: False  # the frame's stages launched one by one, no graph
            out["cudss"]["frame_no_graph"] = frame_numbers(cm, V, device, repeats, batch=False)
            del cs.captures
        log(name, "cudss", out["cudss"])
        del cm, cs
    else:
        out["cudss"] = {"skipped": "no CUDA device" if not device.is_cuda else "nvmath-python/cuDSS not importable"}
    # 5. cholespy's GPU solve, the yardstick
    out["cholespy_gpu"] = (cholespy_gpu(matrix, repeats) if device.is_cuda and "cholespy" in parts
                           else {"skipped": "no CUDA device or not asked for"})
    if "solve_3_columns" in out["cholespy_gpu"]:
        solves["cholespy_gpu"] = out["cholespy_gpu"]["solve_3_columns"]
    # 6. the shell-space refinement (refine="shells", its defaults) on the device, beside the ARAP frame
    if "shells" in parts and elapsed() < args.budget:
        sm, t_s = timed(lambda: wm.ARAPMorph(V, T, F, device=device, solver=args.solver, refine="shells"))
        frame_dev = wp.empty(V.shape[0], dtype=wp.vec3d, device=device)
        shells = {"setup_total": t_s,
                  "frame_on_device": median(lambda: sm.frame_on_device(T_FRAME, out=frame_dev), repeats, device)}
        shells["vs_arap_frame_on_device"] = shells["frame_on_device"] / out[args.solver]["frame_on_device"]
        if device.is_cuda and "cpu" in parts and not big:
            cpu_s = wm.ARAPMorph(V, T, F, device="cpu", refine="shells")
            shells["max_abs_diff_gpu_vs_cpu"] = float(np.abs(sm(T_FRAME) - cpu_s(T_FRAME)).max())
            del cpu_s
        out["shells"] = shells
        log(name, "shells", shells)
        del sm
    # 7. the CPU frame on this host, default CPU solver
    if "cpu" in parts and device.is_cuda and (elapsed() < args.budget or not big):
        cpu, t_cpu = timed(lambda: wm.ARAPMorph(V, T, F, device="cpu"))
        host = np.empty((V.shape[0], 3))
        out["cpu"] = {"setup_total": t_cpu, "frame_host": median(lambda: cpu(T_FRAME, out=host), 5, cpu.device),
                      "solver": cpu.solver.name}
        out["max_abs_diff_gpu_vs_cpu"] = float(np.abs(morph(T_FRAME) - cpu(T_FRAME)).max())
        del cpu
    out["gpu_pool_high_mb"] = (wp.get_mempool_used_mem_high(device) / 2**20
                               if device.is_cuda and hasattr(wp, "get_mempool_used_mem_high") else None)
    out["elapsed_s"] = elapsed()
    return out


def _ms(value):
    return "—" if value is None else f"{value * 1e3:.3f}"


def markdown(results, solver):
    name = results["machine"]["device_name"]
    lines = [f"# GPU frame, {name} ({results['machine']['date']})", "",
             f"Default Warp substitution: `{solver}`. Times in ms, medians; 3-column solves replayed as CUDA graphs.",
             "", "| mesh | faces | set-up s | frame on device | frame, host copy | CPU frame, same host | "
             "batch(64)/frame | cuDSS frame on device | cuDSS frame, host copy | cuDSS frame, no graph |",
             "|" + "---|" * 10]
    for mesh, e in results["meshes"].items():
        w, c = e[solver], e.get("cudss", {})
        cf = c.get("frame", {})
        lines.append(
            f"| {mesh} | {e['faces']} | {e['setup_total']:.1f} | {_ms(w['frame_on_device'])} | {_ms(w['frame_host'])} | "
            f"{_ms(e.get('cpu', {}).get('frame_host'))} | {_ms(w.get('batch64_per_frame'))} | "
            f"{_ms(cf.get('frame_on_device'))} | {_ms(cf.get('frame_host'))} | "
            f"{_ms(c.get('frame_no_graph', {}).get('frame_on_device'))} |")
    keys = sorted({k for e in results["meshes"].values() for k in e["solve_3_columns"]})
    lines += ["", "3-column solve of the same `H_ff`, ms:", "", "| mesh | " + " | ".join(keys) + " |",
              "|" + "---|" * (len(keys) + 1)]
    for mesh, e in results["meshes"].items():
        lines.append(f"| {mesh} | " + " | ".join(_ms(e["solve_3_columns"].get(k)) for k in keys) + " |")
    shells = {mesh: e["shells"] for mesh, e in results["meshes"].items() if "shells" in e}
    if shells:
        lines += ["", '`refine="shells"` (defaults) on the device:', "",
                  "| mesh | frame on device, ms | / ARAP frame on device | max abs diff vs CPU |", "|---|---|---|---|"]
        for mesh, e in shells.items():
            diff = e.get("max_abs_diff_gpu_vs_cpu")
            lines.append(f"| {mesh} | {_ms(e['frame_on_device'])} | {e['vs_arap_frame_on_device']:.1f} | "
                         f"{'—' if diff is None else f'{diff:.1e}'} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--meshes", default="horse,bar-200k,tube-200k,tube-1m")
    parser.add_argument("--device", default="cuda:0")
    parser.add_argument("--solver", default="supernodal")
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--budget", type=float, default=360.0, help="seconds after which optional variants are skipped")
    parser.add_argument("--out", default="bench/results/gpu")
    parser.add_argument("--parts", default="orders,levels,cudss,cholespy,shells,cpu",
                        help="what to measure beside the default solver's frame")
    args = parser.parse_args(argv)
    device = wm.runtime.resolve_device(args.device)
    seen = capture_free_block()
    for kind in {args.solver, "levels"}:  # compile every kernel first
        wm.ARAPMorph(*meshes.bent_bar(500)[1:], device=device, solver=kind).batch([0.2, 0.5])
    results = {"machine": machine(device), "meshes": {}}
    results["copy_bandwidth_gb_s"] = copy_bandwidth(device, 256 if device.is_cuda else 64) / 1e9
    outdir = pathlib.Path(args.out)
    outdir.mkdir(parents=True, exist_ok=True)

    def log(mesh, what, value):
        print(f"[{elapsed():.0f}s] {mesh} {what}: {json.dumps(value)}", flush=True)

    for name in args.meshes.split(","):
        results["meshes"][name] = bench(name, CASES[name], device, args.repeats, seen, args, log)
        log(name, "all", results["meshes"][name])
        (outdir / "gpu.json").write_text(json.dumps(results, indent=1))
        (outdir / "gpu.md").write_text(markdown(results, args.solver))
    print(markdown(results, args.solver))


if __name__ == "__main__":
    main()
