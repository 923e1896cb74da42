"""A plain numpy/scipy implementation of the seed's method, written apart from
the kernels: the tests check the Warp path against it and the benchmarks time
against it. Clarity over speed.

It imports nothing from the code it checks (its own input checks, frames,
polar decomposition and system). :class:`ReferenceARAP` is the seed exactly
(``ARAPMorph(robust=False, consistent_rotations=False)``);
:class:`RobustReferenceARAP` adds the robust path's per-face treatment, given
as input (which faces take the linear blend, what share of each face's term
is measured on its edges), so that the tests check how the morph *builds*
that treatment apart from how it *chooses* it.

It builds the seed's system literally: ``E(t) = sum_j ||A_j(t) - B_j||_F^2``
with ``B_j = V_j P_j^-1``, ``V_j`` the frame of the unknown vertices (extra
vertices included, or eliminated with ``system="reduced"``), as an explicit
sparse matrix ``G`` with ``B = G u`` row by row, then ``H = G^T G``.
"""

import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components
from scipy.spatial.transform import Rotation

#: Outside [0, 1] no principal stretch drops below this fraction of its value
#: at the nearer end (the same rule as the kernels').
STRETCH_FLOOR = 0.1
#: Times beyond this are refused (as by the morphs).
MAX_ABS_TIME = 1e6


def _check_inputs(source, target, faces, anchor):
    """The oracle's own input checks: arrays of the right shape, finite,
    faces with three distinct corners in range and nonzero area. ValueError."""
    source = np.array(source, dtype=np.float64)
    target = np.array(target, dtype=np.float64)
    faces = np.array(faces)
    for name, pts in (("source", source), ("target", target)):
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"{name}: vertices must have shape (n, 3), got {pts.shape}")
        bad = np.flatnonzero(~np.isfinite(pts).all(axis=1))
        if bad.size:
            raise ValueError(f"{name}: NaN or infinite coordinates at vertex {bad[:10].tolist()}")
    if source.shape != target.shape:
        raise ValueError(f"source has {source.shape[0]} vertices, target {target.shape[0]}")
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.shape[0] == 0 or faces.dtype.kind not in "iu":
        raise ValueError(f"faces must be a non-empty (f, 3) integer array, got {faces.shape} {faces.dtype}")
    faces = faces.astype(np.int64)
    n = source.shape[0]
    bad = np.flatnonzero(((faces < 0) | (faces >= n)).any(axis=1))
    if bad.size:
        raise ValueError(f"faces {bad[:10].tolist()} have corners outside 0..{n - 1}")
    bad = np.flatnonzero((faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2]))
    if bad.size:
        raise ValueError(f"faces {bad[:10].tolist()} repeat a corner")
    for name, pts in (("source", source), ("target", target)):
        a, b, c = (pts[faces[:, i]] for i in range(3))
        bad = np.flatnonzero(~(np.linalg.norm(np.cross(b - a, c - a), axis=1) > 0))
        if bad.size:
            raise ValueError(f"{name}: faces {bad[:10].tolist()} have zero area")
    anchor = int(anchor)
    if not 0 <= anchor < n:
        raise ValueError(f"anchor {anchor} is not a vertex (0..{n - 1})")
    return source, target, faces, anchor


def _check_time(t):
    t = float(t)
    if not np.isfinite(t):
        raise ValueError(f"t must be finite, got {t}")
    if abs(t) > MAX_ABS_TIME:
        raise ValueError(f"t = {t:g} is outside the accepted range [-{MAX_ABS_TIME:g}, {MAX_ABS_TIME:g}]")
    return t


def extra_vertices(points, faces):
    """``centroid + w * unit normal`` per face, ``w`` its mean edge length; (f, 3)."""
    a, b, c = (points[faces[:, i]] for i in range(3))
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    w = (np.linalg.norm(b - a, axis=1) + np.linalg.norm(c - b, axis=1) + np.linalg.norm(a - c, axis=1)) / 3
    return (a + b + c) / 3 + w[:, None] * normal


def frames(points, faces):
    """``[p_b - p_a, p_c - p_a, p_e - p_a]`` as columns, (f, 3, 3)."""
    a, b, c = (points[faces[:, i]] for i in range(3))
    e = extra_vertices(points, faces)
    return np.stack([b - a, c - a, e - a], axis=2)


def polar(affine):
    """``A = R S``, R proper rotations and S symmetric, via SVD; (f,3,3) each."""
    U, sigma, Vt = np.linalg.svd(affine)
    flip = np.linalg.det(U @ Vt) < 0
    U[flip, :, 2] *= -1  # numpy sorts singular values: the last is the smallest
    sigma[flip, 2] *= -1
    R = U @ Vt
    S = np.einsum("fji,fj,fjk->fik", Vt, sigma, Vt)
    return R, S


