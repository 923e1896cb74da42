"""The CPU solve and frame against CHOLMOD on the same matrix, side by side.

    python bench/solve_vs_cholmod.py [--meshes horse,face,bar,tube,sphere] [--out bench/results/cpu/solve_vs_cholmod.json]

For each mesh: one ARAPMorph per solver ("subtrees", the CPU default, on one
thread and on two; "sequential", 0.2's default; "cholmod": the same H,
exact zeros dropped), then, interleaved so that load on the machine hits all
alike (each round starting one callable later, so none always follows the same one), the median wall time of a 3-column solve (one frame) and a
192-column solve (64 frames) of each; a whole frame beside CHOLMOD's solve;
batch(64) per frame (into a new array each call, as a caller without ``out``
gets it: dropped before the next call, so from the second call on the morph hands out its memory again; interpolated in t by default, and with every frame solved) beside a frame; and the first batch(64) of a fresh morph, into a
new array and into a caller's array used before (out=). CHOLMOD is timed through cholespy directly on numpy arrays (its
own copies only). Also: the fill of every order candidate, the stages of a
frame (``time_stages``) and what a frame costs above their sum.

Meshes: "bar" (bent bar, 198k faces), "face" (face scan, pose 3 -> 6),
"tube" (capped tube, 92k vertices) and "horse" were used while tuning the
solver; "sphere" (an icosphere of 81920 faces, twisted; a closed surface, on
which minimum degree fills most) was kept out of all tuning, to show what a
mesh from elsewhere gets. Needs cholespy (pip install "warpmorph[cholmod]").
"""

import argparse
import json
import os
import pathlib
import sys
import time

import numpy as np
import warp as wp

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

import meshes  # noqa: E402
from run import machine  # noqa: E402
from timing import interleaved_medians  # noqa: E402

import warpmorph as wm  # noqa: E402
from warpmorph.solve import ordering  # noqa: E402

#: ../shared/meshes beside the checkout (or beside the folder of worktrees that holds it)
FACE_PAIR = next((p / "shared" / "meshes" for p in pathlib.Path(__file__).resolve().parents[1:4]
                  if (p / "shared" / "meshes").is_dir()), pathlib.Path("../shared/meshes"))
HELD_OUT = ("sphere",)


def load_case(name):
    if name == "bar":
        return meshes.bent_bar(200_000)
    if name == "face":
        src, faces = wm.load_mesh(FACE_PAIR / "face-poses-3.obj")
        tgt, _ = wm.load_mesh(FACE_PAIR / "face-poses-6.obj")
        return "face-3-6", src, tgt, faces
    if name == "tube":
        return meshes.capped_tube(92_000, aspect=60.0)
    if name == "sphere":
        return meshes.twisted_icosphere(6)
    if name == "horse":
        return meshes.horse()
    raise SystemExit(f"unknown mesh {name!r}")


def capture_matrix(V, T, F):
    """H_ff of the morph (the matrix every solver gets) and the morph."""
    seen = {}
    make = wm.arap.make_solver

    def recording(kind, matrix, device, points=None):
        seen["matrix"] = matrix
        return make(kind, matrix, device, points=points)

    wm.arap.make_solver = recording
    try:
        morph = wm.ARAPMorph(V, T, F, solver="subtrees", device="cpu")
    finally:
        wm.arap.make_solver = make
    return morph, seen["matrix"]


def fix_threads(morph, threads):
    """Every CPU loop of ``morph`` on ``threads`` threads (1 or 2) whatever it
    measures (for frames and batches from this thread)."""
    morph.solver.threads, morph.solver.adaptive = threads, False
    if threads == 2:
        morph.solver.parallel_work = 0
    morph._two_sets = threads == 2  # a batch as two sets of frames, one a thread
    morph._buffers(1).split_choice.fixed = threads


