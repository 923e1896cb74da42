"""``"sequential"`` (0.2's CPU default): SuperLU's ``L D L^T`` walked by one thread in a Warp kernel."""

import scipy.sparse as sp
import warp as wp

from ..kernels import subtree_solve as ks
from .base import Solver, _flat, _float64, _int32
from .factor import LDLFactor


class SequentialLDL(Solver):
    """SuperLU's ``L D L^T``, both substitutions in one single-thread Warp
    kernel on the CPU (both passes by columns).

    Parameters
    ----------
    matrix : (m, m) scipy sparse, symmetric positive definite
    """

    name = "sequential"

    def __init__(self, matrix):
        self.device = wp.get_device("cpu")
        factor = LDLFactor(matrix)
        self.factor = factor
        self.size, self.position, self.factor_nnz = factor.size, factor.position, factor.nnz
        lower = sp.csc_matrix(factor.lower)
        lower.sort_indices()  # the forward pass walks each column's rows in increasing order
        cpu = self.device
        self._inputs = [
            _int32([0], cpu), _int32([], cpu), _float64([], cpu),  # no top rows
            _int32(lower.indptr, cpu), _int32(lower.indices, cpu), _float64(lower.data, cpu),
            _float64(1.0 / factor.diag, cpu), _int32([], cpu), 0, _int32([], cpu),  # no split: one thread
        ]

    def solve(self, rhs):
        flat = _flat(rhs)
        wp.launch(ks.split_solve_kernel, dim=1,
                  inputs=self._inputs + [1, wp.uint64(0), wp.uint64(0), wp.uint64(0), 3 * rhs.shape[1], flat, 0, flat],
                  device=self.device)
