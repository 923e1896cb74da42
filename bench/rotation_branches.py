"""Rotations past 180°: edge-length errors with and without consistent rotation branches.

For each pair, four branch choices: the seed's short arcs
(``consistent_rotations=False``), plain breadth-first propagation from the
least-turning face (``method="bfs"``, unguarded), the minimum spanning tree
without the guards against runaway (``guarded=False``) and the guarded tree
(the default). The mirrored horse (target x negated) shows the runaway. Prints a markdown table (and writes it to
``bench/results/rotation_branches.md``) of the per-edge length error
``|l(t) - ((1-t) l0 + t l1)| / ((1-t) l0 + t l1)`` at t = 0.25, 0.5, 0.75
(mean / 99th percentile / max), for the procedural bars also the largest
vertex distance to the exact twist or bend by ``t`` times the angle, and
draws ``docs/rotation_branches.png``.

Run: ``python bench/rotation_branches.py [--no-picture]``
"""

import argparse
import pathlib
import platform
import time

import numpy as np
import warp as wp
from PIL import Image, ImageDraw

import warpmorph as wm
from warpmorph import shapes
from warpmorph.io import datasets
from warpmorph.quality import edge_error_stats, edge_length_error, unique_edges
from warpmorph.setup.rotation_branches import consistent_rotations

ROOT = pathlib.Path(__file__).resolve().parent.parent
TIMES = (0.25, 0.5, 0.75)
METHODS = ("short arc", "bfs", "tree unguarded", "tree")


def cases():
    """name -> (source, target, faces, exact(t) or None, length scale)."""
    bar, faces = shapes.bar(40, 4, 4)
    length = bar[:, 0].max()
    out = {}
    for pose_pair in (("poses-1", "poses-3"), ("gallop-0001", "gallop-0012")):
        src, tgt, f = datasets.horse_pair(*pose_pair)
        out[f"horse {pose_pair[0]} -> {pose_pair[1]}"] = (src, tgt, f, None, None)
    src, tgt, f = datasets.horse_pair("poses-1", "poses-3")
    out["horse poses-1 -> poses-3 mirrored in x"] = (src, tgt * np.array([-1.0, 1.0, 1.0]), f, None, None)
    out["bar 40x4x4 twisted 270°"] = (
        bar, shapes.twist(bar, np.radians(270)), faces, lambda t: shapes.twist(bar, np.radians(270 * t)), length
    )
    out["bar 40x4x4 bent 200°"] = (
        bar, shapes.bend(bar, np.radians(200)), faces, lambda t: shapes.bend(bar, np.radians(200 * t)), length
    )
    return out


def morphs(src, tgt, faces):
    """One ARAPMorph per branch choice, and the time each choice took (s)."""
    plain = wm.ARAPMorph(src, tgt, faces, consistent_rotations=False)
    axis, angle = plain.rotation_axes, plain.rotation_angles
    out = {"short arc": (plain, 0.0)}
    for method in ("bfs", "tree unguarded", "tree"):
        start = time.perf_counter()
        new_axis, new_angle = consistent_rotations(faces, axis, angle, method=method.split()[0],
                                                   treated=plain.robust_faces, guarded=method == "tree")
        seconds = time.perf_counter() - start
        if method == "tree":
            m = wm.ARAPMorph(src, tgt, faces)  # the default path (its frame check may fall back to short arcs)
        else:  # not offered by ARAPMorph: swap the branches into a plain morph
            m = wm.ARAPMorph(src, tgt, faces, consistent_rotations=False)
            m.set_rotations(new_axis, new_angle)
        out[method] = (m, seconds)
    return out


def evaluate():
    rows, frames_for_picture = [], {}
    for name, (src, tgt, faces, exact, length) in cases().items():
        by_method = morphs(src, tgt, faces)
        for method in METHODS:
            m, seconds = by_method[method]
            frames = m.batch(TIMES)
            stats = [edge_error_stats(edge_length_error(fr, src, tgt, faces, t)) for fr, t in zip(frames, TIMES)]
            dist = None
            if exact is not None:
                dist = [np.linalg.norm(fr - exact(t), axis=1).max() / length for fr, t in zip(frames, TIMES)]
            rows.append({
                "case": name, "method": method, "stats": stats, "dist": dist, "ms": 1e3 * seconds,
                "past_pi": int((m.rotation_angles > np.pi).sum()), "faces": len(faces),
            })
            frames_for_picture[name, method] = (frames[1], src, tgt, faces)
        if exact is not None:  # the floor: the exact twist or bend against the blended rest lengths
            frames = [exact(t) for t in TIMES]
            stats = [edge_error_stats(edge_length_error(fr, src, tgt, faces, t)) for fr, t in zip(frames, TIMES)]
            rows.append({"case": name, "method": "exact", "stats": stats, "dist": [0.0] * 3, "ms": 0.0,
                         "past_pi": None, "faces": len(faces)})
            frames_for_picture[name, "exact"] = (frames[1], src, tgt, faces)
    return rows, frames_for_picture


def table(rows):
    lines = [
        "| pair | branches | faces > 180° | t = 0.25 mean / p99 / max | t = 0.5 mean / p99 / max "
        "| t = 0.75 mean / p99 / max | max distance to exact / length (0.25, 0.5, 0.75) | choice ms |",
        "|---|---|---:|---|---|---|---|---:|",
    ]
    for r in rows:
        cells = [" / ".join(f"{v:.4f}" for v in s) for s in r["stats"]]
        dist = ", ".join(f"{d:.3f}" for d in r["dist"]) if r["dist"] else "–"
        ms = f"{r['ms']:.1f}" if r["method"] != "short arc" and r["method"] != "exact" else "–"
        past = "–" if r["past_pi"] is None else str(r["past_pi"])
        method = {"exact": "*exact deformation*"}.get(r["method"], r["method"])
        lines.append(f"| {r['case']} | {method} | {past} | " + " | ".join(cells) + f" | {dist} | {ms} |")
    return "\n".join(lines)


