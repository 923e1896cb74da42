"""Quality numbers for a morph frame: edge-length error and enclosed volume.

The edge-length error compares each edge of a frame at time ``t`` with the
linear blend of its rest lengths in the source and the target,

    ``e(t) = |l(t) - L(t)| / L(t)``,  ``L(t) = (1 - t) l0 + t l1``,

so a morph that keeps every edge "in between" its two rest lengths scores 0,
and a morph that shrinks or stretches edges (as linear blending does under
rotation) scores the relative length change. It is unitless; multiply by 100
for percent.
"""

from typing import NamedTuple

import numpy as np

from .mesh_checks import check_faces, check_points, check_time


class EdgeErrorStats(NamedTuple):
    """Summary of per-edge relative length errors (unitless, 0.01 = 1 %)."""

    mean: float
    p99: float
    max: float


def unique_edges(faces):
    """Undirected edges of a triangle mesh, each once, sorted.

    Parameters
    ----------
    faces : (f, 3) array_like of int

    Returns
    -------
    (e, 2) int64 array, ``edges[:, 0] < edges[:, 1]``, rows in lexicographic order
    """
    faces = np.asarray(faces, dtype=np.int64)
    pairs = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    pairs = np.sort(pairs, axis=1)
    return np.unique(pairs, axis=0)


def edge_lengths(points, edges):
    """Lengths of ``edges`` in one frame or many.

    Parameters
    ----------
    points : (n, 3) or (k, n, 3) array_like, vertex positions (any length unit)
    edges : (e, 2) array_like of int

    Returns
    -------
    (e,) or (k, e) float64, same unit as ``points``
    """
    points = np.asarray(points, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64)
    d = points[..., edges[:, 1], :] - points[..., edges[:, 0], :]
    return np.sqrt(np.einsum("...i,...i->...", d, d))


def edge_length_error(frame, source, target, faces, t):
    """Per-edge relative length error of ``frame`` against the blended rest lengths.

    Parameters
    ----------
    frame : (n, 3) array_like, the morph's vertices at time ``t``
    source, target : (n, 3) array_like, the two rest poses
    faces : (f, 3) array_like of int, shared by all three
    t : float, the frame's time (0 = source, 1 = target)

    Returns
    -------
    (e,) float64, ``|l(t) - L(t)| / L(t)`` per edge of ``unique_edges(faces)``;
    unitless.

    Raises
    ------
    ValueError (MeshError) for bad shapes or non-finite input, or when a
    blended rest length is zero.
    """
    t = check_time(t)
    frame = check_points(frame, "frame")
    source = check_points(source, "source")
    target = check_points(target, "target")
    if not frame.shape == source.shape == target.shape:
        raise ValueError(
            f"frame, source and target must have the same shape, got {frame.shape}, {source.shape}, {target.shape}"
        )
    faces = check_faces(faces, source.shape[0])
    edges = unique_edges(faces)
    rest = (1.0 - t) * edge_lengths(source, edges) + t * edge_lengths(target, edges)
    if not (rest > 0).all():
        j = int(np.flatnonzero(~(rest > 0))[0])
        raise ValueError(f"blended rest length of edge {edges[j].tolist()} is {rest[j]} at t = {t}; need > 0")
    return np.abs(edge_lengths(frame, edges) - rest) / rest


def edge_error_stats(errors):
    """Mean, 99th percentile and max of per-edge errors.

    Parameters
    ----------
    errors : (e,) array_like, e >= 1

    Returns
    -------
    EdgeErrorStats(mean, p99, max), floats
    """
    errors = np.asarray(errors, dtype=np.float64)
    if errors.size == 0:
        raise ValueError("no edges")
    return EdgeErrorStats(float(errors.mean()), float(np.percentile(errors, 99)), float(errors.max()))


def _directed_edges(faces):
    faces = np.asarray(faces, dtype=np.int64)
    return faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)


def is_closed(faces):
    """Whether the mesh is closed and consistently oriented.

    True when every undirected edge is shared by exactly two faces that use it
    in opposite directions (a watertight, orientable surface), so the enclosed
    volume is defined.

    Parameters
    ----------
    faces : (f, 3) array_like of int
    """
    faces = np.asarray(faces, dtype=np.int64)
    if faces.size == 0:
        return False
    directed = _directed_edges(faces)
    _, counts = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    if not (counts == 2).all():
        return False
    # each directed edge once: its twin runs the other way
    return np.unique(directed, axis=0).shape[0] == directed.shape[0]


