"""A GPU-resident alternative to the back-substitution: Jacobi-preconditioned
conjugate gradients (Warp's ``warp.optim.linear.cg``) on the device, warm-started
from the previous frame. Not the default: the direct solve is exact and, on
the CPU, faster; this one keeps a frame on the GPU end to end.
"""

import numpy as np
import scipy.sparse as sp
import warp as wp
from warp.optim.linear import LinearOperator, cg

from .kernels.sparse_ops import csr_matvec_kernel, diagonal_scale_kernel


class ConjugateGradientSolve:
    """``H x = b`` by preconditioned CG on ``device``, in the factor's order.

    Parameters
    ----------
    matrix : (m, m) scipy sparse, symmetric positive definite, in the order of
        the right-hand sides it will be given
    device : Warp device
    tolerance : float, stop when ||b - H x|| <= tolerance * ||b|| (x, y, z together)
    max_iterations : int
    """

    def __init__(self, matrix, device, tolerance=1e-10, max_iterations=5000):
        matrix = sp.csr_matrix(matrix)
        matrix.sort_indices()
        self.device = device
        self.tolerance = float(tolerance)
        self.max_iterations = int(max_iterations)
        m = matrix.shape[0]
        rowptr = wp.array(matrix.indptr.astype(np.int32), dtype=wp.int32, device=device)
        cols = wp.array(matrix.indices.astype(np.int32), dtype=wp.int32, device=device)
        vals = wp.array(matrix.data, dtype=wp.float64, device=device)
        diag_inv = wp.array(1.0 / matrix.diagonal(), dtype=wp.float64, device=device)

        def matvec(x, y, z, alpha, beta):
            wp.launch(csr_matvec_kernel, dim=m, inputs=[rowptr, cols, vals, x, y, wp.float64(alpha),
                                                        wp.float64(beta)], outputs=[z], device=device)

        def precondition(x, y, z, alpha, beta):
            wp.launch(diagonal_scale_kernel, dim=m, inputs=[diag_inv, x, y, wp.float64(alpha), wp.float64(beta)],
                      outputs=[z], device=device)

        self._operator = LinearOperator((m, m), wp.float64, device, matvec)
        self._preconditioner = LinearOperator((m, m), wp.float64, device, precondition)
        self.last_iterations = None
        self.last_residual = None

    def solve(self, rhs, guess):
        """Solve into ``guess`` (the warm start, overwritten by the solution).

        rhs, guess : (m,) Warp arrays of vec3d on the device.
        """
        iterations, residual, _ = cg(
            self._operator, rhs, guess, tol=self.tolerance, maxiter=self.max_iterations,
            M=self._preconditioner, use_cuda_graph=False,
        )
        self.last_iterations = int(iterations)
        self.last_residual = float(residual)
        return guess
