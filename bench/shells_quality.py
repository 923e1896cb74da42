"""The shell-space refinement against linear and ARAP (issue 20): quality and cost.

Per pair and t (0.25, 0.5, 0.75): the per-edge length error
``|l(t) - L(t)| / L(t)`` (mean / p99 / max, ``warpmorph.quality``) of linear,
ARAP (default options) and ARAP + ``refine="shells"``; the mean dihedral
error ``|wrap(theta - Theta(t))|`` (radians, every hinge, unweighted) of ARAP
and shells; at t = 0.5 the enclosed volume's deviation from the mean of the
poses' volumes (holes capped). Then the issue's targets per pair, and the
cost of a frame against an ARAP frame (medians of interleaved runs, one
process).

Pairs: the ten pairs of face poses 1, 2, 3, 6, 9 from ``../shared/meshes``,
the horse (poses-1 -> poses-3, gallop-0001 -> gallop-0012), the mirrored
horse, a bent and a twisted bar (``warpmorph.shapes``). Defaults were tuned
(``--sweep``) on the TUNING pairs; the face pairs with pose 9 and the
mirrored horse are held out.

Run: ``python bench/shells_quality.py [--sweep] [--out FILE] [--quick]``
"""

import argparse
import itertools
import os
import pathlib
import platform
import sys
import time
import warnings

import numpy as np
import warp as wp

import warpmorph as wm
from warpmorph import shapes
from warpmorph.io import datasets
from warpmorph.quality import edge_error_stats, edge_length_error, enclosed_volume
from warpmorph.refine import shells
from warpmorph.refine.targets import ShellTargets, dihedral_angles, wrap
from warpmorph.runtime import median_seconds

ROOT = pathlib.Path(__file__).resolve().parent.parent
SHARED = pathlib.Path(os.environ.get("WARPMORPH_SHARED_MESHES", ROOT.parent / "shared" / "meshes"))
TIMES = (0.25, 0.5, 0.75)
#: Mean dihedral errors are compared as (shells + this) / (ARAP + this), radians.
DIHEDRAL_FLOOR = 1e-4
#: The scheme before 2026-12-15's third session: 3 steps of 3 CG iterations, preconditioned by H alone.
PREVIOUS = (3, 3, 0.0)
FACE_POSES = (1, 2, 3, 6, 9)
HELD_OUT = tuple(f"face {a} -> {b}" for a, b in itertools.combinations(FACE_POSES, 2) if 9 in (a, b)) + (
    "horse poses-1 -> poses-3 mirrored",)


def pairs(meshes=SHARED, quick=False, tuning=False):
    """(name, loader) of every pair; a loader gives (source, target, faces)."""
    out = []
    for a, b in itertools.combinations(FACE_POSES, 2):
        def face(a=a, b=b):
            src, faces = wm.load_mesh(f"{meshes}/face-poses-{a}.obj")
            tgt, _ = wm.load_mesh(f"{meshes}/face-poses-{b}.obj")
            return src, tgt, faces
        out.append((f"face {a} -> {b}", face))

    def horse(a, b, mirror=False):
        src, tgt, faces = datasets.horse_pair(a, b)
        tgt = np.array(tgt, dtype=np.float64)
        if mirror:
            tgt[:, 0] *= -1.0
        return src, tgt, faces

    out.append(("horse poses-1 -> poses-3", lambda: horse("poses-1", "poses-3")))
    out.append(("horse gallop-0001 -> gallop-0012", lambda: horse("gallop-0001", "gallop-0012")))
    out.append(("horse poses-1 -> poses-3 mirrored", lambda: horse("poses-1", "poses-3", True)))

    def bar(kind):
        v, f = shapes.bar_with_faces(10_000)
        return v, (shapes.bend(v, 0.8 * np.pi) if kind == "bent" else shapes.twist(v, 0.75 * np.pi)), f

    out.append(("bar 10k faces bent 0.8 pi", lambda: bar("bent")))
    out.append(("bar 10k faces twisted 0.75 pi", lambda: bar("twisted")))
    if quick:
        keep = {"face 2 -> 3", "face 2 -> 9", "horse poses-1 -> poses-3", "horse poses-1 -> poses-3 mirrored",
                "bar 10k faces bent 0.8 pi"}
        out = [p for p in out if p[0] in keep]
    if tuning:
        keep = {"face 1 -> 2", "face 2 -> 3", "face 3 -> 6", "horse poses-1 -> poses-3",
                "horse gallop-0001 -> gallop-0012", "bar 10k faces bent 0.8 pi", "bar 10k faces twisted 0.75 pi"}
        out = [p for p in out if p[0] in keep]
    return out


