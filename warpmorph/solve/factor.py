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
import warp as wp
from scipy.sparse.csgraph import reverse_cuthill_mckee

from ..kernels import symbolic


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


def symbolic_factor(lower_rows):
    """The elimination tree and the counts of ``L`` for a symmetric matrix
    given by the pattern of its strictly lower part (``kernels/symbolic.py``).

    Parameters
    ----------
    lower_rows : (m, m) CSR, strictly lower part (only the pattern is read)

    Returns
    -------
    parent : (m,) int32, -1 for a root
    column_count : (m,) int32, nonzeros of each column of L below the diagonal
    row_count : (m,) int32, nonzeros of each row of L left of the diagonal
    """
    m = lower_rows.shape[0]
    cpu = wp.get_device("cpu")
    out = [wp.empty(m, dtype=wp.int32, device=cpu) for _ in range(3)]
    wp.launch(symbolic.symbolic_cholesky_kernel, dim=1,
              inputs=[_int32(lower_rows.indptr), _int32(lower_rows.indices), wp.empty(2 * m, dtype=wp.int32, device=cpu)],
              outputs=out, device=cpu)
    return tuple(a.numpy() for a in out)


def closed_pattern(lower):
    """``lower`` with its pattern closed: the explicit zeros added that a
    factor's structure has but SuperLU dropped (exact cancellations), so that
    every entry's row is an ancestor of its column in the elimination tree
    (the first entry of each column its parent), as supernodes assume.

    Parameters
    ----------
    lower : (m, m) CSC, strictly lower, sorted indices

    Returns
    -------
    (m, m) CSC, sorted indices: ``lower`` itself when its pattern is closed
    """
    m = lower.shape[0]
    rows = sp.csr_matrix(lower)
    rows.sort_indices()
    parent, column_count, row_count = symbolic_factor(rows)
    if np.array_equal(column_count, np.diff(lower.indptr)):
        return lower
    row_start = np.concatenate([[0], np.cumsum(row_count)]).astype(np.int32)
    cols = wp.empty(max(1, int(row_start[-1])), dtype=wp.int32, device="cpu")
    wp.launch(symbolic.symbolic_pattern_kernel, dim=1,
              inputs=[_int32(rows.indptr), _int32(rows.indices), _int32(parent), _int32(row_start),
                      wp.empty(m, dtype=wp.int32, device="cpu")],
              outputs=[cols], device="cpu")
    pattern = sp.csr_matrix((np.zeros(row_start[-1]), cols.numpy()[:row_start[-1]], row_start), shape=(m, m))
    closed = sp.csc_matrix(pattern)
    closed.sort_indices()
    cols_of = np.repeat(np.arange(m), np.diff(closed.indptr))
    key = cols_of.astype(np.int64) * m + closed.indices
    given_cols = np.repeat(np.arange(m), np.diff(lower.indptr))
    closed.data[np.searchsorted(key, given_cols.astype(np.int64) * m + lower.indices)] = lower.data
    return closed


def _int32(values):
    return wp.array(np.ascontiguousarray(values, dtype=np.int32), dtype=wp.int32, device="cpu")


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
    lower : (m, m) CSC, the strictly lower part of L, sorted indices; its
        pattern closed (``closed_pattern``: explicit zeros where SuperLU
        dropped an entry of the factor's structure)
    diag : (m,) float64, D
    nnz : int, entries of L below the diagonal (explicit zeros included)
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
        self.lower = closed_pattern(strictly_lower(lu.L))
        self.nnz = int(self.lower.nnz)
        self._superlu = lu

    def solve_superlu(self, rhs):
        """``H x = rhs`` in the original order with SuperLU's own solver
        (for comparison in tests and benchmarks); rhs (m,) or (m, c) numpy."""
        rhs = np.asarray(rhs, dtype=np.float64)
        solution = np.empty_like(rhs)
        solution[self._pre_order] = self._superlu.solve(np.ascontiguousarray(rhs[self._pre_order]))
        return solution
