"""Consistent rotation branches: which way round each face turns.

The polar decomposition gives each face's rotation as a unit axis ``u`` and an
angle ``theta`` in ``[0, pi]``, the short arc. The same rotation is also the
turn by ``theta + 2 pi k`` about ``u`` for any integer ``k`` (``k = -1``: the
long way round, ``2 pi - theta`` about ``-u``). Interpolating ``t * theta``
needs the branch that agrees with the neighbours: a limb that turns by 190°
comes back from the polar decomposition as 170° the other way, and where
neighbours on either side of 180° pick opposite arcs the in-between frames
tear.

The choice here is phase unwrapping on the face graph (faces sharing an
edge), the quality-guided kind:

1. Each pair of neighbouring faces is weighted by how far apart their
   rotation vectors ``theta u`` are on the nearest branches
   (:func:`branch_distance`): small where both turn alike and the branch
   carries over without doubt; large across noisy, strongly stretched or
   folded regions, where the nearest branch is a coin toss, and between
   large turns about differing axes (the distance grows with the angle).
2. A minimum spanning tree of those weights, one per connected component,
   rooted at the component's face that turns least (its branch ``k = 0`` is
   the only sensible one), decides the branches: going down the tree each
   face takes the branch nearest its parent's. The tree crosses between
   faces whose rotations differ most only where it has to, so one bad pair
   no longer flips everything behind it (plain breadth-first propagation
   from one face does, and is often worse than no choice at all).

Along a tree edge the rotation vectors ``alpha u`` are compared on the
parent's oriented axis: the child's axis is flipped when it points against
the parent's, then the child's angle moves by the multiple of ``2 pi`` that
brings it within ``pi`` of the parent's. That step is the same whatever
branch the parent took, so the branches are sums along root paths: two
vectorised pointer-doubling passes (``log2(depth)`` numpy steps), no Python
loop over faces.

Unwrapping alone can run away: a field that winds (a mirror image turns each
face by twice its normal's angle to the mirror plane, so a loop of faces winds
by 720°) has no consistent branches, and the tree then stacks turns, up to
1040° on the mirrored horse. Two guards (:func:`_guard`) stop that: a tree
keeps its branches only if they tear fewer neighbour pairs (rotation vectors
more than ``TEAR`` apart) than the short arcs, and a face off its short arc
goes back to it wherever that tears fewer of its own neighbour pairs. Faces
the robust path treats (folded, thin, strongly stretched) are left out of the
trees altogether. Tear counts still miss a smooth field that turns a whole
region the long way (a mirrored sphere: half of it by up to 350°), so
``ARAPMorph`` finally compares its frame at t = 0.5 with the chosen branches
and with the short arcs (:func:`keep_branches`) and keeps, region by region
(each connected region of faces off their short arc), the better one.
"""

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import (
    breadth_first_order,
    connected_components,
    minimum_spanning_tree,
)

__all__ = ["branch_distance", "branch_regions", "consistent_rotations", "face_adjacency", "keep_branches"]

METHODS = ("tree", "bfs")

_TWO_PI = 2.0 * np.pi
# MST weights must be positive (scipy drops explicit zeros); pairs that only
# share a vertex are used only to join edge-connected pieces, after all others.
_MIN_WEIGHT = 1e-12
_VERTEX_ONLY_PENALTY = 10.0


