"""Shell-space refinement of ARAP frames (``ARAPMorph(refine="shells")``).

Each frame of the ARAP morph, for 0 < t < 1, is the start of ``iterations``
Levenberg-Marquardt steps on

    E(x) = sum_edges w_e ((l_e - L_e(t)) / L_e(t))^2 + w_b sum_hinges w_h wrap(theta_h - Theta_h(t))^2

with ``L(t) = (1-t) l0 + t l1`` the blended edge lengths and
``Theta(t) = (1-t) theta0 + t theta1`` the blended dihedral angles (theta1 the
target's angle moved by 2 pi k to within pi of the source's, so no hinge
winds the long way round). ``w_h`` is the least weight of the hinge's two
faces (:func:`term_weights`: ``ARAPMorph.face_weight``, at most
``FOLDED_WEIGHT`` on folded faces): folded and thin faces, which the robust
path already distrusts, bend freely (without that, on face poses 2 -> 3 the hinges of the
399 folded faces are 80 % of the energy and the steps barely move the
rest). ``w_e`` is the least weight of the edge's faces but at least
``EDGE_FLOOR``: at weight 1 the folded regions' edges still dominate, near 0
they stretch freely (to 3.5x on face poses 2 -> 3); ``bench/shells_quality.py``.

A step solves ``(J^T J + mu H) d = -J^T r`` over the free vertices with a
fixed number of conjugate-gradient iterations preconditioned by the ARAP
matrix ``H`` (its factor is already there: one ARAP back-substitution per
CG iteration, no factorisation per frame). ``H`` acts on each coordinate
alone; the Gauss-Newton matrix couples them, so ``H`` preconditions each
coordinate block of it. A step that lowers the energy is taken and halves
``mu``; one that does not is dropped and multiplies ``mu`` by 4, per frame,
on the device (no host round trip, no data-dependent launch count).

On the CPU the residuals and the products run as single-thread native loops
(``kernels/shells.py``); on CUDA as per-thread kernels and gathers, launched
inside the frame's CUDA graph (the buffers are made before the capture).
The CUDA path compiles (``wp.compile_aot_module``, sm_80) and runs on the CPU
backend in the tests; it has not been run on a GPU.

Anchors and vertices on their linear paths stay where ARAP puts them; t = 0
and t = 1 return the source and the target exactly; outside [0, 1] (where
the blended lengths may pass zero) the frame is the ARAP one.
"""

import threading

import numpy as np
import scipy.sparse as sp
import warp as wp

from ..kernels import frame as frame_kernels
from ..kernels import shells as kernels
from .targets import ShellTargets

#: Measured defaults (bench/results/shells_quality.md).
ITERATIONS = 3
CG_ITERATIONS = 3
BENDING_WEIGHT = 0.1
#: An edge's weight: the least ``ARAPMorph.face_weight`` of its faces, but at least this.
EDGE_FLOOR = 0.1
#: The first ``mu``, relative to the ratio of the traces of J^T J and H at the source.
DAMPING = 0.1


REFINEMENTS = (None, "shells")

#: The weight of a folded face (``ARAPMorph.folded_faces``) in the edge and
#: hinge weights (the robust path gave folded faces about this much, 1e-3 on
#: the horse, when the defaults here were measured).
FOLDED_WEIGHT = 1e-3


def term_weights(face_weight, folded_faces):
    """Per-face weights (f,) for the edge and hinge weights: ``ARAPMorph.face_weight``
    (below 1 for faces too thin for ARAP's term), ``FOLDED_WEIGHT`` at most on folded faces."""
    weight = np.array(face_weight, dtype=np.float64)
    weight[folded_faces] = np.minimum(weight[folded_faces], FOLDED_WEIGHT)
    return weight