def build(src, tgt, faces, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wm.InvertedFacesWarning)
        return wm.ARAPMorph(src, tgt, faces, **options)


def dihedral_error(frame, targets, t):
    """Mean |wrap(theta - Theta(t))| over every hinge, radians."""
    _, theta_t = targets.at(t)
    return float(np.abs(wrap(dihedral_angles(frame, targets.hinge) - theta_t)).mean())


def volume_deviation(frame, src, tgt, faces):
    """|V(frame) - (V0 + V1) / 2| / |(V0 + V1) / 2|, holes capped; None without a volume."""
    try:
        v0, v1, v = (enclosed_volume(p, faces, cap_holes=True) for p in (src, tgt, frame))
    except ValueError:
        return None
    return abs(v - 0.5 * (v0 + v1)) / abs(0.5 * (v0 + v1))


def frame_numbers(frames, src, tgt, faces, targets, times):
    return [dict(edge=edge_error_stats(edge_length_error(fr, src, tgt, faces, t)),
                 dihedral=dihedral_error(fr, targets, t)) for fr, t in zip(frames, times)]


def evaluate(src, tgt, faces, times=TIMES, configs=()):
    """Numbers of linear, ARAP and one shells morph per (K, cg, w, edge floor, volume weight, blocks) of
    ``configs`` (cg: an int or (first step, later steps); blocks: the block-Jacobi weight)."""
    times = np.asarray(times, dtype=np.float64)
    targets = ShellTargets(src, tgt, faces)
    linear = [(1 - t) * src + t * tgt for t in times]
    arap = build(src, tgt, faces)
    arap_frames = arap.batch(times)
    half = int(np.argmin(np.abs(times - 0.5)))
    out = dict(linear=frame_numbers(linear, src, tgt, faces, targets, times),
               arap=frame_numbers(arap_frames, src, tgt, faces, targets, times),
               arap_volume=volume_deviation(arap_frames[half], src, tgt, faces), shells={})
    by_weight = {}
    for K, cg, w, floor, vw, jac in configs:
        if w not in by_weight:
            by_weight[w] = build(src, tgt, faces, refine="shells", bending_weight=w)
        morph = by_weight[w]
        morph._refiner.iterations, morph._refiner.cg_iterations, morph._refiner.jacobi = K, cg, jac
        morph._refiner.set_edge_floor(floor)
        morph._refiner.set_volume_weight(vw)
        frames = morph.batch(times)
        out["shells"][K, cg, w, floor, vw, jac] = dict(frames=frame_numbers(frames, src, tgt, faces, targets, times),
                                              volume=volume_deviation(frames[half], src, tgt, faces))
    return out


def targets_met(r, key):
    """The issue's targets for one pair and config: dict name -> (met, worst ratio over t)."""
    s = r["shells"][key]["frames"]
    mean = max(a["edge"].mean / b["edge"].mean for a, b in zip(s, r["arap"]))
    p99 = max(a["edge"].p99 / b["edge"].p99 for a, b in zip(s, r["arap"]))
    worst_max = max(a["edge"].max / b["edge"].max for a, b in zip(s, r["linear"]))
    # the bars bend without error under ARAP: a ratio of two numbers near 0 says nothing
    dihedral = max((a["dihedral"] + DIHEDRAL_FLOOR) / (b["dihedral"] + DIHEDRAL_FLOOR) for a, b in zip(s, r["arap"]))
    out = {"mean <= 0.5x ARAP": (mean <= 0.5, mean), "p99 <= 0.5x ARAP": (p99 <= 0.5, p99),
           "max <= linear": (worst_max <= 1.0, worst_max), "dihedral <= ARAP": (dihedral <= 1.0, dihedral)}
    va, vs = r["arap_volume"], r["shells"][key]["volume"]
    if va is not None and vs is not None:
        out["volume within ARAP's"] = (vs <= va, vs / va if va > 0 else float("inf"))
    return out


def _cell(s):
    return f"{s.mean:.4f} / {s.p99:.3f} / {s.max:.2f}"