def face_adjacency(faces):
    """Pairs of faces that share an edge.

    Parameters
    ----------
    faces : (f, 3) array_like of int

    Returns
    -------
    pairs : (p, 2) int64 array, ``pairs[:, 0] < pairs[:, 1]``, each pair once.
        Three or more faces on one edge are chained in index order.
    """
    faces = np.asarray(faces, dtype=np.int64)
    f = faces.shape[0]
    edges = np.sort(faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
    owner = np.repeat(np.arange(f, dtype=np.int64), 3)
    key = edges[:, 0] * (int(faces.max(initial=0)) + 1) + edges[:, 1]
    order = np.argsort(key, kind="stable")  # owners stay in increasing order within a key
    key, owner = key[order], owner[order]
    same = key[1:] == key[:-1]
    return _unique_pairs(owner[:-1][same], owner[1:][same])


def _vertex_links(faces):
    """Pairs of faces that share a vertex: the faces around each vertex chained in index order."""
    faces = np.asarray(faces, dtype=np.int64)
    owner = np.repeat(np.arange(faces.shape[0], dtype=np.int64), 3)
    vertex = faces.ravel()
    order = np.argsort(vertex, kind="stable")
    vertex, owner = vertex[order], owner[order]
    same = vertex[1:] == vertex[:-1]
    return _unique_pairs(owner[:-1][same], owner[1:][same])


def _unique_pairs(a, b):
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    keep = lo != hi
    lo, hi = lo[keep], hi[keep]
    span = int(hi.max(initial=0)) + 1
    key = np.unique(lo * span + hi)
    return np.column_stack([key // span, key % span])


def branch_distance(axis, angle, pairs):
    """How far apart two faces' rotation vectors are on their nearest branches.

    For a pair (i, j): ``min_k |theta_i u_i - (theta_j + 2 pi k) u_j|`` over
    ``k in {-1, 0}``, averaged with the same with i and j swapped. Unlike the
    geodesic angle it grows with the size of the turn: two 170° turns about
    axes 10° apart are about 0.5 rad apart, two 10° turns about the same two axes
    0.03 rad.

    Parameters
    ----------
    axis : (f, 3) unit axes; angle : (f,) angles in [0, pi] about them
    pairs : (p, 2) int, face indices

    Returns
    -------
    (p,) float64, radians
    """
    axis = np.asarray(axis, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)
    total = np.zeros(len(pairs))
    for i, j in ((0, 1), (1, 0)):
        ri = axis[pairs[:, i]] * angle[pairs[:, i], None]
        uj, aj = axis[pairs[:, j]], angle[pairs[:, j], None]
        near = np.linalg.norm(ri - uj * aj, axis=1)
        far = np.linalg.norm(ri - uj * (aj - _TWO_PI), axis=1)
        total += 0.5 * np.minimum(near, far)
    return total


def consistent_rotations(faces, axis, angle, method="tree", treated=None, guarded=True, pairs=None):
    """Choose each face's rotation branch so that neighbouring faces agree.

    Parameters
    ----------
    faces : (f, 3) array_like of int
    axis : (f, 3) array_like, unit rotation axes
    angle : (f,) array_like, rotation angles about ``axis`` (radians; usually
        the short arc in [0, pi], but any branch is accepted)
    method : "tree" (default): minimum spanning tree of the rotation
        differences, each component rooted at its face that turns least;
        "bfs": breadth-first tree from the same roots, every neighbour pair
        alike (kept to compare against; it is often worse than no choice).
    treated : (r,) array_like of int or None, faces whose rotation is not to
        be trusted (``warpmorph.setup.robust``): left out of the trees, so that no
        branch propagates across them, and kept on their short arc
    guarded : bool, default True: after unwrapping, keep a branch off the
        short arc only where the neighbours clearly support it (see
        :func:`_guard`); False: the plain tree unwrapping, to compare against
    pairs : (p, 2) int or None, ``face_adjacency(faces)`` if computed already

    Returns
    -------
    axis : (f, 3) float64, the same axes, flipped where the new angle would be negative
    angle : (f,) float64, ``>= 0``; the same rotation as the input, each face
        turning ``t * angle`` about ``axis`` on its chosen branch

    Notes
    -----
    Each face's rotation is unchanged at ``t = 1``: the new angle differs from
    the old one (about the same axis) by a multiple of ``2 pi``.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    faces = np.asarray(faces, dtype=np.int64)
    axis = np.asarray(axis, dtype=np.float64).reshape(-1, 3)
    angle = np.asarray(angle, dtype=np.float64).ravel()
    f = faces.shape[0]
    if axis.shape[0] != f or angle.shape[0] != f:
        raise ValueError(f"need one axis and one angle per face: {f} faces, {axis.shape[0]} axes, {angle.shape[0]} angles")
    # any branch in: back to the short arc, theta in [0, pi] about +-u
    theta = np.remainder(angle + np.pi, _TWO_PI) - np.pi
    axis = np.where((theta < 0.0)[:, None], -axis, axis)
    theta = np.abs(theta)
    if f == 0:
        return axis, theta
    trusted = np.ones(f, dtype=bool)
    if treated is not None:
        trusted[np.asarray(treated, dtype=np.int64)] = False

    if pairs is None:
        pairs = face_adjacency(faces)
    parent = _spanning_forest(faces, axis, theta, method, trusted, pairs)
    lifted = _unwrap_along_tree(parent, axis, theta)
    if guarded:
        lifted = _guard(parent, pairs[trusted[pairs[:, 0]] & trusted[pairs[:, 1]]], axis, theta, lifted)
    flip = lifted < 0.0
    return np.where(flip[:, None], -axis, axis), np.abs(lifted)


#: The time at which :func:`keep_branches` compares the morph's frames.
CHECK_TIME = 0.5
#: Relative slack on the mean and p99 within which :func:`keep_branches` lets a
#: smaller largest error decide.
KEEP_TOLERANCE = 0.01


def branch_regions(faces, off, pairs=None):
    """Connected regions of the faces off their short arc.

    Parameters
    ----------
    faces : (f, 3) int; off : (f,) bool, faces whose chosen branch is not the short arc
    pairs : (p, 2) int or None, ``face_adjacency(faces)`` if computed already

    Returns
    -------
    label : (f,) int64, the region of each face off its short arc (0 .. r-1), -1 elsewhere
    n_regions : int
    """
    faces = np.asarray(faces, dtype=np.int64)
    f = faces.shape[0]
    off = np.asarray(off, dtype=bool)
    if pairs is None:
        pairs = face_adjacency(faces)
    both = off[pairs[:, 0]] & off[pairs[:, 1]]
    _, piece = connected_components(_graph(pairs[both], np.ones(int(both.sum())), f), directed=False)
    label = np.full(f, -1, dtype=np.int64)
    pieces, label[off] = np.unique(piece[off], return_inverse=True)
    return label, int(pieces.size)


def keep_branches(source, target, faces, frame_short, frame_chosen, off, t=CHECK_TIME, pairs=None):
    """Region by region: whether the chosen branches make a morph no worse than the short arcs.

    The last guard against a branch choice that runs away: the frames at
    ``t`` of the same morph with the short arcs and with the chosen branches
    (one solve each, the factor made once) are compared around each region of
    faces off their short arc (:func:`branch_regions`): on the edges of the
    region's faces and of the faces that share a vertex with it. The error of
    an edge there is ``|l(t) - L(t)|`` (``L(t) = (1-t) l0 + t l1``, its blended
    rest length) over the mean ``L(t)`` of the region's edges: scale-free, and
    a needle (an edge far shorter than its neighbours) counts by its length,
    not by its own relative error, which rounding alone makes large. A region
    keeps its branches when the mean and 99th percentile of those errors are at
    most the short arcs', or within ``KEEP_TOLERANCE`` of them while the largest
    is no larger. Coordinates are normalised to the bounding box first, so any
    finite size gives the same verdict.

    Parameters
    ----------
    source, target : (n, 3) float64; faces : (f, 3) int
    frame_short, frame_chosen : (n, 3) float64, the two frames at ``t``
    off : (f,) bool, faces whose chosen branch is not the short arc
    t : float
    pairs : (p, 2) int or None, ``face_adjacency(faces)`` if computed already

    Returns
    -------
    (f,) bool, per face: keep its chosen branch (True on faces on the short arc)
    """
    faces = np.asarray(faces, dtype=np.int64)
    f = faces.shape[0]
    label, n_regions = branch_regions(faces, off, pairs)
    keep = np.ones(f, dtype=bool)
    if n_regions == 0:
        return keep
    poses = [np.asarray(x, dtype=np.float64) for x in (source, target, frame_short, frame_chosen)]
    stacked = np.concatenate(poses[:2])
    low, high = stacked.min(axis=0), stacked.max(axis=0)
    scale = float(np.max(high - low)) or 1.0
    source, target, frame_short, frame_chosen = ((x - 0.5 * (low + high)) / scale for x in poses)
    n = source.shape[0]
    # each region with the faces that share a vertex with it: (f, r) incidence
    incidence = sp.csr_matrix((np.ones(3 * f), (np.repeat(np.arange(f), 3), faces.ravel())), shape=(f, n))
    members = np.flatnonzero(label >= 0)
    in_region = sp.csr_matrix((np.ones(members.size), (members, label[members])), shape=(f, n_regions))
    around = (incidence @ (incidence.T @ in_region)) > 0  # (f, r)
    # the edges of those faces, once per region
    edges = np.sort(faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
    key = edges[:, 0] * n + edges[:, 1]
    unique_key, edge_of = np.unique(key, return_inverse=True)
    edge_face = sp.csr_matrix((np.ones(3 * f), (edge_of, np.repeat(np.arange(f), 3))), shape=(unique_key.size, f))
    edge_region = ((edge_face @ around) > 0).tocoo()
    ends = np.column_stack([unique_key // n, unique_key % n])[edge_region.row]
    region = edge_region.col

    def length(points):
        return np.linalg.norm(points[ends[:, 1]] - points[ends[:, 0]], axis=1)

    rest = (1.0 - t) * length(source) + t * length(target)
    mean_rest = np.bincount(region, rest, minlength=n_regions) / np.maximum(np.bincount(region, minlength=n_regions), 1)
    unit = np.where(mean_rest > 0, mean_rest, 1.0)[region]
    short = _group_stats(np.abs(length(frame_short) - rest) / unit, region, n_regions)
    chosen = _group_stats(np.abs(length(frame_chosen) - rest) / unit, region, n_regions)
    no_worse = (chosen[0] <= short[0]) & (chosen[1] <= short[1])
    close = (chosen[0] <= (1.0 + KEEP_TOLERANCE) * short[0]) & (chosen[1] <= (1.0 + KEEP_TOLERANCE) * short[1])
    keep[members] = (no_worse | (close & (chosen[2] <= short[2])))[label[members]]
    return keep


def _group_stats(values, label, n_labels):
    """Mean, 99th percentile (linear interpolation, as numpy's) and max of ``values`` per label, (3, c)."""
    count = np.bincount(label, minlength=n_labels)
    safe = np.maximum(count, 1)
    mean = np.bincount(label, values, minlength=n_labels) / safe
    order = np.lexsort((values, label))
    ordered = values[order]
    first = np.concatenate([[0], np.cumsum(count)[:-1]])
    position = 0.99 * (safe - 1)
    lo = np.floor(position).astype(np.int64)
    hi = np.minimum(lo + 1, safe - 1)
    frac = position - lo
    valid = count > 0
    p99 = np.where(valid, ordered[np.minimum(first + lo, len(values) - 1)] * (1 - frac)
                   + ordered[np.minimum(first + hi, len(values) - 1)] * frac, 0.0)
    top = np.where(valid, ordered[np.minimum(first + safe - 1, len(values) - 1)], 0.0)
    return np.stack([mean, p99, top])


#: No face is put on a branch that turns it by more than this (radians): one
#: full turn. A twist by up to 360° still unwraps; turns beyond it are what a
#: runaway unwrapping produces (the mirrored horse: 1040°).
MAX_TURN = 2.0 * np.pi

#: Neighbouring faces whose rotation vectors (on their chosen branches) lie
#: more than this far apart (radians) tear the in-between frames apart.
TEAR = 1.0


def _tears(rotvec, pairs):
    """Whether each neighbour pair tears: its rotation vectors more than TEAR apart, (p,) bool."""
    return np.linalg.norm(rotvec[pairs[:, 0]] - rotvec[pairs[:, 1]], axis=1) > TEAR


def _guard(parent, pairs, axis, theta, lifted):
    """Keep a branch off the short arc only where the neighbours clearly support it.

    1. Per tree (connected component of the spanning forest): the tree's
       branches are kept only when they tear fewer neighbour pairs than the
       short arcs do; otherwise the whole tree takes short arcs. A rotation
       field that winds (a mirror image: every face turned by twice its
       normal's angle to the mirror plane) has no consistent branches, and
       unwrapping it runs away to several turns.
    2. Face by face, a face off the short arc goes back to it unless that
       tears more of its neighbour pairs; repeated until nothing changes (faces
       only ever go back, so this ends).

    Returns the signed angles about ``axis``, (f,).
    """
    f = theta.shape[0]
    short = theta.copy()
    root = _roots(parent)
    lifted = lifted.copy()
    same_tree = root[pairs[:, 0]] == root[pairs[:, 1]]
    tree_tears = np.bincount(root[pairs[same_tree, 0]], _tears(axis * lifted[:, None], pairs[same_tree]),
                             minlength=f)
    short_tears = np.bincount(root[pairs[same_tree, 0]], _tears(axis * short[:, None], pairs[same_tree]),
                              minlength=f)
    reject = tree_tears >= short_tears
    reject &= tree_tears > 0  # a tree that tears nowhere keeps its branches
    lifted = np.where(reject[root], short, lifted)
    lifted = np.where(np.abs(lifted) > MAX_TURN, short, lifted)
    for _ in range(64):
        off = np.flatnonzero(lifted != short)
        if off.size == 0:
            break
        rotvec = axis * lifted[:, None]
        as_short = rotvec.copy()
        as_short[off] = axis[off] * short[off, None]
        now = _tears(rotvec, pairs)
        # tears of each pair if its first / second face alone went back to the short arc
        back_first = np.linalg.norm(as_short[pairs[:, 0]] - rotvec[pairs[:, 1]], axis=1) > TEAR
        back_second = np.linalg.norm(rotvec[pairs[:, 0]] - as_short[pairs[:, 1]], axis=1) > TEAR
        tears_now = np.bincount(pairs[:, 0], now, minlength=f) + np.bincount(pairs[:, 1], now, minlength=f)
        tears_back = (np.bincount(pairs[:, 0], back_first, minlength=f)
                      + np.bincount(pairs[:, 1], back_second, minlength=f))
        revert = off[tears_back[off] < tears_now[off]]
        if revert.size == 0:
            break
        lifted[revert] = short[revert]
    return lifted


def _roots(parent):
    """The root of each face's tree, (f,)."""
    root = np.where(parent >= 0, parent, np.arange(parent.shape[0]))
    while True:
        nxt = root[root]
        if np.array_equal(nxt, root):
            return root
        root = nxt


def _spanning_forest(faces, axis, theta, method, trusted, pairs):
    """Parent of each face in a spanning forest of the face graph, -1 at the roots.

    Each connected component is rooted at its face with the smallest angle.
    Untrusted faces are left out: each is a root of its own, so no branch
    propagates across them.
    """
    f = faces.shape[0]
    n_pieces, piece = connected_components(_graph(pairs, np.ones(len(pairs)), f), directed=False)
    both = trusted[pairs[:, 0]] & trusted[pairs[:, 1]]
    pairs = pairs[both]
    weight = branch_distance(axis, theta, pairs) + _MIN_WEIGHT if method == "tree" else np.ones(len(pairs))
    if n_pieces > 1:
        # pieces that touch only at a vertex morph as one: join them there, last
        links = _vertex_links(faces)
        links = links[(piece[links[:, 0]] != piece[links[:, 1]]) & trusted[links[:, 0]] & trusted[links[:, 1]]]
        link_weight = _VERTEX_ONLY_PENALTY + (
            branch_distance(axis, theta, links) if method == "tree" else np.ones(len(links))
        )
        pairs = np.concatenate([pairs, links])
        weight = np.concatenate([weight, link_weight])
    graph = _graph(pairs, weight, f)
    tree = minimum_spanning_tree(graph) if method == "tree" else graph
    n_comp, label = connected_components(tree, directed=False)
    # root of each component: its least-turning face (lowest index on ties)
    order = np.lexsort((np.arange(f), theta, label))
    first = np.flatnonzero(np.r_[True, label[order][1:] != label[order][:-1]])
    roots = order[first]
    # one search from a virtual node joined to every root gives all parents at once
    virtual = f
    tree = tree.tocoo()
    rows = np.concatenate([tree.row, np.full(n_comp, virtual)])
    cols = np.concatenate([tree.col, roots])
    joined = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(f + 1, f + 1))
    _, predecessors = breadth_first_order(joined, virtual, directed=False, return_predecessors=True)
    parent = predecessors[:f].astype(np.int64)
    parent[parent == virtual] = -1
    return parent


def _graph(pairs, weight, f):
    return sp.csr_matrix((weight, (pairs[:, 0], pairs[:, 1])), shape=(f, f))


def _unwrap_along_tree(parent, axis, theta):
    """Signed angle about ``axis`` of each face, on the branch nearest its parent's."""
    f = parent.shape[0]
    has_parent = parent >= 0
    up = np.where(has_parent, parent, np.arange(f))
    # 1. orient every axis along its root's: flip where it points against the parent's
    flip = has_parent & (np.einsum("fk,fk->f", axis, axis[up]) < 0.0)
    orientation = np.where(_path_sum(up, has_parent, flip.astype(np.int64)) % 2 == 1, -1.0, 1.0)
    oriented = orientation * theta  # angle about the oriented axis, in [-pi, pi]
    # 2. the step to the child's branch nearest the parent's: a multiple of 2 pi
    step = np.where(has_parent, np.rint((oriented[up] - oriented) / _TWO_PI), 0.0).astype(np.int64)
    turns = _path_sum(up, has_parent, step)
    return orientation * (oriented + _TWO_PI * turns)  # back about the face's own axis


def _path_sum(up, has_parent, value):
    """Sum of ``value`` over each face's path to its root (root included), by pointer doubling."""
    total = value.copy()
    ptr = up.copy()
    live = has_parent.copy()  # total does not yet reach the root
    while live.any():
        idx = np.flatnonzero(live)
        total[idx] += total[ptr[idx]]
        live[idx] = live[ptr[idx]]
        ptr[idx] = ptr[ptr[idx]]
    return total
