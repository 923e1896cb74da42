"""A plain numpy/scipy implementation of the same method, written apart from
the kernels: the tests check the Warp path against it and the benchmarks time
against it. Clarity over speed.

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

from .mesh_checks import check_anchor, check_pair, check_time, check_times

#: Outside [0, 1] no principal stretch drops below this fraction of its value
#: at the nearer end (the same rule as the kernels').
STRETCH_FLOOR = 0.1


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
    """The numpy reference: same inputs and results as ``ARAPMorph``.

    Parameters
    ----------
    source, target : (n, 3) array_like
    faces : (f, 3) array_like of int
    anchor : int
    system : "full" (default, the seed's form) or "reduced"
    area_weighted : bool
    robust : bool, default True (as ``ARAPMorph``): the faces that
        ``warpmorph.setup.robust.face_trust`` treats (folded, thin, strongly
        stretched) take the linear blend ``(1-t) I + t A_j`` of their affine
        map at every t, and its weight factors multiply the energy weights;
        False: every face on ``R_j(t) ((1-t) I + t S_j)`` with weight 1 (the seed)

    Attributes
    ----------
    setup_times : dict, seconds of each setup stage ("fits", "polar", "robust", "build_H", "factorize")
    treated : (r,) int64, the faces on the linear blend (empty unless ``robust``)
    """

    def __init__(self, source, target, faces, anchor=0, system="full", area_weighted=False, robust=True):
        self.source, self.target, self.faces = check_pair(source, target, faces)
        n, f = self.source.shape[0], self.faces.shape[0]
        anchor = check_anchor(anchor, n)
        self._arguments = dict(anchor=anchor, system=system, area_weighted=area_weighted, robust=robust)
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
        trust_weight = np.ones(f)
        self.treated = np.empty(0, dtype=np.int64)
        if robust:
            from .setup.robust import face_trust  # robust uses this module's frames()

            trust = face_trust(self.source, self.target, self.faces, np.linalg.svd(affine, compute_uv=False))
            trust_weight, self.treated = trust.weight, trust.treated
        lap("robust")

        # B_j[r, :] = sum over corners/extra vertex of u[r] * C_j[k, :]
        D = np.array([[-1.0, -1, -1], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
        C = np.einsum("kc,fcd->fkd", D, P_inv)  # (f, 4, 3)
        weight = np.ones(f)
        if area_weighted:
            a, b, c = (self.source[self.faces[:, i]] for i in range(3))
            weight = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        weight = weight * trust_weight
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
        # SuperLU factors cannot be pickled: a copy repeats the setup from the inputs
        return _rebuild, (self.source, self.target, self.faces, self._arguments)

    def transforms(self, t):
        """``A_j(t) = R_j(t) ((1-t) I + t S_j)``, (f, 3, 3).

        Outside [0, 1] each principal stretch is clamped at
        ``STRETCH_FLOOR`` times its (positive) value at the nearer end.
        Faces the robust path treats: ``(1-t) I + t A_j``, at every t.
        """
        t = check_time(t)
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
        """``g = G^T a``, a the stacked rows of every ``A_j``; (size, 3)."""
        A = transforms * self.weight_sqrt[:, None, None]
        # column r of a stacks row r of each A_j
        return self.G.T @ A.transpose(0, 2, 1).reshape(-1, 3)

    def solve(self, g, t):
        """All unknowns for right-hand side ``g`` at time ``t``; (size, 3)."""
        n = self.source.shape[0]
        positions = np.zeros((self.size, 3))
        positions[:n] = (1 - t) * self.source + t * self.target
        positions[self.free] = self.lu.solve(g[self.free] - self.H_fa @ positions[self.fixed])
        return positions

    def __call__(self, t):
        """The frame at ``t``, (n, 3) float64."""
        t = check_time(t)
        return self.solve(self.rhs(self.transforms(t)), t)[: self.source.shape[0]]

    def batch(self, ts):
        """Frames at many ``t`` (one solve each), (k, n, 3) float64."""
        times = check_times(ts)
        out = np.empty((times.size,) + self.source.shape)
        for i, t in enumerate(times):
            out[i] = self(t)
        return out

    @property
    def n_vertices(self):
        """Number of vertices, n."""
        return self.source.shape[0]


def _rebuild(source, target, faces, arguments):
    return ReferenceARAP(source, target, faces, **arguments)
