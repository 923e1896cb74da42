"""The contract every solver meets, and the helpers that copy a factor into Warp arrays."""

import numpy as np
import warp as wp


class Solver:
    """The interface of a factorised ``H_ff``.

    Attributes
    ----------
    device : Warp device the right-hand sides live on
    size : int, m, the number of free unknowns
    position : (m,) int32, row of the right-hand side (and solution) that
        unknown i occupies
    factor_nnz : int, nonzeros of the factor below the diagonal
    adaptive : bool (optional, False if absent), a CPU solver whose work may
        split over two threads: its ``solve`` also takes ``threads`` (1 or 2,
        or None to choose by measured time), which a frame passes when it
        chooses the threads for all its stages together; the solution is the
        same bitwise either way
    """

    name = None

    def solve(self, rhs):
        """Solve ``H_ff x = rhs`` for every column, in place.

        Parameters
        ----------
        rhs : (m, k) Warp array of vec3d on ``device``, C-contiguous, rows in
            ``position`` order; holds the solutions on return.
        """
        raise NotImplementedError


def _csr_of_lower(lower):
    """The strictly lower factor by rows, sorted (scipy CSR)."""
    by_rows = lower.tocsr()
    by_rows.sort_indices()
    return by_rows


def _int32(values, device):
    return wp.array(np.ascontiguousarray(values, dtype=np.int32), dtype=wp.int32, device=device)


def _float64(values, device):
    return wp.array(np.ascontiguousarray(values, dtype=np.float64), dtype=wp.float64, device=device)


def _flat(rhs):
    """(m, k) vec3d on the CPU as its (3 m k,) float64, the same memory."""
    return wp.array(ptr=rhs.ptr, dtype=wp.float64, shape=(3 * rhs.shape[0] * rhs.shape[1],), device="cpu")
