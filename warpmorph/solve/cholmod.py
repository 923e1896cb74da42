"""``"cholmod"`` (optional): CHOLMOD through cholespy, on the CPU."""

import numpy as np
import warp as wp

from .base import Solver


class CholmodSolver(Solver):
    """CHOLMOD (``cholespy``) on the CPU, the matrix in the given order.

    Optional: ``pip install "warpmorph[cholmod]"``. cholespy bundles CHOLMOD
    (LGPL-2.1+, its Supernodal module GPL-2+), which is why it is not the
    default of this MIT package. It copies its right-hand sides.

    Attributes
    ----------
    cholesky : cholespy.CholeskySolverD, the factor (its ``solve(b, x)`` takes numpy arrays)
    """

    name = "cholmod"

    def __init__(self, matrix):
        try:
            import cholespy
        except ImportError as exc:
            raise ImportError('solver="cholmod" needs cholespy: pip install "warpmorph[cholmod]"') from exc
        self.device = wp.get_device("cpu")
        coo = matrix.tocoo()
        self.size = matrix.shape[0]
        self.position = np.arange(self.size, dtype=np.int32)
        self.cholesky = cholespy.CholeskySolverD(
            self.size, coo.row.astype(np.int32), coo.col.astype(np.int32), coo.data.astype(np.float64),
            cholespy.MatrixType.COO,
        )
        self.factor_nnz = None

    def solve(self, rhs):
        m, k = rhs.shape
        values = rhs.numpy().reshape(m, 3 * k)
        solution = np.empty_like(values)
        self.cholesky.solve(np.ascontiguousarray(values), solution)
        rhs.assign(solution.reshape(m, k, 3))