def quality_table(results, key):
    lines = ["| pair | t | linear | ARAP default | shells | dihedral ARAP / shells (rad) |",
             "|---|---:|---|---|---|---|"]
    for name, r in results:
        for i, t in enumerate(TIMES):
            s = r["shells"][key]["frames"][i]
            lines.append(f"| {name}{' (held out)' if name in HELD_OUT else ''} | {t:g} | "
                         f"{_cell(r['linear'][i]['edge'])} | {_cell(r['arap'][i]['edge'])} | {_cell(s['edge'])} | "
                         f"{r['arap'][i]['dihedral']:.4f} / {s['dihedral']:.4f} |")
    return "\n".join(lines)


def targets_table(results, key):
    names = list(targets_met(results[0][1], key))
    lines = ["| pair | " + " | ".join(names) + " | volume deviation at 0.5, ARAP / shells |",
             "|---|" + "---|" * (len(names) + 1)]
    for name, r in results:
        met = targets_met(r, key)
        cells = [f"{'met' if met[n][0] else 'MISSED'} ({met[n][1]:.2f})" if n in met else "-" for n in names]
        va, vs = r["arap_volume"], r["shells"][key]["volume"]
        vol = "-" if va is None or vs is None else f"{100 * va:.2f} % / {100 * vs:.2f} %"
        lines.append(f"| {name}{' (held out)' if name in HELD_OUT else ''} | " + " | ".join(cells) + f" | {vol} |")
    return "\n".join(lines)


def solves(K, cg):
    """Preconditioner solves of K steps with the CG schedule ``cg`` (an int, or (first, later))."""
    first, later = (cg, cg) if np.ndim(cg) == 0 else cg
    return first + (K - 1) * later


def _schedule(cg):
    return str(cg) if np.ndim(cg) == 0 else f"{cg[0]}, then {cg[1]}"