# -- picture: a tiny painter's-algorithm rasteriser --------------------------------


def _view(points, right, up):
    right, up = np.asarray(right, float), np.asarray(up, float)
    toward = np.cross(right, up)
    return np.column_stack([points @ right, points @ up, points @ toward])


def _heat(err, top=0.3):
    """Edge error 0 -> pale grey-blue, ``top`` and above -> red."""
    x = np.clip(err / top, 0, 1)[:, None]
    cold, mid, hot = np.array([0.78, 0.82, 0.90]), np.array([0.98, 0.75, 0.25]), np.array([0.85, 0.10, 0.08])
    return np.where(x < 0.5, cold + (mid - cold) * (2 * x), mid + (hot - mid) * (2 * x - 1))


def draw(points, faces, rgb, bounds, size, supersample=3):
    """Flat-shaded faces back to front (painter's algorithm), PIL image of ``size``."""
    w, h = size[0] * supersample, size[1] * supersample
    lo, hi = bounds
    scale = 0.9 * min(w / (hi[0] - lo[0]), h / (hi[1] - lo[1]))
    centre = 0.5 * (lo + hi)
    xy = np.column_stack([w / 2 + (points[:, 0] - centre[0]) * scale, h / 2 - (points[:, 1] - centre[1]) * scale])
    tri = points[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True) + 1e-300
    light = np.array([0.3, 0.5, 1.0]) / np.linalg.norm([0.3, 0.5, 1.0])
    shade = 0.35 + 0.65 * np.abs(normal @ light)
    colour = (np.clip(rgb * shade[:, None], 0, 1) * 255).astype(np.uint8)
    image = Image.new("RGB", (w, h), (255, 255, 255))
    pen = ImageDraw.Draw(image)
    corners = xy[faces]
    for j in np.argsort(tri[:, :, 2].mean(axis=1)):
        pen.polygon([tuple(p) for p in corners[j]], fill=tuple(int(c) for c in colour[j]))
    return image.resize(size, Image.LANCZOS)


def _face_edge_ids(faces):
    """Index into ``unique_edges(faces)`` of each face's three edges, (f, 3)."""
    edges = unique_edges(faces)
    n = int(faces.max()) + 1
    corners = np.sort(np.asarray(faces, dtype=np.int64)[:, [[0, 1], [1, 2], [2, 0]]], axis=2)
    return np.searchsorted(edges[:, 0] * n + edges[:, 1], corners[..., 0] * n + corners[..., 1])


def picture(frames, path):
    panels = [
        ("bar 40x4x4 twisted 270°", ([1, 0, 0], [0, 0.5, 0.866]), (420, 130)),
        ("bar 40x4x4 bent 200°", ([1, 0, 0], [0, 1, 0]), (420, 260)),
        ("horse poses-1 -> poses-3", ([0, 0, -1], [0, 1, 0]), (420, 300)),
    ]
    columns = [("short arc", "short arcs (consistent_rotations=False)"), ("tree", "consistent rotations (default)"),
               ("exact", "exact twist / bend by t times the angle")]
    tiles = []
    for case, (right, up), size in panels:
        views = []
        for method, _ in columns:
            if (case, method) not in frames:
                continue
            frame, src, tgt, faces = frames[case, method]
            err = edge_length_error(frame, src, tgt, faces, 0.5)
            face_err = err[_face_edge_ids(faces)].max(axis=1)
            views.append((_view(frame, right, up), faces, _heat(face_err)))
        pts = np.concatenate([v[0] for v in views])
        bounds = (pts[:, :2].min(axis=0), pts[:, :2].max(axis=0))
        tiles.append([draw(p, f, c, bounds, size) for p, f, c in views])
    tile_w = tiles[0][0].size[0]
    width = tile_w * len(columns)
    label_h = 44
    height = sum(row[0].size[1] for row in tiles) + label_h
    sheet = Image.new("RGB", (width, height), (255, 255, 255))
    pen = ImageDraw.Draw(sheet)
    pen.text((10, 6), "ARAP at t = 0.5; faces coloured by their worst edge-length error (pale: 0, red: 0.3 or more)",
             fill=(30, 30, 30))
    for k, (_, label) in enumerate(columns):
        pen.text((k * tile_w + 10, 26), label, fill=(30, 30, 30))
    y = label_h
    for row in tiles:
        for k, tile in enumerate(row):
            sheet.paste(tile, (k * tile_w, y))
        y += row[0].size[1]
    path.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(path, optimize=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-picture", action="store_true")
    args = parser.parse_args()
    rows, frames = evaluate()
    text = table(rows)
    header = (
        "# Rotation branches: edge-length error before and after\n\n"
        f"`python bench/rotation_branches.py` on {platform.processor() or platform.machine()}, "
        f"Warp {wp.config.version}, CPU device. Edge error = |l(t) - ((1-t) l0 + t l1)| / ((1-t) l0 + t l1) "
        "over all edges; 'faces > 180°' counts faces whose chosen turn is past 180°; 'choice ms' is "
        "the branch choice alone.\n\n"
    )
    print(text)
    out = ROOT / "bench" / "results" / "rotation_branches.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(header + text + "\n")
    if not args.no_picture:
        picture(frames, ROOT / "docs" / "rotation_branches.png")


if __name__ == "__main__":
    main()
