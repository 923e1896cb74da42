"""Meshes shipped inside the package (see ``warpmorph/data/README.md``)."""

from importlib import resources

import numpy as np

HORSE_POSES = ("gallop-0001", "gallop-0012", "poses-1", "poses-3")


def horse(pose):
    """One pose of the built-in horse.

    Parameters
    ----------
    pose : one of ``HORSE_POSES``

    Returns
    -------
    vertices : (8431, 3) float64
    faces : (16843, 3) int32, the same for every pose
    """
    if pose not in HORSE_POSES:
        raise ValueError(f"unknown horse pose {pose!r}; choose one of {HORSE_POSES}")
    with resources.files("warpmorph").joinpath("data/horse.npz").open("rb") as fh:
        data = np.load(fh)
        return data["horse_" + pose.replace("-", "_")], data["faces"]


def horse_pair(source="gallop-0001", target="gallop-0012"):
    """Two horse poses and their shared faces: (source, target, faces)."""
    src, faces = horse(source)
    tgt, _ = horse(target)
    return src, tgt, faces
