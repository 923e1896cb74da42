"""The lips and eyes of a face pair at t = 0.5: linear, ARAP before, ARAP now.

"Before" is the seed's plain form as main had it without the robust path:
every face on ``R_j(t) ((1-t) I + t S_j)`` with weight 1, short arcs
(``ReferenceARAP``, the seed; main's default branch choice was worse still,
see ``bench/results/quality.md``). "Now" is ``ARAPMorph`` with default options.
The picture is cropped to the region of the folded faces (the lips), raised
to take in the eyes, seen from the front.

Run: ``python bench/face_picture.py [SOURCE TARGET] [--t 0.5] [--out docs/face-lips-eyes.png]``
"""

import argparse
import pathlib
import warnings

import numpy as np

import warpmorph as wm
from warpmorph.io import render
from warpmorph.reference import ReferenceARAP

ROOT = pathlib.Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "meshes"


def crop(points, faces, chosen, top=None, margin=0.1):
    """Faces whose centroid lies, in x and y (the view plane), in the box around the
    chosen faces (central 96 %), its top raised to ``top`` (a y value) if given,
    grown by ``margin`` of its size."""
    centres = points[faces].mean(axis=1)[:, :2]
    lo, hi = np.percentile(centres[chosen], [2, 98], axis=0)
    if top is not None:
        hi[1] = max(hi[1], top)
    pad = margin * (hi - lo).max()
    inside = ((centres >= lo - pad) & (centres <= hi + pad)).all(axis=1)
    return np.flatnonzero(inside)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", nargs="?", default=str(SHARED / "face-poses-2.obj"))
    parser.add_argument("target", nargs="?", default=str(SHARED / "face-poses-3.obj"))
    parser.add_argument("--t", type=float, default=0.5)
    parser.add_argument("--height", type=int, default=420)
    parser.add_argument("--eyes", type=float, default=0.78,
                        help="top of the crop as a fraction of the face's height (0: the folds only)")
    parser.add_argument("--out", default=str(ROOT / "docs" / "face-lips-eyes.png"))
    args = parser.parse_args()
    src, faces = wm.load_mesh(args.source)
    tgt, _ = wm.load_mesh(args.target)
    t = args.t
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wm.InvertedFacesWarning)
        now = wm.ARAPMorph(src, tgt, faces)
    before = ReferenceARAP(src, tgt, faces, system="reduced")
    frames = {"linear": (1 - t) * src + t * tgt, "ARAP before": before(t), "ARAP now": now(t)}
    # the folds are at the mouth; the eyes sit at about 3/4 of the face's height
    y = src[:, 1]
    keep = crop(src, faces, now.folded_faces, top=y.min() + args.eyes * (y.max() - y.min()))
    used, local = np.unique(faces[keep], return_inverse=True)
    sub_faces = local.reshape(-1, 3)
    stacks = {name: fr[used][None] for name, fr in frames.items()}
    images = render.side_by_side_frames(stacks, sub_faces, [t], height=args.height, up="y", azimuth=0.0,
                                        elevation=0.0)
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(out, optimize=True)
    print(f"{out}: {len(keep)} of {len(faces)} faces, {images[0].size[0]}x{images[0].size[1]}")


if __name__ == "__main__":
    main()
