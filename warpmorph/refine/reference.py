"""A plain numpy/scipy version of the shell-space refinement, independent of
the Warp kernels: its own residuals, explicit sparse Jacobians, the same
damped Gauss-Newton step solved by the same preconditioned conjugate
gradients (``H`` plus the blocks, on the schedule of CG iterations of
``refine``). The tests compare the kernels with it, and its Jacobians with
finite differences. The rest lengths and angles (``ShellTargets``) are
shared with the kernels' path.

Energy, for a frame ``x`` at time ``t`` (unitless):

    E(x) = sum_edges w_e ((l_e - L_e(t)) / L_e(t))^2 + w sum_hinges w_h wrap(theta_h - Theta_h(t))^2

``L(t) = (1-t) l0 + t l1``; ``Theta(t) = (1-t) theta0 + t theta1'`` with
``theta1'`` the representative of the target's dihedral angle nearest the
source's (so a hinge never winds the long way round the +-pi wrap); the
weights ``w_e``, ``w_h`` as in ``targets.ShellTargets``.
"""

import numpy as np
import scipy.sparse as sp

from .targets import dihedral_angles, lengths, wrap


def dihedral_gradients(points, hinge):
    """d theta / d (x0, x1, x2, x3) of each hinge, (h, 4, 3) (Bridson,
    Marino & Fedkiw 2003, in the sign convention of ``targets.dihedral_angles``)."""
    x0, x1, x2, x3 = (points[hinge[:, i]] for i in range(4))
    e = x1 - x0
    length = np.linalg.norm(e, axis=1)[:, None]
    na = np.cross(e, x2 - x0)
    nb = np.cross(x3 - x0, e)
    ua = na / np.einsum("ij,ij->i", na, na)[:, None]
    ub = nb / np.einsum("ij,ij->i", nb, nb)[:, None]
    g2 = -length * ua
    g3 = -length * ub
    g0 = -(np.einsum("ij,ij->i", x2 - x1, e)[:, None] * ua + np.einsum("ij,ij->i", x3 - x1, e)[:, None] * ub) / length
    g1 = (np.einsum("ij,ij->i", x2 - x0, e)[:, None] * ua + np.einsum("ij,ij->i", x3 - x0, e)[:, None] * ub) / length
    return np.stack([g0, g1, g2, g3], axis=1)


def volume_scale(targets, t, volume_weight):
    """``sqrt(w_v e) / V(t)``: the volume residual is this times ``V - V(t)``
    (0 without a volume term)."""
    if targets.volume is None or volume_weight == 0.0:
        return 0.0
    return float(np.sqrt(volume_weight * targets.edges.shape[0]) / targets.volume_at(t))


def residuals(points, targets, t, bending_weight, volume_weight=0.0):
    """Weighted edge residuals (e,) (``sqrt(w_e) (l - L) / L``), hinge
    residuals (h,) (``sqrt(w w_h)`` times the wrapped angle difference) and
    the volume residual (1,) (``sqrt(w_v e) (V - V(t)) / V(t)``; (0,) without one)."""
    rest, theta_t = targets.at(t)
    edge = np.sqrt(targets.edge_weight) * (lengths(points, targets.edges) - rest) / rest
    bend = np.sqrt(bending_weight * targets.hinge_weight) * wrap(dihedral_angles(points, targets.hinge) - theta_t)
    scale = volume_scale(targets, t, volume_weight)
    volume = np.zeros(0)
    if scale != 0.0:
        volume = np.array([scale * (targets.volume.volume(points) - targets.volume_at(t))])
    return edge, bend, volume


def energy(points, targets, t, bending_weight, volume_weight=0.0):
    """The energy of the module docstring (unitless)."""
    r = np.concatenate(residuals(points, targets, t, bending_weight, volume_weight))
    return float(r @ r)


def jacobian(points, targets, t, bending_weight, volume_weight=0.0):
    """The Jacobian of ``residuals`` with respect to the coordinates, as a
    sparse ``(e + h (+ 1), 3 n)`` matrix, column ``3 i + c`` coordinate c of vertex i."""
    n = points.shape[0]
    rest, _ = targets.at(t)
    edges = targets.edges
    d = points[edges[:, 1]] - points[edges[:, 0]]
    g = np.sqrt(targets.edge_weight)[:, None] * d / (np.linalg.norm(d, axis=1) * rest)[:, None]
    e = edges.shape[0]
    rows = np.repeat(np.arange(e), 6)
    cols = (3 * edges[:, [0, 0, 0, 1, 1, 1]] + np.array([0, 1, 2, 0, 1, 2])).ravel()
    vals = np.concatenate([-g, g], axis=1).ravel()
    grad = np.sqrt(bending_weight * targets.hinge_weight)[:, None, None] * dihedral_gradients(points, targets.hinge)
    h = targets.hinge.shape[0]
    hrows = e + np.repeat(np.arange(h), 12)
    hcols = (3 * np.repeat(targets.hinge, 3, axis=1) + np.tile([0, 1, 2], 4)).ravel()
    J = sp.csr_matrix((np.concatenate([vals, grad.ravel()]), (np.concatenate([rows, hrows]),
                                                              np.concatenate([cols, hcols]))), shape=(e + h, 3 * n))
    scale = volume_scale(targets, t, volume_weight)
    if scale == 0.0:
        return J
    return sp.vstack([J, sp.csr_matrix(scale * targets.volume.gradient(points).reshape(1, -1))]).tocsr()


