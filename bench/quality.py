"""Edge-length error of linear and ARAP morphs on any list of mesh pairs.

For each pair and each t, one row: the per-edge length error
``|l(t) - ((1-t) l0 + t l1)| / ((1-t) l0 + t l1)`` (mean / p99 / max,
``warpmorph.quality``) of the linear morph, of ARAP with default options, of
ARAP with ``consistent_rotations=False`` (the seed's short arcs), the largest
rotation angle the default chose, and the robust path's counts (folded faces,
faces given a low weight). Prints a markdown table; ``--out`` also writes it.

Pairs are ``SOURCE:TARGET`` (two mesh files with the same faces), with
``:mirror`` appended to negate the target's x coordinates (faces unchanged),
or ``horse:POSE:POSE`` for the built-in horse. Without pairs, the issue-11
table: the four face poses and the horse in ``../shared/meshes``.

Run: ``python bench/quality.py [PAIR ...] [--t 0.25,0.5,0.75] [--out FILE]``
"""

import argparse
import os
import pathlib
import platform
import time
import warnings

import numpy as np
import warp as wp

import warpmorph as wm
from warpmorph.io import datasets
from warpmorph.quality import edge_error_stats, edge_length_error

ROOT = pathlib.Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "meshes"


def default_pairs(meshes=SHARED):
    """The issue-11 table: face poses from ``meshes`` (a folder), the built-in horse."""
    face = [f"{meshes}/face-poses-{a}.obj:{meshes}/face-poses-{b}.obj" for a, b in ((2, 3), (2, 9), (3, 6), (6, 9))]
    return face + ["horse:poses-1:poses-3", "horse:gallop-0001:gallop-0012",
                   "horse:poses-1:poses-3:mirror", "horse:poses-1:poses-1:mirror"]


def load(spec):
    """(name, source, target, faces) of one pair spec (see the module docstring)."""
    parts = spec.split(":")
    mirror = parts[-1] == "mirror"
    if mirror:
        parts = parts[:-1]
    if parts[0] == "horse" and len(parts) == 3:
        src, tgt, faces = datasets.horse_pair(parts[1], parts[2])
        name = f"horse {parts[1]} -> {parts[2]}"
    elif len(parts) == 2:
        src, faces = wm.load_mesh(parts[0])
        tgt, tgt_faces = wm.load_mesh(parts[1])
        if not np.array_equal(faces, tgt_faces):
            raise SystemExit(f"{spec}: the two meshes do not share their faces")
        name = f"{_stem(parts[0])} -> {_stem(parts[1])}"
    else:
        raise SystemExit(f"bad pair {spec!r}: want SOURCE:TARGET[:mirror] or horse:POSE:POSE[:mirror]")
    tgt = np.array(tgt, dtype=np.float64)
    if mirror:
        tgt[:, 0] *= -1.0
        name += " mirrored in x"
    return name, np.asarray(src, np.float64), tgt, np.asarray(faces)


def _stem(path):
    return os.path.splitext(os.path.basename(path))[0]


def stats_over_times(frames, src, tgt, faces, times):
    return [edge_error_stats(edge_length_error(fr, src, tgt, faces, t)) for fr, t in zip(frames, times)]


def evaluate(src, tgt, faces, times):
    """Edge error stats per method and t, and the default morph's robust-path counts."""
    times = np.asarray(times, dtype=np.float64)
    linear = [(1 - t) * src + t * tgt for t in times]
    out = {"linear": stats_over_times(linear, src, tgt, faces, times)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wm.InvertedFacesWarning)
        start = time.perf_counter()
        default = wm.ARAPMorph(src, tgt, faces)
        out["setup_s"] = time.perf_counter() - start
        plain = wm.ARAPMorph(src, tgt, faces, consistent_rotations=False)
    out["default"] = stats_over_times(default.batch(times), src, tgt, faces, times)
    out["plain"] = stats_over_times(plain.batch(times), src, tgt, faces, times)
    out["largest_deg"] = float(np.degrees(default.rotation_angles.max()))
    out["folded"] = int(getattr(default, "folded_faces", np.empty(0)).size)
    out["robust"] = int(getattr(default, "robust_faces", np.empty(0)).size)
    return out


def _cell(s):
    return f"{s.mean:.4f} / {s.p99:.3f} / {s.max:.2f}"


def table(results, times):
    lines = [
        "| pair | t | linear | ARAP default | ARAP `consistent_rotations=False` | largest rotation (default) "
        "| folded / robust faces |",
        "|---|---:|---|---|---|---:|---:|",
    ]
    for name, r in results:
        for i, t in enumerate(times):
            lines.append(
                f"| {name} | {t:g} | {_cell(r['linear'][i])} | {_cell(r['default'][i])} | {_cell(r['plain'][i])} "
                f"| {r['largest_deg']:.0f}° | {r['folded']} / {r['robust']} |"
            )
    return "\n".join(lines)


def checks(results, times):
    """Per pair: ARAP default against linear (mean and p99 at most, max at most
    twice) and against ``consistent_rotations=False`` (worst excess over t)."""
    lines = ["| pair | default mean, p99 <= linear; max <= 2x linear (all t) "
             "| default vs consistent_rotations=False: worst mean / p99 excess over t |", "|---|---|---|"]
    for name, r in results:
        ok = all(d.mean <= lin.mean and d.p99 <= lin.p99 and d.max <= 2 * lin.max
                 for d, lin in zip(r["default"], r["linear"]))
        mean_excess = max(d.mean / p.mean - 1 for d, p in zip(r["default"], r["plain"]))
        p99_excess = max(d.p99 / p.p99 - 1 for d, p in zip(r["default"], r["plain"]))
        lines.append(f"| {name} | {'yes' if ok else 'no'} | {100 * mean_excess:+.1f} % / {100 * p99_excess:+.1f} % |")
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pairs", nargs="*", help="SOURCE:TARGET[:mirror] or horse:POSE:POSE[:mirror]")
    parser.add_argument("--t", default="0.25,0.5,0.75", help="comma-separated times (default 0.25,0.5,0.75)")
    parser.add_argument("--out", help="also write the table (markdown) to this file")
    parser.add_argument("--meshes", default=str(SHARED), help="folder of the face poses for the default pairs")
    args = parser.parse_args()
    times = [float(v) for v in args.t.split(",")]
    results = []
    for spec in args.pairs or default_pairs(args.meshes):
        name, src, tgt, faces = load(spec)
        results.append((name, evaluate(src, tgt, faces, times)))
        print(f"{name}: done (setup {results[-1][1]['setup_s']:.2f} s)", flush=True)
    text = table(results, times) + "\n\n" + checks(results, times)
    print(text)
    if args.out:
        header = (
            "# Edge-length error: linear and ARAP\n\n"
            f"`python bench/quality.py` on {platform.processor() or platform.machine()} "
            f"({os.cpu_count()} cores), Warp {wp.config.version}, CPU device. Each cell: mean / p99 / max of "
            "|l(t) - ((1-t) l0 + t l1)| / ((1-t) l0 + t l1) over all edges. 'folded / robust faces': "
            "`ARAPMorph.folded_faces.size` / `ARAPMorph.robust_faces.size` of the default morph.\n\n"
        )
        pathlib.Path(args.out).write_text(header + text + "\n")


if __name__ == "__main__":
    main()
