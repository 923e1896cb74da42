"""Would a fixed Gauss-Newton factor, made once at set-up, cut the CG iterations the refinement needs?

A probe for the next shells issue, on the numpy reference only (``warpmorph.refine.reference``; the kernels do
not have it): the preconditioner ``H^-1`` of the refinement's PCG replaced by the factor of the Gauss-Newton
matrix ``J^T J + mu (H kron I3)`` of the ARAP frame at t = 0.5 (SuperLU, made once), against ``H`` at the
default schedule. Edge errors at t = 0.5 and 0.25 (the factor made at 0.5) as ratios to the ARAP frame's;
horse poses-1 -> 3 and a bent bar. Result: bench/results/shells_fixed_gn_preconditioner.txt.

    python bench/shells_fixed_gn_preconditioner.py       # about 20 s
"""
import time

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

import warpmorph as wm
from warpmorph import shapes
from warpmorph.io import datasets
from warpmorph.quality import edge_error_stats, edge_length_error
from warpmorph.refine import reference, shells
from warpmorph.refine.targets import ShellTargets

#: (label, preconditioner, steps, CG schedule): "H" the refinement's own, "G" the fixed Gauss-Newton factor
CONFIGS = (("H, 2 x (7,2) [default]", "H", 2, (7, 2)), ("H, 2 x (2,1)", "H", 2, (2, 1)),
           ("H, 8 x 10 (near converged)", "H", 8, 10), ("GN fixed, 2 x (2,1)", "G", 2, (2, 1)),
           ("GN fixed, 2 x (3,2)", "G", 2, (3, 2)), ("GN fixed, 1 x 3", "G", 1, 3),
           ("GN fixed, 3 x (2,1)", "G", 3, (2, 1)))


def reference_inputs(refined):
    """The refinement's targets, free vertices and H in the morph's normalised coordinates."""
    r = refined._refiner
    source = (refined.source - refined._offset) / refined._scale
    target = (refined.target - refined._offset) / refined._scale
    weights = shells.term_weights(refined.face_weight, refined.folded_faces)
    targets = ShellTargets(source, target, refined.faces, weights, r.edge_floor)
    free = np.flatnonzero(r._vertex_free.numpy() >= 0)
    H = sp.csr_matrix((r._h_values.numpy(), r._h_columns.numpy(), r._h_offsets.numpy()), shape=(free.size,) * 2)
    return targets, free, H


def run(name, src, tgt, faces, t=0.5, factor_t=0.5):
    plain = wm.ARAPMorph(src, tgt, faces, device="cpu")
    refined = wm.ARAPMorph(src, tgt, faces, device="cpu", refine="shells")
    r, offset, scale = refined._refiner, refined._offset, refined._scale
    targets, free, H = reference_inputs(refined)
    h_factor = splu(H.tocsc())
    start = (plain(t) - offset) / scale
    volume_weight = r.volume_weight if r.has_volume else 0.0

    def errors(x):
        return edge_error_stats(edge_length_error(x * scale + offset, src, tgt, faces, t))

    arap = errors(start)
    cols = (3 * free[:, None] + np.arange(3)).ravel()
    at = (plain(factor_t) - offset) / scale  # the frame the fixed factor is made at (set-up: one t for all)
    J = reference.jacobian(at, targets, factor_t, r.bending_weight, volume_weight)[:, cols]
    J = J[:targets.edges.shape[0] + targets.hinge.shape[0]]  # the edge and hinge rows (no volume row)
    began = time.perf_counter()
    g_factor = splu((J.T @ J + r.damping * sp.kron(H, sp.identity(3))).tocsc())
    seconds = time.perf_counter() - began
    print(f"{name}, t = {t} (factor made at t = {factor_t}): {free.size} free vertices, "
          f"Gauss-Newton factor {seconds:.2f} s, "
          f"nnz(L+U) {g_factor.L.nnz + g_factor.U.nnz} against H's {h_factor.L.nnz + h_factor.U.nnz}")
    own = reference.preconditioner
    for label, which, steps, schedule in CONFIGS:
        if which == "G":
            reference.preconditioner = lambda *_: (lambda v: g_factor.solve(v.ravel()).reshape(-1, 3))
        try:
            x = reference.refine(start, targets, t, free, H, h_factor.solve, steps, schedule, r.damping,
                                 r.bending_weight, volume_weight=volume_weight)
        finally:
            reference.preconditioner = own
        e = errors(x)
        print(f"  {label:30s} mean / ARAP {e[0] / arap[0]:.3f}  p99 / ARAP {e[1] / arap[1]:.3f}  "
              f"max {e[2]:.4f} (ARAP {arap[2]:.4f})")


if __name__ == "__main__":
    horse, faces = datasets.horse("poses-1")
    bar, bar_faces = shapes.bar_with_faces(20000)
    for t in (0.5, 0.25):
        run("horse poses-1 -> 3", horse, datasets.horse("poses-3")[0], faces, t)
        run("bent bar 20k faces", bar, shapes.bend(bar, 2.5), bar_faces, t)