def first_batch(V, T, F, ts, warm, fresh=3):
    """batch(ts) of a fresh morph, its first call, seconds per frame (median
    of ``fresh`` morphs): into a new array (the default) and into a caller's
    array used before (``out=``: no fresh pages); beside each a frame of the
    warm morph ``warm``."""
    firsts, given, frames = [], [], []
    frame_out = np.empty((V.shape[0], 3))
    out = np.zeros((ts.size, V.shape[0], 3))
    for _ in range(fresh):
        for into, times in ((None, firsts), (out, given)):
            morph = wm.ARAPMorph(V, T, F, device="cpu")
            start = time.perf_counter()
            morph.batch(ts, out=into)
            times.append((time.perf_counter() - start) / ts.size)
            del morph
        start = time.perf_counter()
        warm(0.37, out=frame_out)
        frames.append(time.perf_counter() - start)
    return float(np.median(firsts)), float(np.median(given)), float(np.median(frames))


def cpu_time_stages(morph, repeats, t=0.37):
    """Median thread CPU seconds of each stage of a frame and of the whole
    frame ``morph(t, out=...)``, interleaved (a one-thread solver: the time
    is this thread's; CPU time leaves out being descheduled on a busy machine)."""
    from warpmorph.frame import stages as fs

    out = np.empty((morph.n_vertices, 3))
    morph(t, out=out)
    buffers, d = morph._buffers(1), morph.device
    points = wp.array(out[None], dtype=wp.vec3d, device="cpu", copy=False)
    fns = {
        "face_rhs": lambda: fs.face_rhs(morph._faces, morph._plan, buffers, d),
        "gather": lambda: fs.gather(morph._plan, buffers, d),
        "solve": lambda: morph.solver.solve(buffers.rhs),
        "scatter": lambda: fs.scatter(morph._plan, buffers, morph._source_dev, morph._target_dev, morph._scale,
                                      morph._offset, points, d),
        "whole": lambda: morph(t, out=out),
    }
    return interleaved_medians(fns, repeats, clock=time.thread_time)