class ReferenceARAP:
    """The seed's method in numpy: same inputs and results as
    ``ARAPMorph(robust=False, consistent_rotations=False)``.

    Parameters
    ----------
    source, target : (n, 3) array_like
    faces : (f, 3) array_like of int
    anchor : int
    system : "full" (default, the seed's form) or "reduced"
    area_weighted : bool

    Every face turns by ``t theta_j`` on its short arc (``theta_j <= pi``).

    Attributes
    ----------
    setup_times : dict, seconds of each setup stage ("fits", "polar", "build_H", "factorize")
    treated : (r,) int64, the faces on the linear blend (empty here)
    """

    def __init__(self, source, target, faces, anchor=0, system="full", area_weighted=False):
        self._build(source, target, faces, anchor, system, area_weighted, np.empty(0, dtype=np.int64), None)

    def _build(self, source, target, faces, anchor, system, area_weighted, treated, seed_share):
        self.source, self.target, self.faces, anchor = _check_inputs(source, target, faces, anchor)
        self._inputs = (self.source, self.target, self.faces, anchor, system, area_weighted, treated, seed_share)
        n, f = self.source.shape[0], self.faces.shape[0]
        clock = [time.perf_counter()]
        self.setup_times = {}

        def lap(stage):
            clock.append(time.perf_counter())
            self.setup_times[stage] = clock[-1] - clock[-2]

        P_inv = np.linalg.inv(frames(self.source, self.faces))
        affine = frames(self.target, self.faces) @ P_inv
        lap("fits")
        R, self.stretch = polar(affine)
        self.rotvec = Rotation.from_matrix(R).as_rotvec()
        self.inverted_faces = np.flatnonzero(np.linalg.det(affine) < 0)
        self.affine = affine
        lap("polar")
        self.treated = treated

        # B_j[r, :] = sum over corners/extra vertex of u[r] * C_j[k, :]
        D = np.array([[-1.0, -1, -1], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
        C = np.einsum("kc,fcd->fkd", D, P_inv)  # (f, 4, 3)
        weight = np.ones(f)
        if area_weighted:
            a, b, c = (self.source[self.faces[:, i]] for i in range(3))
            weight = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        share = np.ones(f) if seed_share is None else seed_share
        edge_weight = weight * (1.0 - share)
        weight = weight * share
        C *= np.sqrt(weight)[:, None, None]
        if system == "reduced":
            u = C[:, 3] / np.linalg.norm(C[:, 3], axis=1, keepdims=True)
            proj = np.eye(3)[None] - u[:, :, None] * u[:, None, :]
            C = np.einsum("fkd,fde->fke", C[:, :3], proj)
            columns = self.faces.astype(np.int64)
            size = n
        elif system == "full":
            columns = np.column_stack([self.faces, n + np.arange(f)])
            size = n + f
        else:
            raise ValueError(f"system must be 'full' or 'reduced', got {system!r}")
        rows_per_face = C.shape[1]
        # G: (3f, size); row 3j + d holds C_j[k, d] in column of unknown k
        row = (3 * np.arange(f)[:, None, None] + np.arange(3)[None, None, :]).repeat(rows_per_face, 1)
        col = np.broadcast_to(columns[:, :, None], C.shape)
        self.G = sp.csr_matrix((C.ravel(), (row.ravel(), col.ravel())), shape=(3 * f, size))
        self.weight_sqrt = np.sqrt(weight)
        self._edges = None
        measured = np.flatnonzero(edge_weight > 0)
        if measured.size:
            # |(v_j - v_i) - A_j(t) (p_j - p_i)|^2 / s_j^2 over the face's edges, s_j^2 their mean square
            corners = self.faces[measured]
            ends = np.stack([corners[:, [0, 1]], corners[:, [0, 2]], corners[:, [1, 2]]], axis=1)  # (r, 3, 2)
            vectors = self.source[ends[:, :, 1]] - self.source[ends[:, :, 0]]  # (r, 3, 3)
            scale = np.sqrt(edge_weight[measured] / (np.einsum("fei,fei->f", vectors, vectors) / 3.0))
            r = measured.size
            rows_e = np.repeat(np.arange(3 * r), 2)
            cols_e = ends.reshape(-1)
            vals = (np.array([-1.0, 1.0])[None, None, :] * scale[:, None, None]).repeat(3, axis=1).reshape(-1)
            E = sp.csr_matrix((vals, (rows_e, cols_e)), shape=(3 * r, n))
            if size > n:
                E = sp.hstack([E, sp.csr_matrix((3 * r, size - n))]).tocsr()
            self._edges = (measured, vectors * scale[:, None, None])
            self.G = sp.vstack([self.G, E]).tocsr()

        # fixed: one anchor per component and the vertices no face uses
        adjacency = self.G.T @ self.G
        _, labels = connected_components(adjacency, directed=False)
        used = np.zeros(size, dtype=bool)
        used[columns.ravel()] = True
        fixed = ~used
        for label in np.unique(labels[used]):
            members = np.flatnonzero((labels == label) & used)
            fixed[anchor if anchor in members else members[0]] = True
        self.fixed = fixed
        self.free = np.flatnonzero(~fixed)
        H = (self.G.T @ self.G).tocsc()
        self.H_ff = H[self.free][:, self.free]
        self.H_fa = H[self.free][:, np.flatnonzero(fixed)]
        lap("build_H")
        self.lu = spla.splu(self.H_ff.tocsc())
        lap("factorize")
        self.size = size

    def __reduce__(self):
        # scipy's SuperLU factor cannot be pickled: a copy repeats the setup from the inputs
        return _rebuild, (type(self), self._inputs)

    def transforms(self, t):
        """``A_j(t) = R_j(t) ((1-t) I + t S_j)``, (f, 3, 3).

        Outside [0, 1] each principal stretch is clamped at
        ``STRETCH_FLOOR`` times its (positive) value at the nearer end.
        Faces the robust path treats: ``(1-t) I + t A_j``, at every t.
        """
        t = _check_time(t)
        R_t = Rotation.from_rotvec(t * self.rotvec).as_matrix()
        blend = (1 - t) * np.eye(3) + t * self.stretch
        if not 0.0 <= t <= 1.0:
            sigma, basis = np.linalg.eigh(self.stretch)
            end = sigma if t > 1.0 else np.ones_like(sigma)
            values = (1 - t) + t * sigma
            values = np.where(end > 0, np.maximum(values, STRETCH_FLOOR * end), values)
            blend = np.einsum("fij,fj,fkj->fik", basis, values, basis)
        out = R_t @ blend
        out[self.treated] = (1 - t) * np.eye(3) + t * self.affine[self.treated]
        return out

    def rhs(self, transforms):
        """``g = G^T a``, a the stacked rows of every ``A_j`` (then the edge
        terms' targets ``A_j(t) (p_j - p_i) / s_j``); (size, 3)."""
        A = transforms * self.weight_sqrt[:, None, None]
        # column r of a stacks row r of each A_j
        a = A.transpose(0, 2, 1).reshape(-1, 3)
        if self._edges is not None:
            measured, vectors = self._edges
            a = np.vstack([a, np.einsum("fij,fej->fei", transforms[measured], vectors).reshape(-1, 3)])
        return self.G.T @ a

    def solve(self, g, t):
        """All unknowns for right-hand side ``g`` at time ``t``; (size, 3)."""
        n = self.source.shape[0]
        positions = np.zeros((self.size, 3))
        positions[:n] = (1 - t) * self.source + t * self.target
        positions[self.free] = self.lu.solve(g[self.free] - self.H_fa @ positions[self.fixed])
        return positions

    def __call__(self, t):
        """The frame at ``t``, (n, 3) float64."""
        t = _check_time(t)
        return self.solve(self.rhs(self.transforms(t)), t)[: self.source.shape[0]]

    def batch(self, ts):
        """Frames at many ``t`` (one solve each), (k, n, 3) float64."""
        times = np.atleast_1d(np.asarray(ts, dtype=np.float64))
        if times.ndim != 1:
            raise ValueError(f"times must be one-dimensional, got shape {times.shape}")
        out = np.empty((times.size,) + self.source.shape)
        for i, t in enumerate(times):
            out[i] = self(t)
        return out

    @property
    def n_vertices(self):
        """Number of vertices, n."""
        return self.source.shape[0]


class RobustReferenceARAP(ReferenceARAP):
    """The seed's method with the robust path's per-face treatment, given as
    input (nothing of the robust path's choice is computed here).

    Parameters
    ----------
    source, target, faces, anchor, system, area_weighted : as :class:`ReferenceARAP`
    treated : (r,) array_like of int, faces on the linear blend ``(1-t) I + t A_j``
        at every t (``ARAPMorph.robust_faces``)
    seed_share : (f,) array_like in (0, 1] or None (all 1), the share of each
        face's weight in the seed's term ``||A_j(t) - B_j||_F^2``; the rest is
        measured on its edges, ``sum |(v_j - v_i) - A_j(t) (p_j - p_i)|^2 / s_j^2``
        with ``s_j^2`` the mean of its squared edge lengths (``ARAPMorph.face_weight``)
    """

    def __init__(self, source, target, faces, treated, seed_share=None, anchor=0, system="full",
                 area_weighted=False):
        treated = np.unique(np.asarray(treated, dtype=np.int64))
        share = None if seed_share is None else np.asarray(seed_share, dtype=np.float64)
        self._build(source, target, faces, anchor, system, area_weighted, treated, share)


def _rebuild(cls, inputs):
    morph = cls.__new__(cls)
    morph._build(*inputs)
    return morph
