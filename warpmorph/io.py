"""Reading and writing meshes with trimesh, vertex order kept."""

import os

import numpy as np
import trimesh

from .errors import MeshError
from .mesh_checks import check_faces, check_pair, check_points

#: File extensions trimesh can read (OBJ, PLY, OFF, STL, GLB and more).
READABLE = tuple(sorted(trimesh.available_formats()))


def load_mesh(path):
    """Vertices and faces of one mesh file, order as in the file.

    Returns
    -------
    vertices : (n, 3) float64
    faces : (f, 3) int64

    Raises
    ------
    MeshError if the file is missing, unreadable or holds no triangles.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        raise MeshError(f"{path}: is a directory, not a mesh file")
    if not os.path.isfile(path):
        raise MeshError(f"{path}: no such file")
    if path.lower().endswith(".obj"):
        # trimesh splits OBJ files by material and re-indexes textured ones;
        # a morph needs the file's own vertex list, so OBJ is read here.
        return read_obj(path)
    options = {"fix_texture": False} if path.lower().endswith(".ply") else {}
    try:
        loaded = trimesh.load(path, process=False, force="mesh", maintain_order=True, **options)
    except Exception as exc:  # trimesh raises many types for bad files
        raise MeshError(f"{path}: cannot read as a mesh ({type(exc).__name__}: {exc})") from None
    vertices = np.asarray(getattr(loaded, "vertices", np.empty((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(loaded, "faces", np.empty((0, 3))), dtype=np.int64)
    if vertices.size == 0 or faces.size == 0:
        raise MeshError(f"{path}: holds no triangle mesh")
    return vertices, faces


def read_obj(path):
    """Vertices and triangles of a Wavefront OBJ file, exactly in file order.

    ``v`` lines give the vertices (extra numbers such as colours are ignored),
    ``f`` lines the faces: ``v``, ``v/vt``, ``v//vn`` and ``v/vt/vn`` forms,
    negative indices counted back from the vertices read so far, polygons
    split into a fan of triangles from their first corner. Everything else
    (textures, normals, groups, materials) is ignored.

    Returns
    -------
    vertices : (n, 3) float64
    faces : (f, 3) int64

    Raises
    ------
    MeshError naming the line of a malformed entry.
    """
    vertices, faces = [], []
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            for number, line in enumerate(fh, start=1):
                parts = line.split()
                if not parts:
                    continue
                if parts[0] == "v":
                    if len(parts) < 4:
                        raise MeshError(f"{path}, line {number}: a vertex needs three coordinates")
                    vertices.append((float(parts[1]), float(parts[2]), float(parts[3])))
                elif parts[0] == "f":
                    if len(parts) < 4:
                        raise MeshError(f"{path}, line {number}: a face needs at least three corners")
                    corners = []
                    for token in parts[1:]:
                        index = int(token.split("/", 1)[0])
                        corners.append(index - 1 if index > 0 else len(vertices) + index)
                    faces.extend((corners[0], corners[i], corners[i + 1]) for i in range(1, len(corners) - 1))
    except ValueError as exc:
        raise MeshError(f"{path}, line {number}: not a number ({exc})") from None
    except UnicodeError as exc:
        raise MeshError(f"{path}: cannot read as text ({exc})") from None
    if not vertices or not faces:
        raise MeshError(f"{path}: holds no triangle mesh")
    return np.array(vertices, dtype=np.float64), np.array(faces, dtype=np.int64)


def load_pair(source_path, target_path, allow_degenerate=False):
    """Read two conforming meshes (same faces, same vertex order).

    Parameters
    ----------
    source_path, target_path : str or os.PathLike
    allow_degenerate : bool, return meshes with zero-area or collinear faces
        too (``warpmorph info`` reports them); by default they are refused,
        since no morph can use them

    Returns
    -------
    source : (n, 3) float64
    target : (n, 3) float64
    faces : (f, 3) int32, from the source file

    Raises
    ------
    MeshError naming the first difference when the files do not conform.
    """
    src, src_faces = load_mesh(source_path)
    tgt, tgt_faces = load_mesh(target_path)
    if src.shape[0] != tgt.shape[0]:
        raise MeshError(
            f"{source_path} has {src.shape[0]} vertices but {target_path} has {tgt.shape[0]}: "
            "the meshes do not conform"
        )
    if src_faces.shape != tgt_faces.shape:
        raise MeshError(
            f"{source_path} has {src_faces.shape[0]} faces but {target_path} has {tgt_faces.shape[0]}: "
            "the meshes do not conform"
        )
    differ = np.flatnonzero((src_faces != tgt_faces).any(axis=1))
    if differ.size:
        j = differ[0]
        raise MeshError(
            f"face {j} differs: {src_faces[j].tolist()} in {source_path}, {tgt_faces[j].tolist()} in "
            f"{target_path} ({differ.size} faces differ): the meshes do not conform"
        )
    if allow_degenerate:
        return check_points(src, "source"), check_points(tgt, "target"), check_faces(src_faces, src.shape[0])
    return check_pair(src, tgt, src_faces)
