"""Factor the system matrix once (scipy's SuperLU) and back-substitute per frame.

SuperLU runs in its symmetric mode (minimum-degree ordering on ``H + H^T``,
diagonal pivots), the right choice for the symmetric positive definite ``H``:
it yields ``P H P^T = L U`` with ``U = D L^T``, so only ``L`` and ``D`` are
kept, copied into Warp arrays; the substitutions run in a Warp kernel on the
CPU (``warpmorph.kernels.triangular_solve``).

The matrix is first put in reverse Cuthill-McKee order: SuperLU's minimum
degree ordering is very slow on some vertex orders (17 s instead of 0.2 s for
a 41k-vertex icosphere in trimesh's order, measured), and RCM's order avoids
that at a few per cent more fill on other meshes.
"""

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import warp as wp
from scipy.sparse.csgraph import reverse_cuthill_mckee

from .kernels.triangular_solve import ldl_solve_kernel, ldl_solve_one_kernel


def _strictly_lower(factor):
    """The strictly lower part of a CSC factor, int32 indices, sorted rows."""
    factor = sp.csc_matrix(factor)
    cols = np.repeat(np.arange(factor.shape[1]), np.diff(factor.indptr))
    keep = factor.indices > cols
    counts = np.bincount(cols[keep], minlength=factor.shape[1])
    lower = sp.csc_matrix(
        (factor.data[keep], factor.indices[keep], np.concatenate([[0], np.cumsum(counts)])),
        shape=factor.shape,
    )
    lower.sort_indices()
    return lower


class SparseLDL:
    """``H = P^T L D L^T P``, factorised once with SuperLU.

    Parameters
    ----------
    matrix : (m, m) scipy sparse matrix, symmetric positive definite

    Attributes
    ----------
    position : (m,) int32, row of the factor that unknown i occupies
        (for the right-hand side and the solution alike)
    nnz : int, nonzeros of L below the diagonal
    """

    def __init__(self, matrix):
        self.size = matrix.shape[0]
        matrix = sp.csr_matrix(matrix)
        self._pre_order = reverse_cuthill_mckee(matrix, symmetric_mode=True)
        lu = spla.splu(
            sp.csc_matrix(matrix[self._pre_order][:, self._pre_order]),
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
        if not np.array_equal(lu.perm_r, lu.perm_c):
            raise RuntimeError("SuperLU pivoted off the diagonal: the system matrix is not positive definite")
        diag = lu.U.diagonal()
        if not (diag > 0).all():
            raise RuntimeError("the system matrix is not positive definite (a pivot is <= 0)")
        # unknown pre_order[k] is row k of the reordered matrix, which SuperLU puts at perm_r[k]
        self.position = np.empty(self.size, dtype=np.int32)
        self.position[self._pre_order] = lu.perm_r
        lower = _strictly_lower(lu.L)
        self.nnz = int(lower.nnz)
        self._superlu = lu
        cpu = "cpu"
        self._kernel_inputs = [
            wp.array(lower.indptr.astype(np.int32), dtype=wp.int32, device=cpu),
            wp.array(lower.indices.astype(np.int32), dtype=wp.int32, device=cpu),
            wp.array(lower.data, dtype=wp.float64, device=cpu),
            wp.array(1.0 / diag, dtype=wp.float64, device=cpu),
        ]

    def solve_in_place(self, rhs):
        """Solve for every frame of ``rhs``, in place, on the CPU.

        Parameters
        ----------
        rhs : (m, k) Warp array of vec3d on the CPU, in the factor's order
            (unknown i at row ``position[i]``); holds the solutions on return,
            in the same order.
        """
        kernel = ldl_solve_one_kernel if rhs.shape[1] == 1 else ldl_solve_kernel
        wp.launch(kernel, dim=1, inputs=self._kernel_inputs + [rhs], device="cpu")

    def solve_superlu(self, rhs):
        """``H x = rhs`` in the original order with SuperLU's own solver
        (for comparison in tests and benchmarks); rhs (m,) or (m, c) numpy."""
        rhs = np.asarray(rhs, dtype=np.float64)
        solution = np.empty_like(rhs)
        solution[self._pre_order] = self._superlu.solve(np.ascontiguousarray(rhs[self._pre_order]))
        return solution
