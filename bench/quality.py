"""Edge-length error of linear and ARAP morphs on any list of mesh pairs.

For each pair and each t, one row: the per-edge length error
``|l(t) - ((1-t) l0 + t l1)| / ((1-t) l0 + t l1)`` (mean / p99 / max,
``warpmorph.quality``) of the linear morph, of the seed's method
(``ARAPMorph(robust=False, consistent_rotations=False)``), of ARAP with default
options, the largest rotation angle the default chose, and the robust path's
counts (folded faces, treated faces). Then the issue-17 targets per pair.
Prints markdown; ``--out`` also writes it.

Pairs are ``SOURCE:TARGET`` (two mesh files with the same faces), with
``:mirror`` appended to negate the target's x coordinates (faces unchanged),
or ``horse:POSE:POSE`` for the built-in horse, or ``bar:twist`` / ``bar:bend``
(a 40 x 4 x 4 bar twisted by 270 degrees / bent by 200). Without pairs, the
issue-17 table: every pair of the five face poses in ``../shared/meshes``, the
horse pairs, the mirrored horse and the bars.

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
from warpmorph import shapes
from warpmorph.io import datasets
from warpmorph.quality import edge_error_stats, edge_length_error

ROOT = pathlib.Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "meshes"


FACE_POSES = (1, 2, 3, 6, 9)
#: Held out from every choice of the robust path (issue 17): judged apart.
HELD_OUT = ("face-poses-9", "mirrored")


def default_pairs(meshes=SHARED):
    """The issue-17 table: all pairs of the face poses in ``meshes`` (a folder), the horse, the bars."""
    face = [f"{meshes}/face-poses-{a}.obj:{meshes}/face-poses-{b}.obj"
            for i, a in enumerate(FACE_POSES) for b in FACE_POSES[i + 1:]]
    return face + ["horse:poses-1:poses-3", "horse:gallop-0001:gallop-0012",
                   "horse:poses-1:poses-3:mirror", "horse:poses-1:poses-1:mirror", "bar:twist", "bar:bend"]


def load(spec):
    """(name, source, target, faces) of one pair spec (see the module docstring)."""
    parts = spec.split(":")
    mirror = parts[-1] == "mirror"
    if mirror:
        parts = parts[:-1]
    if parts[0] == "bar" and len(parts) == 2:
        src, faces = shapes.bar(40, 4, 4)
        if parts[1] == "twist":
            tgt, name = shapes.twist(src, np.radians(270.0)), "bar 40x4x4 twisted 270°"
        else:
            tgt, name = shapes.bend(src, np.radians(200.0)), "bar 40x4x4 bent 200°"
    elif parts[0] == "horse" and len(parts) == 3:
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
        seed = wm.ARAPMorph(src, tgt, faces, consistent_rotations=False, robust=False)
    out["default"] = stats_over_times(default.batch(times), src, tgt, faces, times)
    out["seed"] = stats_over_times(seed.batch(times), src, tgt, faces, times)
    out["largest_deg"] = float(np.degrees(default.rotation_angles.max()))
    out["folded"] = int(getattr(default, "folded_faces", np.empty(0)).size)
    out["robust"] = int(getattr(default, "robust_faces", np.empty(0)).size)
    return out


def _cell(s):
    return f"{s.mean:.4f} / {s.p99:.3f} / {s.max:.2f}"


def _held_out(name):
    return any(h in name for h in HELD_OUT)


def table(results, times):
    lines = [
        "| pair | t | linear | seed (`robust=False, consistent_rotations=False`) | ARAP default "
        "| largest rotation (default) | folded / treated faces |",
        "|---|---:|---|---|---|---:|---:|",
    ]
    for name, r in results:
        for i, t in enumerate(times):
            lines.append(
                f"| {name}{' (held out)' if _held_out(name) else ''} | {t:g} | {_cell(r['linear'][i])} "
                f"| {_cell(r['seed'][i])} | {_cell(r['default'][i])} "
                f"| {r['largest_deg']:.0f}° | {r['folded']} / {r['robust']} |"
            )
    return "\n".join(lines)


def checks(results, times):
    """Per pair, the issue-17 targets of the default. Face pairs, every t: mean
    and p99 at most linear's, max at most twice linear's. Other pairs at
    t = 0.5: mean and p99 at most 1.02x the seed's, max at most the larger of
    1.25x the seed's and linear's."""
    lines = ["| pair | target | met | worst ratio (mean / p99 / max against its bound) |", "|---|---|---|---|"]
    for name, r in results:
        if "face-poses" in name:
            target = "face: mean, p99 <= linear; max <= 2x linear (every t)"
            ratios = [(d.mean / lin.mean, d.p99 / lin.p99, d.max / (2 * lin.max))
                      for d, lin in zip(r["default"], r["linear"])]
        else:
            if 0.5 not in times:
                continue
            i = times.index(0.5)
            d, s, lin = r["default"][i], r["seed"][i], r["linear"][i]
            target = "t = 0.5: mean, p99 <= 1.02x seed; max <= max(1.25x seed, linear)"
            ratios = [(d.mean / (1.02 * s.mean), d.p99 / (1.02 * s.p99), d.max / max(1.25 * s.max, lin.max))]
        worst = np.max(np.array(ratios), axis=0)
        held = " (held out)" if _held_out(name) else ""
        lines.append(f"| {name}{held} | {target} | {'yes' if (worst <= 1.0).all() else 'no'} "
                     f"| {worst[0]:.2f} / {worst[1]:.2f} / {worst[2]:.2f} |")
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
            "`ARAPMorph.folded_faces.size` / `ARAPMorph.robust_faces.size` of the default morph. Held out "
            "from every choice of the robust path: face pose 9 (all its pairs) and the mirrored horse. The "
            "targets table: each ratio is the default's value over its bound (<= 1 meets it).\n\n"
        )
        pathlib.Path(args.out).write_text(header + text + "\n")


if __name__ == "__main__":
    main()