def check_options(refine, iterations, bending_weight, system):
    """The refiner's options from ``ARAPMorph``'s arguments (defaults filled
    in), or None when ``refine`` is None; a ValueError names a bad one."""
    if refine not in REFINEMENTS:
        raise ValueError(f"refine must be one of {REFINEMENTS}, got {refine!r}")
    if refine is None:
        if iterations is not None or bending_weight is not None:
            raise ValueError('refine_iterations and bending_weight need refine="shells"')
        return None
    if system != "reduced":
        raise ValueError(f'refine="shells" needs system="reduced", got system={system!r}')
    iterations = ITERATIONS if iterations is None else iterations
    if isinstance(iterations, bool) or not isinstance(iterations, (int, np.integer)) or iterations < 1:
        raise ValueError(f"refine_iterations must be an integer >= 1, got {iterations!r}")
    bending_weight = BENDING_WEIGHT if bending_weight is None else bending_weight
    try:
        bending_weight = float(bending_weight)
    except (TypeError, ValueError):
        raise ValueError(f"bending_weight must be a number >= 0, got {bending_weight!r}") from None
    if not (np.isfinite(bending_weight) and bending_weight >= 0.0):
        raise ValueError(f"bending_weight must be a finite number >= 0, got {bending_weight!r}")
    return dict(iterations=int(iterations), cg_iterations=CG_ITERATIONS, bending_weight=bending_weight,
                damping=DAMPING)


