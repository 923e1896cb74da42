"""Benchmark meshes: procedural bars and icospheres at chosen face counts, and the horse."""

import numpy as np

from warpmorph import shapes
from warpmorph.io import datasets


def bent_bar(n_faces):
    """A square bar (8:1:1) near ``n_faces`` faces, bent by 0.8 pi: (name, source, target, faces)."""
    V, F = shapes.bar_with_faces(n_faces)
    return f"bar-{F.shape[0]}", V, shapes.bend(V, 0.8 * np.pi), F


def twisted_icosphere(subdivisions):
    """An icosphere twisted by 90 degrees about x: (name, source, target, faces)."""
    V, F = shapes.icosphere(subdivisions)
    return f"icosphere-{F.shape[0]}", V, shapes.twist(V, 0.5 * np.pi), F


def horse():
    """The built-in horse, gallop 0001 -> 0012: (name, source, target, faces)."""
    src, tgt, faces = datasets.horse_pair("gallop-0001", "gallop-0012")
    return f"horse-{faces.shape[0]}", src, tgt, faces


def suite(max_faces):
    """Bars at about 1k, 10k, 100k, 200k and 1M faces, icospheres of 1.3k to 82k
    faces, and the horse; those above ``max_faces`` left out.

    Icospheres stop at 82k faces: SuperLU's minimum-degree ordering fills a
    closed sphere far more than a bar (46 nonzeros a row at 10k vertices
    against 25), and the 328k-face sphere had not finished its benchmark after
    15 minutes here."""
    cases = [horse]
    cases += [lambda n=n: bent_bar(n) for n in (1_000, 10_000, 100_000, 200_000, 1_000_000)]
    cases += [lambda s=s: twisted_icosphere(s) for s in (3, 5, 6)]
    estimated = [16843] + [1_000, 10_000, 100_000, 200_000, 1_000_000] + [20 * 4**s for s in (3, 5, 6)]
    return [case for case, f in zip(cases, estimated) if f <= max_faces * 1.1]


def capped_tube(n_vertices, aspect=8.0):
    """A closed cylinder along x (radius 0.5, length ``aspect``), bent by 0.8 pi:
    rings of quads split into triangles, each end closed by a fan around a
    centre vertex; about ``n_vertices`` vertices. (name, source, target, faces)."""
    around = max(8, int(round(np.sqrt(n_vertices * np.pi / aspect))))
    rings = max(2, int(round(n_vertices / around)))
    phi = 2 * np.pi * np.arange(around) / around
    x = np.linspace(0.0, aspect, rings)
    ring = np.stack([np.zeros(around), 0.5 * np.cos(phi), 0.5 * np.sin(phi)], axis=1)
    V = np.concatenate([ring + np.array([xi, 0.0, 0.0]) for xi in x] + [[[0.0, 0.0, 0.0]], [[aspect, 0.0, 0.0]]])
    i, k = np.meshgrid(np.arange(rings - 1), np.arange(around), indexing="ij")
    a = i * around + k
    b = i * around + (k + 1) % around
    c, d = a + around, b + around
    side = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    first, last = rings * around, rings * around + 1
    k = np.arange(around)
    caps = np.concatenate([np.stack([np.full(around, first), (k + 1) % around, k], -1),
                           np.stack([np.full(around, last), (rings - 1) * around + k,
                                     (rings - 1) * around + (k + 1) % around], -1)])
    F = np.concatenate([side, caps]).astype(np.int64)
    return f"tube-{V.shape[0]}", V, shapes.bend(V, 0.8 * np.pi), F