def boundary_edges(faces):
    """Directed edges on the boundary (holes), as the faces run them.

    Parameters
    ----------
    faces : (f, 3) array_like of int

    Returns
    -------
    (b, 2) int64, edges ``(a, b)`` of some face whose reverse ``(b, a)`` no face has;
    empty for a closed mesh
    """
    directed = _directed_edges(faces)
    undirected, inverse, counts = np.unique(np.sort(directed, axis=1), axis=0, return_inverse=True,
                                            return_counts=True)
    return directed[counts[inverse.ravel()] == 1]


def hole_count(faces):
    """Number of boundary loops (holes): connected pieces of the boundary edges."""
    edges = boundary_edges(faces)
    if edges.size == 0:
        return 0
    return int(loop_labels(edges)[1])


def loop_labels(edges):
    """The connected loops of boundary ``edges`` ((b, 2) int vertex indices).

    Returns (edge_loop (b,) int, n_loops int, verts (m,) int: the vertices
    the edges touch, sorted, vertex_loop (m,) int: the loop of each)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    verts, local = np.unique(edges, return_inverse=True)
    local = local.reshape(-1, 2)
    m = verts.size
    graph = sp.coo_matrix((np.ones(len(local)), (local[:, 0], local[:, 1])), shape=(m, m))
    n, labels = connected_components(graph, directed=False)
    return labels[local[:, 0]], n, verts, labels


def enclosed_volume(points, faces, cap_holes=False):
    """Volume enclosed by a closed mesh (divergence theorem).

    ``V = sum_j  a_j . (b_j x c_j) / 6`` over faces; independent of where the
    origin is for a closed mesh. Positive for outward-oriented faces, negative
    for inward-oriented ones.

    Parameters
    ----------
    points : (n, 3) array_like, vertex positions (length unit ``u``)
    faces : (f, 3) array_like of int
    cap_holes : bool, for a consistently oriented mesh with holes: close each
        hole with a fan of triangles from the mean of its boundary vertices
        (in this frame) and return the volume of the capped surface

    Returns
    -------
    float, in ``u**3``

    Raises
    ------
    ValueError if the mesh is not closed (see :func:`is_closed`) and
    ``cap_holes`` is off, or cannot be capped (an edge shared by more than two
    faces, or faces that disagree on orientation).
    """
    points = check_points(points, "points")
    faces = check_faces(faces, points.shape[0]).astype(np.int64)
    # centre first: same volume, less cancellation for meshes far from the origin
    p = points - points.mean(axis=0)
    if not is_closed(faces):
        if not cap_holes:
            raise ValueError(
                "the mesh is not closed (some edge is not shared by exactly two faces): no enclosed volume"
            )
        directed = _directed_edges(faces)
        _, counts = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
        if (counts > 2).any() or np.unique(directed, axis=0).shape[0] != directed.shape[0]:
            raise ValueError("the mesh has edges shared by more than two faces or inconsistent orientation: "
                             "its holes cannot be capped")
        edges = boundary_edges(faces)
        loop, n_loops, verts, vertex_loop = loop_labels(edges)
        apex = np.zeros((n_loops, 3))
        np.add.at(apex, vertex_loop, p[verts])
        apex /= np.bincount(vertex_loop, minlength=n_loops)[:, None]
        # cap triangle (b, a, apex) runs each boundary edge (a, b) the other way
        a, b, c = p[edges[:, 1]], p[edges[:, 0]], apex[loop]
        cap = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    else:
        cap = 0.0
    a, b, c = p[faces[:, 0]], p[faces[:, 1]], p[faces[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0 + cap)


def frame_quality(frame, source, target, faces, t):
    """Quality numbers of one frame.

    Parameters
    ----------
    frame : (n, 3) array_like, the morph's vertices at ``t``
    source, target : (n, 3) array_like
    faces : (f, 3) array_like of int
    t : float

    Returns
    -------
    dict with ``edge_error`` (:class:`EdgeErrorStats`, unitless) and
    ``volume`` (float in length unit cubed; holes capped, see
    :func:`enclosed_volume`; None when the mesh cannot be closed)
    """
    stats = edge_error_stats(edge_length_error(frame, source, target, faces, t))
    return {"edge_error": stats, "volume": capped_volume(frame, faces)}


def capped_volume(points, faces):
    """:func:`enclosed_volume` with holes capped, or None where the mesh has none (inconsistent orientation,
    non-manifold edges); float in length unit cubed."""
    try:
        return enclosed_volume(points, faces, cap_holes=True)
    except ValueError:
        return None
