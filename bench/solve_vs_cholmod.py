"""The default solve against CHOLMOD on the same matrix, side by side.

    python bench/solve_vs_cholmod.py [--meshes bar,face] [--out bench/results/cpu/solve_vs_cholmod.json]

For each mesh: one ARAPMorph per solver ("sequential", "levels", "cholmod":
the same H, exact zeros dropped), then, interleaved so that load on the
machine hits all alike, the median time of a 3-column solve (one frame), a
192-column solve (64 frames), a whole frame and batch(64) per frame. CHOLMOD
is timed through cholespy directly on numpy arrays (its own copies only).
Needs cholespy (pip install "warpmorph[cholmod]").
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
from run import machine  # noqa: E402

import warpmorph as wm  # noqa: E402

FACE_PAIR = pathlib.Path(__file__).resolve().parents[2] / "shared" / "meshes"


def load_case(name):
    if name == "bar":
        return meshes.bent_bar(200_000)
    if name == "face":
        src, faces = wm.load_mesh(FACE_PAIR / "face-poses-3.obj")
        tgt, _ = wm.load_mesh(FACE_PAIR / "face-poses-6.obj")
        return "face-3-6", src, tgt, faces
    if name == "horse":
        return meshes.horse()
    raise SystemExit(f"unknown mesh {name!r}")


def interleaved_medians(fns, repeats):
    """Median seconds of each callable, run in turn ``repeats`` times."""
    runs = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            start = time.perf_counter()
            fn()
            runs[name].append(time.perf_counter() - start)
    return {name: float(np.median(r)) for name, r in runs.items()}


def bench(case, repeats):
    name, V, T, F = case
    morphs = {kind: wm.ARAPMorph(V, T, F, solver=kind, device="cpu") for kind in ("sequential", "levels", "cholmod")}
    m = morphs["sequential"].solver.size
    rng = np.random.default_rng(1)
    out = {"vertices": int(V.shape[0]), "faces": int(F.shape[0]), "unknowns": int(m),
           "factor_nnz": {k: morphs[k].solver.factor_nnz for k in ("sequential", "levels")},
           "levels": morphs["levels"].solver.levels, "launches": morphs["levels"].solver.launches}
    for k in (1, 64):
        b = rng.standard_normal((m, k, 3))
        rhs = {kind: wp.array(b, dtype=wp.vec3d, device="cpu") for kind in ("sequential", "levels")}
        cholmod = morphs["cholmod"].solver.cholesky
        b_flat = np.ascontiguousarray(b.reshape(m, 3 * k))
        x_flat = np.empty_like(b_flat)
        fns = {
            "sequential": lambda: morphs["sequential"].solver.solve(rhs["sequential"]),
            "cholmod_raw": lambda: cholmod.solve(b_flat, x_flat),
            "cholmod_wrapped": lambda: morphs["cholmod"].solver.solve(rhs["levels"]),
        }
        if k == 1:
            fns["levels"] = lambda: morphs["levels"].solver.solve(rhs["levels"])
        out[f"solve_{3 * k}_columns"] = interleaved_medians(fns, repeats if k == 1 else max(3, repeats // 3))
    ts = np.linspace(0.0, 1.0, 64)
    frame_out = np.empty((V.shape[0], 3))
    batch_out = np.empty((64, V.shape[0], 3))
    seq = morphs["sequential"]
    whole = interleaved_medians({"frame": lambda: seq(0.37, out=frame_out),
                                 "batch64": lambda: seq.batch(ts, out=batch_out)}, max(3, repeats // 3))
    out["frame"] = whole["frame"]
    out["batch64_per_frame"] = whole["batch64"] / 64
    out["stages"] = seq.time_stages(repeats=repeats)
    ref = out["solve_3_columns"]["cholmod_raw"]
    out["ratios"] = {
        "solve_3_vs_cholmod": out["solve_3_columns"]["sequential"] / ref,
        "solve_192_vs_cholmod": out["solve_192_columns"]["sequential"] / out["solve_192_columns"]["cholmod_raw"],
        "frame_vs_cholmod_solve": out["frame"] / ref,
        "batch64_per_frame_vs_frame": out["batch64_per_frame"] / out["frame"],
        "face_rhs_plus_gather_ns_per_face": 1e9 * (out["stages"]["face_rhs"] + out["stages"]["gather"]) / F.shape[0],
    }
    return name, out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--meshes", default="bar,face")
    parser.add_argument("--repeats", type=int, default=21)
    parser.add_argument("--out", default="bench/results/cpu/solve_vs_cholmod.json")
    args = parser.parse_args(argv)
    results = {"machine": machine(wm.runtime.resolve_device("cpu")), "meshes": {}}
    for mesh in args.meshes.split(","):
        name, entry = bench(load_case(mesh), args.repeats)
        results["meshes"][name] = entry
        print(name, json.dumps(entry["ratios"]), flush=True)
        pathlib.Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        pathlib.Path(args.out).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