def counts_table(results, configs):
    """Pairs meeting each target per config: tuning pairs, held-out pairs."""
    names = list(targets_met(results[0][1], configs[0]))
    lines = ["| K | CG | blocks | pairs | " + " | ".join(names) + " |", "|---:|---|---:|---|" + "---:|" * len(names)]
    for key in configs:
        for label, keep in (("tuning", False), ("held out", True)):
            mets = [targets_met(r, key) for n, r in results if (n in HELD_OUT) == keep]
            cells = [f"{sum(m[n][0] for m in mets if n in m)} of {sum(n in m for m in mets)}" for n in names]
            lines.append(f"| {key[0]} | {_schedule(key[1])} | {key[5]:g} | {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def sweep_table(results, configs):
    """Per config, over the tuning pairs (not held out): the mean over pairs of the
    worst-over-t ratios, and how many pairs meet each target."""
    lines = ["| K | CG | blocks | w | edge floor | volume weight | solves | mean / ARAP | p99 / ARAP | max / linear "
             "| dihedral / ARAP | volume / ARAP's | pairs meeting mean, p99, max, dihedral, volume |",
             "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    tuning = [(n, r) for n, r in results if n not in HELD_OUT]
    for key in configs:
        mets = [targets_met(r, key) for _, r in tuning]
        names = ["mean <= 0.5x ARAP", "p99 <= 0.5x ARAP", "max <= linear", "dihedral <= ARAP"]
        ratios = [np.mean([m[n][1] for m in mets]) for n in names]
        volume = [m["volume within ARAP's"] for m in mets if "volume within ARAP's" in m]
        # the median: a pair whose ARAP frame holds its volume to round-off gives a ratio of two tiny numbers
        ratios.append(np.median([v[1] for v in volume]) if volume else float("nan"))
        counts = ", ".join(str(sum(m[n][0] for m in mets)) for n in names) + f", {sum(v[0] for v in volume)}"
        K, cg, w, floor, vw, jac = key
        lines.append(f"| {K} | {_schedule(cg)} | {jac:g} | {w:g} | {floor:g} | {vw:g} | {solves(K, cg)} | "
                     + " | ".join(f"{v:.2f}" for v in ratios) + f" | {counts} of {len(tuning)} |")
    return "\n".join(lines)


def cost_table(cases, repeats=7, iterations=(1, 2, 3)):
    """ms per frame at t = 0.37: ARAP, shells at each ``refine_iterations``
    (the default CG schedule; the CPU loops on ``ShellRefiner.threads``), the
    scheme before (3 steps of 3 CG iterations, H alone: ``PREVIOUS``), shells
    at the defaults with the loops on one thread, and per frame of a batch
    of 16 times in (0, 1); and at the defaults with a thread made per phase of
    the loops (``ShellRefiner.helper`` False) instead of the process's helper
    thread. Medians of interleaved runs, one process; each
    ratio is the median of the ratios of the rounds (the machine is shared)."""
    lines = ["| mesh | vertices | ARAP frame | " + " | ".join(f"shells K = {k}" for k in iterations)
             + " | before: 3 x 3, H alone"
             + f" | K = {shells.ITERATIONS}, loops on one thread | K = {shells.ITERATIONS}, a thread made per phase"
             " | batch(16) per frame: ARAP / shells | shells set-up (extra) |",
             "|---|---:|---:|" + "---:|" * len(iterations) + "---:|---:|---:|---:|---:|"]
    times = np.linspace(0.05, 0.95, 16)
    for name, load in cases:
        src, tgt, faces = load()
        arap = build(src, tgt, faces)
        refined = build(src, tgt, faces, refine="shells")
        r = refined._refiner
        out = np.empty_like(src)
        many = np.empty((times.size,) + src.shape)
        for morph in (arap, refined):
            morph(0.37, out=out)
            morph.batch(times, out=many)
        threads = r.threads
        runs = {k: [] for k in ("arap", "before", "one", "made", "batch arap", "batch") + tuple(iterations)}
        for _ in range(repeats):
            runs["arap"].append(median_seconds(lambda: arap(0.37, out=out), 3, arap.device))
            for k in iterations:
                r.iterations = k
                runs[k].append(median_seconds(lambda: refined(0.37, out=out), 3, arap.device))
            r.iterations, r.cg_iterations, r.jacobi = PREVIOUS
            runs["before"].append(median_seconds(lambda: refined(0.37, out=out), 3, arap.device))
            r.cg_iterations, r.jacobi = shells.CG_ITERATIONS, shells.JACOBI
            r.iterations, r.threads = shells.ITERATIONS, 1
            runs["one"].append(median_seconds(lambda: refined(0.37, out=out), 3, arap.device))
            r.threads, r.helper = threads, False
            runs["made"].append(median_seconds(lambda: refined(0.37, out=out), 3, arap.device))
            r.helper = True
            runs["batch arap"].append(median_seconds(lambda: arap.batch(times, out=many), 1, arap.device))
            runs["batch"].append(median_seconds(lambda: refined.batch(times, out=many), 1, arap.device))
        a = np.array(runs["arap"])

        def cell(key, base=a):
            value = np.array(runs[key])
            return f"{1e3 * float(np.median(value)):.0f} ms ({float(np.median(value / base)):.1f}x)"

        ab, sb = np.array(runs["batch arap"]), np.array(runs["batch"])
        lines.append(f"| {name} | {src.shape[0]} | {1e3 * float(np.median(a)):.1f} ms | "
                     + " | ".join(cell(k) for k in iterations)
                     + f" | {cell('before')} | {cell('one')} | {cell('made')} "
                     f"| {1e3 * float(np.median(ab)) / times.size:.1f} / "
                     f"{1e3 * float(np.median(sb)) / times.size:.0f} ms "
                     f"({float(np.median(sb / ab)):.0f}x) | {refined.setup_times['refine_setup']:.2f} s |")
        print(lines[-1], flush=True)
    return "\n".join(lines)


def cost_cases(meshes=SHARED):
    def face():
        src, faces = wm.load_mesh(f"{meshes}/face-poses-2.obj")
        tgt, _ = wm.load_mesh(f"{meshes}/face-poses-3.obj")
        return src, tgt, faces

    def bar(n):
        v, f = shapes.bar_with_faces(n)
        return v, shapes.bend(v, 0.8 * np.pi), f

    return [("face 2 -> 3", face), ("bar 100k faces, bent", lambda: bar(100_000)),
            ("bar 200k faces, bent", lambda: bar(200_000))]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sweep", action="store_true", help="tune: a grid of K, CG iterations and w")
    parser.add_argument("--sweep-bending", action="store_true", help="with --sweep: the bending and volume weights")
    parser.add_argument("--quick", action="store_true", help="five pairs only")
    parser.add_argument("--tuning", action="store_true", help="the seven tuning pairs only (with --sweep)")
    parser.add_argument("--sweep-few-solves", action="store_true",
                        help="with --sweep: schedules of 3 to 7 solves (a GPU frame's budget), H alone")
    parser.add_argument("--no-cost", action="store_true", help="skip the timing")
    parser.add_argument("--compare", action="store_true",
                        help="also the targets of the scheme before (3 x 3 CG iterations, H alone)")
    parser.add_argument("--out", help="also write the report (markdown) here")
    parser.add_argument("--meshes", default=str(SHARED))
    args = parser.parse_args()
    default = (shells.ITERATIONS, shells.CG_ITERATIONS, shells.BENDING_WEIGHT, shells.EDGE_FLOOR,
               shells.VOLUME_WEIGHT, shells.JACOBI)
    w, floor, vw = shells.BENDING_WEIGHT, shells.EDGE_FLOOR, shells.VOLUME_WEIGHT
    previous = PREVIOUS[:2] + (w, floor, vw, PREVIOUS[2])
    configs = [default]
    if args.sweep:
        # steps, CG schedule and the block-Jacobi weight at the weights above (bench/results/shells_schedule.md);
        # earlier grids: shells_sweep_volume.md (K x CG x volume weight), shells_sweep.md and
        # shells_sweep_pre_seams.md (w 0.03-0.3, floor 0.1-1, K x CG 2x2-4x4, no volume term)
        grid = [(3, 3, 0.0), (2, (7, 2), 0.0), (2, (6, 3), 0.0), (2, (8, 1), 0.0), (2, (6, 2), 0.0),
                (3, (6, 2), 0.0), (2, (5, 3), 0.0),
                (3, 3, 1.0), (2, (7, 2), 0.5), (2, (7, 2), 1.0), (2, (7, 2), 2.0), (2, (6, 3), 1.0),
                (2, (6, 2), 1.0), (2, (6, 2), 0.5), (2, (5, 3), 1.0), (2, (5, 2), 1.0), (1, 7, 1.0), (1, 9, 1.0),
                (3, (6, 2), 1.0), (3, (5, 2), 1.0), (3, (5, 2), 0.5), (3, (4, 2), 1.0), (3, (4, 2), 0.5),
                (3, (4, 1), 1.0), (4, (4, 1), 1.0)]
        configs = [(K, cg, w, floor, vw, jac) for K, cg, jac in grid]
        if args.sweep_few_solves:  # bench/results/shells_few_solves.md: what a 5 ms GPU frame could afford
            configs = [(K, cg, w, floor, vw, 0.0) for K, cg in ((1, 3), (2, (2, 1)), (1, 4), (2, (3, 1)),
                                                                (2, (4, 1)), (2, (3, 2)), (2, (5, 2)))]
        if args.sweep_bending:  # bench/results/shells_sweep_bending.md (before the schedule and the blocks)
            configs = [(3, 3, bw, floor, v, 0.0) for bw in (0.1, 0.15, 0.2) for v in (0.01, 0.02)]
        if default not in configs:
            configs.append(default)
    if args.compare and previous not in configs:
        configs.append(previous)
    results = []
    for name, load in pairs(args.meshes, args.quick, args.tuning):
        start = time.perf_counter()
        src, tgt, faces = load()
        results.append((name, evaluate(src, tgt, faces, configs=configs)))
        print(f"{name}: {time.perf_counter() - start:.1f} s", flush=True)
    parts = []
    if args.sweep:
        parts.append("## Sweep (tuning pairs only)\n\n" + sweep_table(results, configs))
        if any(n in HELD_OUT for n, _ in results):
            parts.append("## Pairs meeting each target, tuning and held out\n\n" + counts_table(results, configs))
    parts.append(f"## Quality at the defaults K = {default[0]}, CG = {_schedule(default[1])}, w = {default[2]:g}, "
                 f"edge floor {default[3]:g}, volume weight {default[4]:g}, blocks {default[5]:g}\n\n"
                 "Each cell: mean / p99 / max of the per-edge error.\n\n" + quality_table(results, default))
    parts.append("## The issue's targets (worst ratio over t = 0.25, 0.5, 0.75 in brackets)\n\n"
                 + targets_table(results, default))
    if args.compare:
        parts.append("## The same targets with the scheme before (3 steps of 3 CG iterations, H alone)\n\n"
                     + targets_table(results, previous) + "\n\n" + counts_table(results, [previous, default]))
    if not args.no_cost:
        parts.append("## Cost of a frame (CPU)\n\n" + cost_table(cost_cases(args.meshes)))
    text = "\n\n".join(parts)
    print(text)
    if args.out:
        header = (f"# Shell-space refinement: quality and cost\n\n`python bench/shells_quality.py "
                  f"{' '.join(sys.argv[1:])}` on {platform.processor() or platform.machine()} "
                  f"({os.cpu_count()} cores, shared with other jobs: timings are noisy), Warp {wp.config.version}, "
                  f"CPU device. Held out from tuning: {', '.join(HELD_OUT)}.\n\n")
        pathlib.Path(args.out).write_text(header + text + "\n")


if __name__ == "__main__":
    main()