def refine(points, targets, t, free, H, H_solve, iterations, cg_iterations, damping, bending_weight, taken=None,
           volume_weight=0.0, jacobi=0.0):
    """``iterations`` Levenberg-Marquardt steps from ``points`` ((n, 3), not
    changed), for 0 < t < 1 (other times: ``points`` as they are).

    Each step solves ``(J^T J + mu H) d = -J^T r`` over the free vertices with
    conjugate gradients preconditioned by ``H`` plus ``jacobi`` times the
    blocks (``preconditioner``), starting at d = 0: ``cg_iterations[0]``
    iterations in the first step, ``cg_iterations[1]`` in each later one (a dropped first step's retry too). A
    step that lowers the energy is taken and halves ``mu``; one that does not
    is dropped and multiplies ``mu`` by 4. ``mu`` starts at ``damping``.

    Parameters
    ----------
    points : (n, 3) float64, the start (the ARAP frame)
    targets : ShellTargets
    t : float
    free : (m,) int64, the vertices that move, in the order of ``H``'s rows
    H : (m, m) scipy sparse, the ARAP matrix over ``free`` (acts per coordinate)
    H_solve : callable (m, 3) -> (m, 3), ``H^-1`` applied per coordinate
    iterations : int
    cg_iterations : int, or (first, later) ints: CG iterations of the first step and of each later one
    damping : float, the first ``mu``
    bending_weight : float
    taken : list or None; if given, True or False is appended for each step
        (taken or dropped)
    volume_weight : float >= 0, ``w_v`` of the volume term (0: none)
    jacobi : float >= 0, the weight of the block-Jacobi part of the preconditioner (0: ``H`` alone)

    Returns
    -------
    (n, 3) float64
    """
    x = np.array(points, dtype=np.float64)
    if not 0.0 < t < 1.0:  # the ends are the poses; outside [0, 1] the blended lengths may pass zero
        return x
    first, later = (cg_iterations, cg_iterations) if np.ndim(cg_iterations) == 0 else cg_iterations
    cols = (3 * free[:, None] + np.arange(3)).ravel()
    mu = damping
    current = energy(x, targets, t, bending_weight, volume_weight)
    n_terms = targets.edges.shape[0] + targets.hinge.shape[0]
    for step_index in range(iterations):
        r = np.concatenate(residuals(x, targets, t, bending_weight, volume_weight))
        J = jacobian(x, targets, t, bending_weight, volume_weight)[:, cols]
        solve = preconditioner(J[:n_terms], H, H_solve, mu, jacobi)
        step = pcg(J, H, solve, -(J.T @ r).reshape(-1, 3), mu, first if step_index == 0 else later)
        trial = x.copy()
        trial[free] += step
        trial_energy = energy(trial, targets, t, bending_weight, volume_weight)
        if taken is not None:
            taken.append(bool(trial_energy < current))
        if trial_energy < current:
            x, current, mu = trial, trial_energy, 0.5 * mu
        else:
            mu = 4.0 * mu
    return x


def preconditioner(J, H, H_solve, mu, jacobi):
    """``z = H^-1 r + jacobi c D^-1 r`` as a callable on (m, 3) arrays: ``D`` the 3 x 3
    diagonal blocks of ``J^T J + mu H`` (``J``: the edge and hinge rows over the free
    coordinates, no volume row; ``H`` acts per coordinate, so its blocks are
    ``mu H_ii I``), ``c = trace(D) / (3 trace(H))`` (``H^-1`` and ``D^-1`` on one
    scale). ``H^-1`` alone is right for the smooth part of a step, the blocks for
    each vertex's own part (where the ARAP weights and the edges' stiffness disagree)."""
    if jacobi == 0.0:
        return H_solve
    J = sp.csc_matrix(J)
    m = H.shape[0]
    D = np.empty((m, 3, 3))
    for a in range(3):
        for b in range(3):
            D[:, a, b] = np.asarray(J[:, a::3].multiply(J[:, b::3]).sum(axis=0)).ravel()
    h = H.diagonal()
    D[:, [0, 1, 2], [0, 1, 2]] += mu * h[:, None]
    scale = jacobi * np.trace(D, axis1=1, axis2=2).sum() / (3.0 * h.sum())
    inverse = np.linalg.inv(D)
    return lambda v: H_solve(v) + scale * np.einsum("iab,ib->ia", inverse, v)


def pcg(J, H, M_solve, b, mu, iterations):
    """``iterations`` steps of conjugate gradients on ``(J^T J + mu H) d = b``
    ((m, 3) per coordinate block), preconditioned by ``M_solve`` ((m, 3) -> (m, 3)), from d = 0."""
    JT = J.T.tocsr()
    residual = b.copy()
    step = np.zeros_like(b)
    z = M_solve(residual)
    p = z.copy()
    rz = np.einsum("ij,ij->", residual, z)
    for it in range(iterations):
        q = (JT @ (J @ p.ravel())).reshape(-1, 3) + mu * (H @ p)
        pq = np.einsum("ij,ij->", p, q)
        alpha = rz / pq if pq > 0 else 0.0
        step += alpha * p
        if it + 1 == iterations:
            break
        residual -= alpha * q
        z = M_solve(residual)
        rz_new = np.einsum("ij,ij->", residual, z)
        p = z + (rz_new / rz if rz > 0 else 0.0) * p
        rz = rz_new
    return step