class ShellBuffers:
    """Per-frame arrays of the refinement for ``k`` frames (one set per thread).

    Attributes
    ----------
    x, trial : (k, n) vec3d, current and trial positions (normalised)
    values : (e + h, k) float64, residuals, then J p
    edge_grad : (e, k) vec3d; hinge_grad : (4 h, k) vec3d
    term_grad : (terms, k) vec3d, the same gradients in the order the rows sum them
    residual, z, p, q, step : (m, k) vec3d, the CG vectors over the free vertices in vertex order
    solve : (m, k) vec3d, the preconditioner's right-hand sides in the solver's order
    partial : (k, blocks) float64; rz, rz_new, pq, energy, trial_energy, damping : (k,) float64
    keep : (k,) int32, 1 where ``values`` and the gradients are those of ``x`` already; recompute : (k,) zeros
    """

    def __init__(self, k, n, n_edges, n_hinges, n_terms, m, device):
        def vec(*shape):
            return wp.zeros(shape, dtype=wp.vec3d, device=device)

        def real(*shape):
            return wp.zeros(shape, dtype=wp.float64, device=device)

        self.x, self.trial = vec(k, n), vec(k, n)
        self.values = real(n_edges + n_hinges, k)
        self.edge_grad, self.hinge_grad = vec(n_edges, k), vec(4 * n_hinges, k)
        self.term_grad = vec(n_terms, k)
        self.residual, self.z, self.p, self.q, self.step = (vec(m, k) for _ in range(5))
        self.solve = vec(m, k)  # in the solver's order
        blocks = max(1, -(-max(m, n_edges + n_hinges) // int(kernels.BLOCK)))
        self.partial = real(k, blocks)
        self.rz, self.rz_new, self.pq, self.energy, self.trial_energy, self.damping = (real(k) for _ in range(6))
        self.keep = wp.zeros(k, dtype=wp.int32, device=device)
        self.recompute = wp.zeros(k, dtype=wp.int32, device=device)  # stays 0: every frame


class ShellRefiner:
    """The refinement's fixed data for one morph, on the morph's device.

    Parameters
    ----------
    source_n, target_n : (n, 3) float64, the poses in the morph's normalised coordinates
    source, target : (n,) vec3d Warp arrays, the poses as given
    scale, offset : float and (3,), normalised times scale plus offset are the caller's coordinates
    faces : (f, 3) int
    face_weight : (f,) float64
    free_block : (m', m') scipy sparse, ``H_ff`` over the free vertices in increasing order
    free : (m',) int64, those vertices
    solver : warpmorph.solve.base.Solver, the factorised ``H_ff``
    iterations, cg_iterations : int >= 0 and >= 1
    bending_weight : float >= 0
    device : Warp device
    """

    def __init__(self, source_n, target_n, source, target, scale, offset, faces, face_weight, free_block, free,
                 solver, iterations, cg_iterations, bending_weight, damping, device, edge_floor=None):
        self.iterations, self.cg_iterations = int(iterations), int(cg_iterations)
        self.bending_weight = float(bending_weight)
        self.solver, self.device = solver, device
        self._source, self._target, self._scale, self._offset = source, target, float(scale), offset
        n = source_n.shape[0]
        self.edge_floor = EDGE_FLOOR if edge_floor is None else float(edge_floor)
        self.targets = targets = ShellTargets(source_n, target_n, faces, face_weight, self.edge_floor)
        d = device
        # the CG vectors are kept over the free vertices in vertex order (a mesh's
        # neighbours are near each other there, unlike in the solver's fill-reducing
        # order: the gathers run 2x faster), moved to the solver's order for each solve
        position = np.asarray(solver.position, dtype=np.int64)
        m = free.size
        vertex_free = np.full(n, -1, dtype=np.int32)
        vertex_free[free] = np.arange(m)
        vertex_row = np.full(n, -1, dtype=np.int32)
        vertex_row[free] = position
        self.n_vertices, self.n_rows = n, m
        self.n_edges, self.n_hinges = targets.edges.shape[0], targets.hinge.shape[0]
        self._normalised_source = wp.array(source_n, dtype=wp.vec3d, device=d)
        self._normalised_target = wp.array(target_n, dtype=wp.vec3d, device=d)
        self._vertex_row = wp.array(vertex_row, dtype=wp.int32, device=d)
        self._vertex_free = wp.array(vertex_free, dtype=wp.int32, device=d)
        self._row_of_free = wp.array(position.astype(np.int32), dtype=wp.int32, device=d)
        self._free_of_row = wp.array(np.argsort(position).astype(np.int32), dtype=wp.int32, device=d)
        self._edges = wp.array(targets.edges.astype(np.int32), dtype=wp.vec2i, device=d)
        self._l0 = wp.array(targets.l0, dtype=wp.float64, device=d)
        self._l1 = wp.array(targets.l1, dtype=wp.float64, device=d)
        self._edge_sqrt_weight = wp.array(np.sqrt(targets.edge_weight), dtype=wp.float64, device=d)
        self._hinge = wp.array(targets.hinge.astype(np.int32), dtype=wp.vec4i, device=d)
        self._theta0 = wp.array(targets.theta0, dtype=wp.float64, device=d)
        self._theta1 = wp.array(targets.theta1, dtype=wp.float64, device=d)
        self._hinge_sqrt_weight = wp.array(np.sqrt(self.bending_weight * targets.hinge_weight), dtype=wp.float64,
                                           device=d)
        offsets, value, edge_term, hinge_term = _term_lists(targets.edges, targets.hinge, vertex_free, m)
        self.n_terms = value.size
        self._term_offsets = wp.array(offsets, dtype=wp.int32, device=d)
        self._term_value = wp.array(value, dtype=wp.int32, device=d)
        self._edge_term = wp.array(edge_term, dtype=wp.int32, device=d)
        self._hinge_term = wp.array(hinge_term, dtype=wp.int32, device=d)
        matrix = sp.csr_matrix(free_block)
        matrix.sort_indices()
        self._h_offsets = wp.array(matrix.indptr.astype(np.int32), dtype=wp.int32, device=d)
        self._h_columns = wp.array(matrix.indices.astype(np.int32), dtype=wp.int32, device=d)
        self._h_values = wp.array(matrix.data, dtype=wp.float64, device=d)
        self._no_damping = wp.empty(0, dtype=wp.float64, device=d)
        self.damping = float(damping) * _trace_ratio(source_n, targets, self.bending_weight, free, free_block)
        #: On the CPU the products and residuals run as single-thread native
        #: loops; False runs the per-thread kernels of CUDA instead (for tests).
        self.native = device.is_cpu
        self._local = threading.local()

    def set_edge_floor(self, floor):
        """Recompute the edge weights with another floor (for experiments,
        ``bench/shells_quality.py --sweep``; not while other threads refine)."""
        self.edge_floor = float(floor)
        self.targets.edge_weight = np.maximum(self.targets.edge_face_weight, self.edge_floor)
        self._edge_sqrt_weight.assign(np.sqrt(self.targets.edge_weight))

    def prepare(self, k):
        """Make this thread's buffers for ``k`` frames now (before a CUDA graph
        capture: no allocation inside it)."""
        self._buffers(k)

    def _buffers(self, k):
        cache = getattr(self._local, "buffers", None)
        if cache is None:
            cache = self._local.buffers = {}
        buffers = cache.get((k, self.native))
        if buffers is None:
            # the native loops need no gradients in row order
            terms = 0 if self.native else self.n_terms
            buffers = cache[k, self.native] = ShellBuffers(k, self.n_vertices, self.n_edges, self.n_hinges, terms,
                                                           self.n_rows, self.device)
        return buffers

    def refine(self, times, solution, points_out):
        """Refine the ARAP frames in ``solution`` and write them to ``points_out``.

        Parameters
        ----------
        times : (k,) float64 Warp array on the device
        solution : (m, k) vec3d, the ARAP solve's result in solver order (normalised)
        points_out : (k, n) vec3d on the device, the frames in the caller's coordinates

        No host synchronisation: on CUDA it may be captured in a graph.
        """
        k = times.shape[0]
        if self.native and k > 1:
            # one frame at a time: a frame's arrays stay in the cache (a batch of 16 at once ran 1.3x slower
            # per frame on the face scan, 29k vertices, bench/shells_quality.py)
            for f in range(k):
                self._refine(times[f:f + 1], solution[:, f:f + 1], points_out[f:f + 1])
            return
        self._refine(times, solution, points_out)

    def _refine(self, times, solution, points_out):
        k = times.shape[0]
        b = self._buffers(k)
        d = self.device
        n, m = self.n_vertices, self.n_rows
        wp.launch(frame_kernels.scatter_solution_kernel, dim=(n, k),
                  inputs=[times, solution, self._vertex_row, self._normalised_source, self._normalised_target,
                          wp.float64(1.0), wp.vec3d()], outputs=[b.x], device=d)
        wp.launch(kernels.start_kernel, dim=k, inputs=[wp.float64(self.damping)], outputs=[b.damping, b.keep],
                  device=d)
        self._terms_at(times, b, b.x, b.keep)
        self._energy(b.values, b.energy, b)
        for it in range(self.iterations):
            if it > 0:  # frames whose last step was dropped: x's terms again (the trial's overwrote them)
                self._terms_at(times, b, b.x, b.keep)
            self._gradient(b)
            self._pcg(b)
            wp.launch(kernels.trial_points_kernel, dim=(k, n), inputs=[b.x, b.step, self._vertex_free],
                      outputs=[b.trial], device=d)
            # the trial's terms (x's are used up by now): its energy, and x's terms if the step is taken
            self._terms_at(times, b, b.trial, b.recompute)
            self._energy(b.values, b.trial_energy, b)
            wp.launch(kernels.accept_points_kernel, dim=(k, n), inputs=[b.energy, b.trial_energy, b.trial],
                      outputs=[b.x], device=d)
            wp.launch(kernels.update_damping_kernel, dim=k, inputs=[b.trial_energy],
                      outputs=[b.energy, b.damping, b.keep], device=d)
        del m
        wp.launch(kernels.write_frames_kernel, dim=(k, n),
                  inputs=[times, b.x, self._source, self._target, wp.float64(self._scale), wp.vec3d(*self._offset)],
                  outputs=[points_out], device=d)

    def _terms_at(self, times, b, x, keep):
        """Residuals and gradients of every edge and hinge at ``x`` ((k, n) vec3d),
        but for the frames where ``keep`` ((k,) int32) is 1."""
        k, d = times.shape[0], self.device
        edge_inputs = [self._edges, self._l0, self._l1, self._edge_sqrt_weight, self._edge_term]
        hinge_inputs = [self._hinge, self._theta0, self._theta1, self._hinge_sqrt_weight, self._hinge_term]
        if self.native:
            wp.launch(kernels.cpu_terms_kernel, dim=1, inputs=[times, x] + edge_inputs + hinge_inputs + [keep],
                      outputs=[b.values, b.edge_grad, b.hinge_grad, b.term_grad], device=d)
            return
        wp.launch(kernels.edge_terms_kernel, dim=(self.n_edges, k), inputs=[times, x] + edge_inputs + [keep],
                  outputs=[b.values[: self.n_edges], b.edge_grad, b.term_grad], device=d)
        wp.launch(kernels.hinge_terms_kernel, dim=(self.n_hinges, k), inputs=[times, x] + hinge_inputs + [keep],
                  outputs=[b.values[self.n_edges:], b.hinge_grad, b.term_grad], device=d)

    def _energy(self, values, out, b):
        k = out.shape[0]
        wp.launch(kernels.square_partial_kernel, dim=(k, b.partial.shape[1]), inputs=[values], outputs=[b.partial],
                  device=self.device)
        wp.launch(kernels.sum_partials_kernel, dim=k, inputs=[b.partial], outputs=[out], device=self.device)

    def _dot(self, a, c, out, b):
        k = out.shape[0]
        wp.launch(kernels.dot_partial_kernel, dim=(k, b.partial.shape[1]), inputs=[a, c], outputs=[b.partial],
                  device=self.device)
        wp.launch(kernels.sum_partials_kernel, dim=k, inputs=[b.partial], outputs=[out], device=self.device)

    def _normal(self, b, values, sign, p, out):
        """``sign J^T values``, plus ``mu H p`` when ``p`` is given, into ``out``."""
        damping = self._no_damping if p is None else b.damping
        wp.launch(kernels.normal_product_kernel, dim=(self.n_rows, out.shape[1]),
                  inputs=[values, b.term_grad, self._term_offsets, self._term_value, wp.float64(sign),
                          damping, self._h_offsets, self._h_columns, self._h_values, b.residual if p is None else p],
                  outputs=[out], device=self.device)

    def _gradient(self, b):
        """``-J^T r`` into ``b.residual``."""
        if self.native:
            wp.launch(kernels.cpu_gauss_newton_product_kernel, dim=1,
                      inputs=[self._edges, b.edge_grad, self._hinge, b.hinge_grad, self._vertex_free, b.values, 0,
                              wp.float64(-1.0), self._no_damping, self._h_offsets, self._h_columns, self._h_values,
                              b.p], outputs=[b.residual], device=self.device)
            return
        self._normal(b, b.values, -1.0, None, b.residual)

    def _product(self, b):
        """``(J^T J + mu H) b.p`` into ``b.q``."""
        d = self.device
        if self.native:
            wp.launch(kernels.cpu_gauss_newton_product_kernel, dim=1,
                      inputs=[self._edges, b.edge_grad, self._hinge, b.hinge_grad, self._vertex_free, b.values, 1,
                              wp.float64(1.0), b.damping, self._h_offsets, self._h_columns, self._h_values, b.p],
                      outputs=[b.q], device=d)
            return
        wp.launch(kernels.jacobian_product_kernel, dim=(self.n_edges + self.n_hinges, b.p.shape[1]),
                  inputs=[self._edges, b.edge_grad, self._hinge, b.hinge_grad, self._vertex_free, b.p],
                  outputs=[b.values], device=d)
        self._normal(b, b.values, 1.0, b.p, b.q)

    def _precondition(self, source, out, solve_buffer):
        """``out = H^-1 source`` ((m, k) vec3d in free-vertex order; may be the
        same array), through ``solve_buffer`` ((m, k) in the solver's order)."""
        kernel = kernels.cpu_permute_kernel if self.native else kernels.permute_kernel
        dim = 1 if self.native else source.shape
        wp.launch(kernel, dim=dim, inputs=[source, self._free_of_row], outputs=[solve_buffer], device=self.device)
        self.solver.solve(solve_buffer)
        wp.launch(kernel, dim=dim, inputs=[solve_buffer, self._row_of_free], outputs=[out], device=self.device)

    def _pcg(self, b):
        """``cg_iterations`` of CG on ``(J^T J + mu H) step = b.residual``
        preconditioned by ``H``, from step = 0."""
        d, k = self.device, b.step.shape[1]
        b.step.zero_()
        self._precondition(b.residual, b.z, b.solve)
        wp.copy(b.p, b.z)
        self._dot(b.residual, b.z, b.rz, b)
        for it in range(self.cg_iterations):
            self._product(b)
            self._dot(b.p, b.q, b.pq, b)
            wp.launch(kernels.cg_step_kernel, dim=(self.n_rows, k), inputs=[b.rz, b.pq, b.p, b.q],
                      outputs=[b.step, b.residual, b.z], device=d)
            if it + 1 == self.cg_iterations:
                break
            self._precondition(b.z, b.z, b.solve)
            self._dot(b.residual, b.z, b.rz_new, b)
            wp.launch(kernels.cg_direction_kernel, dim=(self.n_rows, k), inputs=[b.rz_new, b.rz, b.z],
                      outputs=[b.p], device=d)
            wp.copy(b.rz, b.rz_new)


def _term_lists(edges, hinge, vertex_row, m):
    """The terms each row sums for ``J^T v``, row by row (``vertex_row``: the
    row of each vertex, -1 for a fixed one); within a row, edges first in
    edge order, then hinge slots in hinge order.

    Returns
    -------
    offsets : (m + 1,) int32, CSR over the rows
    value : (terms,) int32, the entry of v (edge e: e; hinge h: e_count + h) each term multiplies
    edge_term : (e, 2) int32, the term of each edge's gradient at its ends a, b (-1: fixed end)
    hinge_term : (4 h,) int32, the term of each hinge slot's gradient (-1: fixed vertex)
    """
    n_edges, n_hinges = edges.shape[0], hinge.shape[0]
    vertices = np.concatenate([edges.ravel(), hinge.ravel()])
    rows = vertex_row[vertices].astype(np.int64)
    keep = np.flatnonzero(rows >= 0)
    order = keep[np.argsort(rows[keep], kind="stable")]
    place = np.full(vertices.size, -1, dtype=np.int64)
    place[order] = np.arange(order.size)
    value = np.concatenate([np.repeat(np.arange(n_edges), 2), n_edges + np.repeat(np.arange(n_hinges), 4)])
    counts = np.bincount(rows[keep], minlength=m)
    return (np.concatenate([[0], np.cumsum(counts)]).astype(np.int32), value[order].astype(np.int32),
            place[: 2 * n_edges].reshape(n_edges, 2).astype(np.int32), place[2 * n_edges:].astype(np.int32))


def _trace_ratio(points, targets, bending_weight, free, free_block):
    """``trace(J^T J) / (3 trace(H))`` over the free vertices at ``points``
    (t = 0, where each edge's gradient has length ``sqrt(w_e) / l0``): the
    scale that makes ``mu`` unitless."""
    from .reference import dihedral_gradients

    is_free = np.zeros(points.shape[0], dtype=bool)
    is_free[free] = True
    edge = (targets.edge_weight / targets.l0**2 * is_free[targets.edges].sum(axis=1)).sum()
    grad = dihedral_gradients(points, targets.hinge)
    hinge = (bending_weight * targets.hinge_weight[:, None] * np.einsum("hsc,hsc->hs", grad, grad)
             * is_free[targets.hinge]).sum()
    h = 3.0 * float(free_block.diagonal().sum())
    return float(edge + hinge) / h if h > 0 else 1.0
