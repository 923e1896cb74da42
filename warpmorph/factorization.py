"""Factor the system matrix once (scipy's SuperLU) and back-substitute per frame.

SuperLU runs in its symmetric mode (minimum-degree ordering on ``H + H^T``,
diagonal pivots), the right choice for the symmetric positive definite ``H``.
Its factors are copied into Warp arrays so that the forward and backward
substitutions run in a Warp kernel on the CPU
(``warpmorph.kernels.triangular_solve``).
"""

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import warp as wp

from .kernels.triangular_solve import lu_solve_kernel

SOLVERS = ("warp", "superlu")


def _split_diagonal(factor):
    """Strictly triangular CSC part (int32 indices) and the inverted diagonal."""
    factor = sp.csc_matrix(factor)
    diag = factor.diagonal()
    off = sp.csc_matrix(factor - sp.diags(diag))
    off.eliminate_zeros()
    off.sort_indices()
    return off, 1.0 / diag


class SparseLU:
    """``H = Pr^T L U Pc^T``, factorised once.

    Parameters
    ----------
    matrix : (m, m) scipy sparse matrix, symmetric positive definite

    Attributes
    ----------
    row_position : (m,) int32, where row i of a right-hand side goes in the factor's order
    column_of : (m,) int32, where unknown i sits in the factor's solution
    nnz : int, nonzeros of L and U together
    """

    def __init__(self, matrix):
        self.size = matrix.shape[0]
        self.lu = spla.splu(
            sp.csc_matrix(matrix),
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
        self.row_position = self.lu.perm_r.astype(np.int32)
        self.column_of = self.lu.perm_c.astype(np.int32)
        self.nnz = int(self.lu.L.nnz + self.lu.U.nnz)
        lower, lower_diag_inv = _split_diagonal(self.lu.L)
        upper, upper_diag_inv = _split_diagonal(self.lu.U)
        cpu = "cpu"
        self._kernel_inputs = [
            wp.array(lower.indptr.astype(np.int32), dtype=wp.int32, device=cpu),
            wp.array(lower.indices.astype(np.int32), dtype=wp.int32, device=cpu),
            wp.array(lower.data, dtype=wp.float64, device=cpu),
            wp.array(lower_diag_inv, dtype=wp.float64, device=cpu),
            wp.array(upper.indptr.astype(np.int32), dtype=wp.int32, device=cpu),
            wp.array(upper.indices.astype(np.int32), dtype=wp.int32, device=cpu),
            wp.array(upper.data, dtype=wp.float64, device=cpu),
            wp.array(upper_diag_inv, dtype=wp.float64, device=cpu),
        ]

    def solve_permuted(self, rhs):
        """Solve in place, on the CPU, for every frame of ``rhs``.

        Parameters
        ----------
        rhs : (k, m) Warp array of vec3d on the CPU, rows already placed by
            ``row_position``; on return it holds the solutions, unknown i of
            frame f at ``rhs[f, column_of[i]]``.
        """
        wp.launch(lu_solve_kernel, dim=rhs.shape[0], inputs=self._kernel_inputs + [rhs], device="cpu")

    def solve(self, rhs):
        """Plain ``H x = rhs`` with SuperLU's own solver; rhs (m,) or (m, c) numpy."""
        return self.lu.solve(np.asarray(rhs, dtype=np.float64))
