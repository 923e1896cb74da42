"""Area weighting: does a sphere morph the same whatever its tessellation?

One smooth, non-isometric deformation of the unit sphere (a twist about z
growing towards the north pole, then a scale by 1.4, 1.0, 0.8) is applied to
uniform icospheres at subdivision 2, 3, 4 and to a *graded* icosphere (level 3,
vertices pulled towards the north pole: face areas differ 75-fold). Each is
morphed with and without area weighting; their vertices at t = 0.25, 0.5,
0.75 are compared with the same material points on a fine uniform icosphere
(level 5, 20480 faces, area weighted), after removing the mean offset (each
mesh pins a different material point as its anchor). Also: the coarse level-2
vertices against the same vertices of the level-4 mesh under the same weighting.

The morphs run on the numpy reference (``ReferenceARAP``, reduced system);
the last column is ARAPMorph's largest difference from it at t = 0.5.

Run: ``python bench/area_weighting.py``; writes ``bench/results/area_weighting.md``.
"""

import pathlib
import platform

import numpy as np
import warp as wp

import warpmorph as wm
from warpmorph import shapes
from warpmorph.reference import ReferenceARAP

ROOT = pathlib.Path(__file__).resolve().parent.parent
TIMES = (0.25, 0.5, 0.75)


def offsets(a, b):
    d = a - b
    d = np.linalg.norm(d - d.mean(axis=0), axis=1)
    return np.sqrt(np.mean(d**2)), d.max()


def main():
    Vr, Fr = shapes.icosphere(5)
    truth = ReferenceARAP(Vr, shapes.twisted_sphere(Vr), Fr, system="reduced", area_weighted=True)
    truth_frames = {t: truth(t) for t in TIMES}
    meshes = {f"icosphere {k} (uniform)": shapes.icosphere(k) for k in (2, 3, 4)}
    V3, F3 = shapes.icosphere(3)
    meshes["icosphere 3, graded"] = (shapes.graded_sphere(V3), F3)

    lines = [
        "| mesh | faces | area max/min | weighting | RMS / max distance to the fine mesh, t = 0.25 | t = 0.5 | t = 0.75 "
        "| ARAPMorph - reference, t = 0.5 |",
        "|---|---:|---:|---|---|---|---|---:|",
    ]
    coarse_frames = {}
    for name, (V, F) in meshes.items():
        face, bary = shapes.locate_on_sphere(V, Vr, Fr)
        areas = wm.arap.face_areas(V, F)
        for weighted in (False, True):
            ref = ReferenceARAP(V, shapes.twisted_sphere(V), F, system="reduced", area_weighted=weighted)
            cells = []
            for t in TIMES:
                frame = ref(t)
                coarse_frames[name, weighted, t] = frame
                rms, worst = offsets(frame, np.einsum("pk,pkd->pd", bary, truth_frames[t][Fr[face]]))
                cells.append(f"{rms:.2e} / {worst:.2e}")
            warp_diff = np.abs(wm.ARAPMorph(V, shapes.twisted_sphere(V), F, area_weighted=weighted)(0.5) - ref(0.5)).max()
            lines.append(
                f"| {name} | {len(F)} | {areas.max() / areas.min():.1f} | {'area' if weighted else 'none'} | "
                + " | ".join(cells) + f" | {warp_diff:.1e} |"
            )
    lines += ["", "Level-2 icosphere vertices against the same vertices of the level-4 mesh (same weighting):", "",
              "| weighting | t = 0.25 RMS / max | t = 0.5 | t = 0.75 |", "|---|---|---|---|"]
    n2 = len(meshes["icosphere 2 (uniform)"][0])
    for weighted in (False, True):
        cells = []
        for t in TIMES:
            a = coarse_frames["icosphere 2 (uniform)", weighted, t]
            b = coarse_frames["icosphere 4 (uniform)", weighted, t][:n2]
            cells.append("{:.2e} / {:.2e}".format(*offsets(a, b)))
        lines.append(f"| {'area' if weighted else 'none'} | " + " | ".join(cells) + " |")
    text = "\n".join(lines)
    print(text)
    header = (
        "# Area weighting: one sphere, several tessellations\n\n"
        f"`python bench/area_weighting.py` on {platform.processor() or platform.machine()}, Warp {wp.config.version}. "
        "Distances in units of the sphere radius (the deformation moves points by up to about 0.5).\n\n"
    )
    out = ROOT / "bench" / "results" / "area_weighting.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(header + text + "\n")


if __name__ == "__main__":
    main()
