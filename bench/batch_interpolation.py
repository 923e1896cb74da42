"""Batches interpolated in t (``warpmorph/frame/interpolation.py``) against batches with every frame solved.

    python bench/batch_interpolation.py [--meshes horse,face,tube,sphere] [--device cpu] [--out FILE.md]

For each mesh, side by side in one process (interleaved, each round starting one callable later): a frame, batch(64)
interpolated (the default) and batch(64) with every frame solved (``interpolate=False``), each per frame; how many
frames the interpolated batch solved; its largest miss of the solved frames (relative to each piece's
bounding-box diagonal, as the ends' check measures it) and, where the mesh is small enough
(``--reference-below`` vertices), the miss of the numpy reference's frames by the seed's method
(``robust=False, consistent_rotations=False``) interpolated and solved; and the miss against the number of nodes K (the error bound's
K marked), on 64 times in [0, 1]. Meshes: those of ``solve_vs_cholmod.py`` plus, on a GPU, "bar-200k" and
"tube-200k" of ``gpu.py``; "sphere" was kept out of the tuning of the bound and the check.
"""

import argparse
import pathlib
import sys
import time

import numpy as np
import warp as wp

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

import meshes  # noqa: E402
from run import machine  # noqa: E402
from solve_vs_cholmod import load_case  # noqa: E402
from timing import interleaved_medians  # noqa: E402

import warpmorph as wm  # noqa: E402
from warpmorph.frame import interpolation  # noqa: E402
from warpmorph.reference import ReferenceARAP  # noqa: E402

GPU_MESHES = {"bar-200k": lambda: meshes.bent_bar(200_000), "tube-200k": lambda: meshes.capped_tube(100_000)}


def largest_miss(morph, frames, expected):
    return max(float(morph._normal.end_misses(a, b).max()) for a, b in zip(frames, expected))


def sweep(morph, ts, solved, counts):
    """The largest miss of the solved frames with K nodes (no check), for each K in ``counts``."""
    out = {}
    for count in counts:
        nodes = interpolation.chebyshev_nodes(float(ts.min()), float(ts.max()), count)
        at_nodes = morph.batch(nodes, interpolate=False)
        frames = (interpolation.interpolation_weights(nodes, ts) @ at_nodes.reshape(count, -1)).reshape(solved.shape)
        out[count] = largest_miss(morph, frames, solved)
    return out


def case(name, device, repeats, reference_below):
    label, source, target, faces = GPU_MESHES[name]() if name in GPU_MESHES else load_case(name)
    morph = wm.ARAPMorph(source, target, faces, device=device)
    ts = np.linspace(0.0, 1.0, 64)
    frame_out = np.empty((morph.n_vertices, 3))
    out_i, out_s = np.empty((64, morph.n_vertices, 3)), np.empty((64, morph.n_vertices, 3))
    times = interleaved_medians({"frame": lambda: morph(0.37, out=frame_out),
                                 "interpolated": lambda: morph.batch(ts, out=out_i),
                                 "solved": lambda: morph.batch(ts, interpolate=False, out=out_s)},
                                repeats, warm_up=True, rotate=True)
    nodes = morph._interpolation_nodes(ts)
    result = {"mesh": label, "vertices": morph.n_vertices, "faces": int(faces.shape[0]),
              "largest_angle": morph._largest_angle, "nodes": None if nodes is None else int(nodes.size),
              "frame_ms": 1e3 * times["frame"], "interpolated_ms": 1e3 * times["interpolated"] / 64,
              "solved_ms": 1e3 * times["solved"] / 64, "miss_of_solved": largest_miss(morph, out_i, out_s)}
    if morph.n_vertices <= reference_below:  # the reference is the seed's method: so is this morph
        plain = wm.ARAPMorph(source, target, faces, device=device, robust=False, consistent_rotations=False)
        reference = ReferenceARAP(source, target, faces, system="reduced")
        expected = [reference(t) for t in ts]
        result["miss_of_reference"] = largest_miss(plain, plain.batch(ts), expected)
        result["solved_miss_of_reference"] = largest_miss(plain, plain.batch(ts, interpolate=False), expected)
    if nodes is not None:
        result["sweep"] = sweep(morph, ts, out_s, range(max(4, nodes.size - 8), nodes.size + 3, 2))
    return result


def markdown(results, device, started):
    info = machine(wp.get_device(device))
    lines = [f"Machine: {info['cpu']}, {info['cores']} cores, device {info['device_name']}; Warp {info['warp']}, "
             f"numpy {info['numpy']}; {started} UTC; medians of interleaved rounds in one process.",
             "", "| mesh | vertices | largest angle | frame | batch(64) interpolated a frame | solved a frame | "
             "interpolated / frame | solved / frame | frames solved (nodes + check) | miss of solved frames | "
             "miss of the numpy reference (solved frames' own) |", "|---|" + "---:|" * 10]
    for r in results:
        ref = (f"{r['miss_of_reference']:.1e} ({r['solved_miss_of_reference']:.1e})" if "miss_of_reference" in r
               else "–")
        nodes = "–" if r["nodes"] is None else f"{r['nodes']} + 1"
        lines.append(f"| {r['mesh']} | {r['vertices']:,} | {r['largest_angle']:.2f} | {r['frame_ms']:.3f} ms | "
                     f"{r['interpolated_ms']:.3f} ms | {r['solved_ms']:.3f} ms | "
                     f"**{r['interpolated_ms'] / r['frame_ms']:.2f}** | {r['solved_ms'] / r['frame_ms']:.2f} | "
                     f"{nodes} | {r['miss_of_solved']:.1e} | {ref} |")
    lines += ["", "Miss of the solved frames with K nodes (no check; the chosen K in bold):", ""]
    for r in results:
        if "sweep" in r:
            cells = [f"**K={k}: {v:.1e}**" if k == r["nodes"] else f"K={k}: {v:.1e}" for k, v in r["sweep"].items()]
            lines.append(f"- {r['mesh']}: " + ", ".join(cells))
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshes", default="horse,face,tube,sphere")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--reference-below", type=int, default=30_000)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    started = time.strftime("%Y-%m-%d %H:%M", time.gmtime())
    results = []
    for name in args.meshes.split(","):
        results.append(case(name, args.device, args.repeats, args.reference_below))
        print(results[-1], flush=True)
    text = markdown(results, args.device, started)
    print(text)
    if args.out:
        pathlib.Path(args.out).write_text(text)


if __name__ == "__main__":
    main()
