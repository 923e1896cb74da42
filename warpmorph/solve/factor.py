"""Factor the system matrix once on the host: ``P H P^T = L D L^T`` by scipy's SuperLU.

SuperLU runs in its symmetric mode (diagonal pivots), the right choice for
the symmetric positive definite ``H``: it yields ``L U`` with ``U = D L^T``,
so only ``L`` and ``D`` are kept. The solvers (``warpmorph.solve.solvers``) copy
them into Warp arrays in the layout their kernels stream.

Orderings:

- ``"mmd"``: reverse Cuthill-McKee first, then SuperLU's minimum degree on
  ``H + H^T``. MMD alone is very slow on some vertex orders (17 s instead of
  0.2 s for a 41k-vertex icosphere in trimesh's order, measured); RCM's order
  avoids that at a few per cent more fill on other meshes.
- a given permutation (``pre_order``), kept as it is (SuperLU's ``NATURAL``):
  for the nested-dissection order of ``warpmorph.solve.ordering``, whose shallow
  elimination tree the level-scheduled GPU solve needs.
"""

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import reverse_cuthill_mckee


def strictly_lower(factor):
    """The strictly lower part of a CSC factor, sorted indices."""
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


class NotPositiveDefinite(RuntimeError):
    """The system matrix has a pivot <= 0 or made SuperLU pivot off the diagonal."""


class LDLFactor:
    """``H = P^T L D L^T P``, factorised once with SuperLU.

    Parameters
    ----------
    matrix : (m, m) scipy sparse matrix, symmetric positive definite, exact
        zeros already dropped
    pre_order : (m,) int array or None; None: RCM then minimum degree

    Attributes
    ----------
    size : int, m
    position : (m,) int32, row of the factor that unknown i occupies
        (for the right-hand side and the solution alike)
    lower : (m, m) CSC, the strictly lower part of L, sorted indices
    diag : (m,) float64, D
    nnz : int, nonzeros of L below the diagonal
    """

    def __init__(self, matrix, pre_order=None):
        self.size = matrix.shape[0]
        matrix = sp.csr_matrix(matrix)
        if pre_order is None:
            pre_order, permc_spec = reverse_cuthill_mckee(matrix, symmetric_mode=True), "MMD_AT_PLUS_A"
        else:
            permc_spec = "NATURAL"
        self._pre_order = np.asarray(pre_order)
        lu = spla.splu(
            sp.csc_matrix(matrix[self._pre_order][:, self._pre_order]),
            permc_spec=permc_spec,
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
        if not np.array_equal(lu.perm_r, lu.perm_c):
            raise NotPositiveDefinite("SuperLU pivoted off the diagonal: the system matrix is not positive definite")
        self.diag = lu.U.diagonal()
        if not (self.diag > 0).all():
            raise NotPositiveDefinite("the system matrix is not positive definite (a pivot is <= 0)")
        # unknown pre_order[k] is row k of the reordered matrix, which SuperLU puts at perm_r[k]
        self.position = np.empty(self.size, dtype=np.int32)
        self.position[self._pre_order] = lu.perm_r
        self.lower = strictly_lower(lu.L)
        self.nnz = int(self.lower.nnz)
        self._superlu = lu

    def solve_superlu(self, rhs):
        """``H x = rhs`` in the original order with SuperLU's own solver
        (for comparison in tests and benchmarks); rhs (m,) or (m, c) numpy."""
        rhs = np.asarray(rhs, dtype=np.float64)
        solution = np.empty_like(rhs)
        solution[self._pre_order] = self._superlu.solve(np.ascontiguousarray(rhs[self._pre_order]))
        return solution
