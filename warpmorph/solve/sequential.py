"""``"sequential"`` (0.2's CPU default): SuperLU's ``L D L^T`` walked by one thread in a Warp kernel."""

import warp as wp

from ..kernels import subtree_solve as ks
from .base import Solver, _csr_of_lower, _float64, _int32
from .factor import LDLFactor


class SequentialLDL(Solver):
    """SuperLU's ``L D L^T``, both substitutions in one single-thread Warp
    kernel on the CPU (by rows forward, by columns backward).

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
        rows = _csr_of_lower(factor.lower)
        cpu = self.device
        self._inputs = [
            _int32(rows.indptr, cpu), _int32(rows.indices, cpu), _float64(rows.data, cpu),
            _int32(factor.lower.indptr, cpu), _int32(factor.lower.indices, cpu), _float64(factor.lower.data, cpu),
            _float64(1.0 / factor.diag, cpu), _int32([], cpu), 0, _int32([], cpu),  # no split: one thread
        ]

    def solve(self, rhs):
        m, k = rhs.shape
        flat = wp.array(ptr=rhs.ptr, dtype=wp.float64, shape=(3 * m * k,), device=self.device)
        wp.launch(ks.split_solve_kernel, dim=1,
                  inputs=self._inputs + [1, wp.uint64(0), wp.uint64(0), 3 * k, flat, 0, flat],
                  device=self.device)