def bench(case, repeats):
    name, V, T, F = case
    load_before = os.getloadavg()[0]
    default, matrix = capture_matrix(V, T, F)
    two_threads = wm.ARAPMorph(V, T, F, solver="subtrees", device="cpu")
    fix_threads(two_threads, 2)  # two threads for every solve, face loop and batch, never one by measurement
    one_thread = wm.ARAPMorph(V, T, F, solver="subtrees", device="cpu")
    fix_threads(one_thread, 1)
    morphs = {"subtrees": default, "subtrees_2_threads": two_threads,
              "sequential": wm.ARAPMorph(V, T, F, solver="sequential", device="cpu"),
              "cholmod": wm.ARAPMorph(V, T, F, solver="cholmod", device="cpu")}
    m = default.solver.size
    _, _, fills = ordering.choose_factor(matrix)
    out = {"vertices": int(V.shape[0]), "faces": int(F.shape[0]), "unknowns": int(m),
           "held_out": name.split("-")[0] in ("icosphere",),
           "order": default.solver.order_name, "threads": default.solver.threads,
           "parallel_share": default.solver.parallel_share,
           "fill": {f.name: {"nnz": f.nnz, "tree_height": f.height} for f in fills},
           "factor_nnz": {k: morphs[k].solver.factor_nnz for k in ("subtrees", "sequential")},
           "setup_s": {k: morphs[k].setup_times for k in ("subtrees", "sequential")}}
    rng = np.random.default_rng(1)
    cholmod = morphs["cholmod"].solver.cholesky
    for k in (1, 64):
        b = rng.standard_normal((m, k, 3))
        rhs = {kind: wp.array(b, dtype=wp.vec3d, device="cpu") for kind in morphs}
        b_flat = np.ascontiguousarray(b.reshape(m, 3 * k))
        x_flat = np.empty_like(b_flat)
        fns = {kind: (lambda s=morphs[kind].solver, r=rhs[kind]: s.solve(r)) for kind in morphs if kind != "cholmod"}
        if one_thread is not default:
            fns["subtrees_1_thread"] = lambda s=one_thread.solver, r=wp.array(b, dtype=wp.vec3d, device="cpu"): s.solve(r)
        fns["cholmod_raw"] = lambda: cholmod.solve(b_flat, x_flat)
        out[f"solve_{3 * k}_columns"] = interleaved_medians(fns, repeats if k == 1 else max(3, repeats // 3), rotate=True)
    ts = np.linspace(0.0, 1.0, 64)
    frame_out = np.empty((V.shape[0], 3))
    b_flat = np.ascontiguousarray(rng.standard_normal((m, 3)))
    x_flat = np.empty_like(b_flat)
    # each ratio from one interleaved loop: frames beside CHOLMOD's solve, batches beside frames
    frames = interleaved_medians({"frame": lambda: default(0.37, out=frame_out),
                                  "frame_2_threads": lambda: two_threads(0.37, out=frame_out),
                                  "frame_1_thread": lambda: one_thread(0.37, out=frame_out),
                                  "cholmod_raw": lambda: cholmod.solve(b_flat, x_flat)}, repeats, rotate=True)
    batches = interleaved_medians({"frame": lambda: default(0.37, out=frame_out),
                                   "batch64": lambda: default.batch(ts),
                                   "batch64_solved": lambda: default.batch(ts, interpolate=False)},
                                  max(3, repeats // 3), rotate=True)
    out["frame"] = frames["frame"]
    out["frame_2_threads"] = frames["frame_2_threads"]
    out["frame_1_thread"] = frames["frame_1_thread"]
    out["cholmod_beside_frames"] = frames["cholmod_raw"]
    out["frame_beside_batches"] = batches["frame"]
    out["batch64_per_frame"] = batches["batch64"] / 64
    out["batch64_solved_per_frame"] = batches["batch64_solved"] / 64
    nodes = default._interpolation_nodes(ts)
    out["batch64_nodes"] = 0 if nodes is None else int(nodes.size)
    interpolated, solved = default.batch(ts), default.batch(ts, interpolate=False)
    out["batch64_interpolated_miss"] = max(float(default._normal.end_misses(a, b).max()) for a, b in zip(interpolated, solved))
    (out["first_batch64_per_frame"], out["first_batch64_out_per_frame"],
     out["frame_beside_first_batches"]) = first_batch(V, T, F, ts, default)
    out["stages"] = default.time_stages(repeats=repeats)
    out["cpu_stages_1_thread"] = cpu_time_stages(one_thread, repeats)
    chosen = default.solver._choices.get(("solve", 1))  # the adaptive choice's running means, ms
    out["solve_choice_ms"] = None if chosen is None else {t: None if v is None else 1e3 * v
                                                          for t, v in chosen.seconds.items()}
    split = default._buffers(1).split_choice.seconds
    out["face_split_choice_ms"] = {t: None if v is None else 1e3 * v for t, v in split.items()}
    whole = default._buffers(1).frame_choice.seconds
    out["frame_choice_ms"] = {t: None if v is None else 1e3 * v for t, v in whole.items()}
    stage_sum = sum(out["stages"][s] for s in ("face_rhs", "gather", "solve", "scatter"))
    cpu = out["cpu_stages_1_thread"]
    cpu_sum = sum(cpu[s] for s in ("face_rhs", "gather", "solve", "scatter"))
    ref = out["solve_3_columns"]["cholmod_raw"]
    out["ratios"] = {
        "solve_3_vs_cholmod": out["solve_3_columns"]["subtrees"] / ref,
        "solve_3_2_threads_vs_cholmod": out["solve_3_columns"]["subtrees_2_threads"] / ref,
        "solve_3_sequential_vs_cholmod": out["solve_3_columns"]["sequential"] / ref,
        "solve_192_vs_cholmod": out["solve_192_columns"]["subtrees"] / out["solve_192_columns"]["cholmod_raw"],
        "frame_vs_cholmod_solve": out["frame"] / out["cholmod_beside_frames"],
        "frame_2_threads_vs_cholmod_solve": out["frame_2_threads"] / out["cholmod_beside_frames"],
        "frame_1_thread_vs_cholmod_solve": out["frame_1_thread"] / out["cholmod_beside_frames"],
        "batch64_per_frame_vs_frame": out["batch64_per_frame"] / out["frame_beside_batches"],
        "batch64_solved_per_frame_vs_frame": out["batch64_solved_per_frame"] / out["frame_beside_batches"],
        "first_batch64_per_frame_vs_frame": out["first_batch64_per_frame"] / out["frame_beside_first_batches"],
        "first_batch64_out_per_frame_vs_frame": out["first_batch64_out_per_frame"] / out["frame_beside_first_batches"],
        "face_rhs_plus_gather_ns_per_face": 1e9 * (out["stages"]["face_rhs"] + out["stages"]["gather"]) / F.shape[0],
        "whole_minus_stages_ms": 1e3 * (out["stages"]["whole"] - stage_sum),
        "cpu_whole_minus_stages_ms": 1e3 * (cpu["whole"] - cpu_sum),
        "cpu_face_rhs_ns_per_face": 1e9 * (cpu["face_rhs"] + cpu["gather"]) / F.shape[0],
    }
    out["load_average"] = [load_before, os.getloadavg()[0]]
    return name, out


def _choice(ms):
    """'a / b ms' of a TimedChoice's running means, the faster in bold; '1 thread' if never split."""
    if ms is None or ms.get(2) is None and ms.get("2") is None:
        return "1 thread"
    one, two = (ms.get(t, ms.get(str(t))) for t in (1, 2))
    if one is None:
        return f"– / {two:.2f} ms"
    cells = [f"{one:.2f}", f"{two:.2f}"]
    cells[0 if one <= two else 1] = f"**{cells[0 if one <= two else 1]}**"
    return " / ".join(cells) + " ms"


def markdown(results):
    """The results as a markdown table, one column per mesh."""
    names = list(results["meshes"])
    rows = [
        ("vertices", lambda e: f"{e['vertices']:,}"),
        ("kept out of tuning", lambda e: "yes" if e["held_out"] else "no"),
        ("a frame: 1 / 2 threads, running means", lambda e: _choice(e.get("frame_choice_ms"))),
        ("order chosen (nnz of L)", lambda e: f"{e['order']} ({e['factor_nnz']['subtrees'] / 1e6:.2f}M)"),
        ("minimum degree's nnz of L", lambda e: f"{e['fill']['mmd']['nnz'] / 1e6:.2f}M"),
        ("3-column solve (default)", lambda e: f"{1e3 * e['solve_3_columns']['subtrees']:.2f} ms"),
        ("3-column solve, 1 thread", lambda e: f"{1e3 * e['solve_3_columns'].get('subtrees_1_thread', e['solve_3_columns']['subtrees']):.2f} ms"),
        ("3-column solve, always 2 threads", lambda e: f"{1e3 * e['solve_3_columns']['subtrees_2_threads']:.2f} ms"),
        ("0.2's solve (sequential)", lambda e: f"{1e3 * e['solve_3_columns']['sequential']:.2f} ms"),
        ("CHOLMOD 3-column solve", lambda e: f"{1e3 * e['solve_3_columns']['cholmod_raw']:.2f} ms"),
        ("**solve (default) / CHOLMOD** (target ≤ 0.8)", lambda e: f"**{e['ratios']['solve_3_vs_cholmod']:.2f}**"),
        ("solve always 2 threads / CHOLMOD", lambda e: f"{e['ratios']['solve_3_2_threads_vs_cholmod']:.2f}"),
        ("192 columns / CHOLMOD's", lambda e: f"{e['ratios']['solve_192_vs_cholmod']:.2f}"),
        ("whole frame", lambda e: f"{1e3 * e['frame']:.2f} ms"),
        ("CHOLMOD solve beside the frames", lambda e: f"{1e3 * e['cholmod_beside_frames']:.2f} ms"),
        ("**frame / CHOLMOD solve** (target ≤ 1.5)", lambda e: f"**{e['ratios']['frame_vs_cholmod_solve']:.2f}**"),
        ("frame always 2 threads / CHOLMOD solve", lambda e: f"{e['ratios']['frame_2_threads_vs_cholmod_solve']:.2f}"),
        ("frame always 1 thread / CHOLMOD solve", lambda e: f"{e['ratios']['frame_1_thread_vs_cholmod_solve']:.2f}"),
        ("**batch(64) per frame / frame** (target ≤ 0.3)",
         lambda e: f"**{e['ratios']['batch64_per_frame_vs_frame']:.2f}**"),
        ("batch(64) frames solved at (Chebyshev nodes and a check)", lambda e: f"{e['batch64_nodes'] + 1}"),
        ("their largest miss of the solved frames (of the bounding box)", lambda e: f"{e['batch64_interpolated_miss']:.1e}"),
        ("batch(64, interpolate=False) per frame / frame", lambda e: f"{e['ratios']['batch64_solved_per_frame_vs_frame']:.2f}"),
        ("first batch(64) of a morph / frame", lambda e: f"{e['ratios']['first_batch64_per_frame_vs_frame']:.2f}"),
        ("the same into a caller's array (out=) / frame",
         lambda e: f"{e['ratios']['first_batch64_out_per_frame_vs_frame']:.2f}"),
        ("per-face shares, ns a face (target ≤ 25)", lambda e: f"{e['ratios']['face_rhs_plus_gather_ns_per_face']:.1f}"),
        ("per-face shares, CPU time, ns a face", lambda e: f"{e['ratios']['cpu_face_rhs_ns_per_face']:.1f}"),
        ("frame minus its stages (target ≤ 0.3 ms)", lambda e: f"{e['ratios']['whole_minus_stages_ms']:.2f} ms"),
        ("the same in CPU time, one thread", lambda e: f"{e['ratios']['cpu_whole_minus_stages_ms']:.2f} ms"),
        ("load average (before, after)", lambda e: f"{e['load_average'][0]:.1f}, {e['load_average'][1]:.1f}"),
    ]
    lines = [f"Machine: {results['machine']['cpu']}, {results['machine']['cores']} cores, "
             f"{results['machine']['date']}; wall-clock medians, interleaved in one process.", "",
             "| | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for label, cell in rows:
        lines.append(f"| {label} | " + " | ".join(cell(results["meshes"][n]) for n in names) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    run_from_command_line(__doc__, bench, markdown, "horse,face,bar,tube,sphere",
                          "bench/results/cpu/solve_vs_cholmod.json", lambda entry: entry["ratios"], argv)


def run_from_command_line(doc, bench_case, table, meshes, out, summary, argv=None):
    """``run_meshes`` with ``--meshes``, ``--repeats`` and ``--out`` from the
    command line (``meshes``, 21 and ``out`` by default)."""
    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--meshes", default=meshes)
    parser.add_argument("--repeats", type=int, default=21)
    parser.add_argument("--out", default=out)
    args = parser.parse_args(argv)
    run_meshes(bench_case, table, args.meshes.split(","), args.repeats, args.out, summary)


def run_meshes(bench_case, table, meshes, repeats, out, summary):
    """``bench_case(load_case(mesh), repeats)`` for each mesh, the results
    written to ``out`` (.json) and its .md (``table(results)``) after each."""
    results = {"machine": machine(wm.runtime.resolve_device("cpu")), "meshes": {}}
    path = pathlib.Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    for mesh in meshes:
        name, entry = bench_case(load_case(mesh), repeats)
        results["meshes"][name] = entry
        print(name, json.dumps(summary(entry)), flush=True)
        path.write_text(json.dumps(results, indent=1))
        path.with_suffix(".md").write_text(table(results))


if __name__ == "__main__":
    main()
