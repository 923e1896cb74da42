"""Solvers for ``H_ff u = g``: one factorisation, made once, and a solve per frame.

Every solver has the same contract (:class:`Solver`): it owns its order of the
unknowns (``position``) and solves ``(m, k)`` ``vec3d`` right-hand sides in
place, on its device, without synchronising the host, so a frame can be
captured in a CUDA graph.

- :class:`SequentialLDL` (``"sequential"``, the CPU default): SuperLU's
  ``L D L^T`` walked by one thread in a Warp kernel.
- :class:`LevelScheduledLDL` (``"levels"``, the CUDA default): the same factor
  in the nested-dissection order, its rows grouped by dependency level.
- :class:`CholmodSolver` (``"cholmod"``, optional: ``pip install
  "warpmorph[cholmod]"``): CHOLMOD through ``cholespy``, on the CPU.
"""

import numpy as np
import warp as wp

from . import ordering
from .factorization import LDLFactor
from .kernels import triangular_solve as ts

SOLVERS = ("auto", "sequential", "levels", "cholmod")


class Solver:
    """The interface of a factorised ``H_ff``.

    Attributes
    ----------
    device : Warp device the right-hand sides live on
    size : int, m, the number of free unknowns
    position : (m,) int32, row of the right-hand side (and solution) that
        unknown i occupies
    factor_nnz : int, nonzeros of the factor below the diagonal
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
            _float64(1.0 / factor.diag, cpu),
        ]

    def solve(self, rhs):
        m, k = rhs.shape
        flat = wp.array(ptr=rhs.ptr, dtype=wp.float64, shape=(3 * m * k,), device=self.device)
        if k == 1:
            wp.launch(ts.ldl_sequential_one_kernel, dim=1, inputs=self._inputs + [flat], device=self.device)
        else:
            wp.launch(ts.ldl_sequential_many_kernel, dim=1, inputs=self._inputs + [3 * k, flat],
                      device=self.device)


class LevelScheduledLDL(Solver):
    """``L D L^T`` with each pass run level by level, on any device.

    The factor is made once on the host (in nested-dissection order, for a
    shallow dependency graph, when ``points`` are given) and uploaded once.
    Each pass is a fixed list of launches: a level of at least ``wide_level``
    rows is one launch with a thread per row and frame; a run of thinner
    levels is one launch with a block per frame (``chain_block`` threads).

    Parameters
    ----------
    matrix : (m, m) scipy sparse, symmetric positive definite
    device : Warp device
    points : (m, 3) float or None, a position for each unknown (for the
        nested-dissection order); None: the minimum-degree order
    wide_level : int
    chain_block : int, threads per block in a run of thin levels

    Attributes
    ----------
    levels : (forward, backward) number of dependency levels of each pass
    launches : (forward, backward) launches per pass
    """

    name = "levels"

    def __init__(self, matrix, device, points=None, wide_level=4, chain_block=128):
        self.device = wp.get_device(device)
        pre_order = None if points is None else ordering.nested_dissection(matrix, points)
        factor = LDLFactor(matrix, pre_order=pre_order)
        self.factor = factor
        self.size, self.position, self.factor_nnz = factor.size, factor.position, factor.nnz
        self.chain_block = int(chain_block)
        rows = _csr_of_lower(factor.lower)
        cols = factor.lower
        d = self.device
        self._passes = []
        self.levels = []
        self.launches = []
        for by, backward in ((rows, 0), (cols, 1)):
            level = dependency_levels(by.indptr, by.indices, backward)
            steps = level_runs(level, wide_level)
            schedule = np.argsort(level, kind="stable")  # within a level any order works
            arrays = [_int32(by.indptr, d), _int32(by.indices, d), _float64(by.data, d),
                      _float64(1.0 / factor.diag, d), backward, _int32(schedule, d)]
            self._passes.append((arrays, steps))
            self.levels.append(int(level.max()) + 1 if level.size else 0)
            self.launches.append(len(steps))
        self.levels, self.launches = tuple(self.levels), tuple(self.launches)

    def solve(self, rhs):
        k = rhs.shape[1]
        for arrays, steps in self._passes:
            for kind, first, count in steps:
                if kind == "rows":
                    wp.launch(ts.ldl_level_rows_kernel, dim=(count, k), inputs=arrays + [first, rhs],
                              device=self.device)
                else:
                    wp.launch_tiled(ts.ldl_level_chain_kernel, dim=(k,), inputs=arrays + [first, first + count, rhs],
                                    block_dim=self.chain_block, device=self.device)


def dependency_levels(indptr, indices, backward):
    """Level of each row in a substitution pass (see ``dependency_levels_kernel``).

    Parameters
    ----------
    indptr, indices : CSR (forward) or CSC (backward) of the strictly lower factor
    backward : int, 0 or 1

    Returns
    -------
    (m,) int32
    """
    cpu = "cpu"
    level = wp.zeros(indptr.size - 1, dtype=wp.int32, device=cpu)
    wp.launch(ts.dependency_levels_kernel, dim=1,
              inputs=[_int32(indptr, cpu), _int32(indices, cpu), int(backward)], outputs=[level], device=cpu)
    return level.numpy()


def level_runs(level, wide_level):
    """The launches of a pass: ``("rows", first, count)`` for a level of at
    least ``wide_level`` rows, ``("chain", first, count)`` for a run of
    consecutive thinner levels; ``first`` indexes the rows sorted by level."""
    counts = np.bincount(level) if level.size else np.zeros(0, dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)])
    steps = []
    for lev, count in enumerate(counts.tolist()):
        first = int(starts[lev])
        if count >= wide_level:
            steps.append(("rows", first, count))
        elif steps and steps[-1][0] == "chain":
            kind, start, length = steps[-1]
            steps[-1] = (kind, start, length + count)
        else:
            steps.append(("chain", first, count))
    return steps


class CholmodSolver(Solver):
    """CHOLMOD (``cholespy``) on the CPU, the matrix in the given order.

    Optional: ``pip install "warpmorph[cholmod]"``. cholespy bundles CHOLMOD
    (LGPL-2.1+, its Supernodal module GPL-2+), which is why it is not the
    default of this MIT package. It copies its right-hand sides.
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
        self._solver = cholespy.CholeskySolverD(
            self.size, coo.row.astype(np.int32), coo.col.astype(np.int32), coo.data.astype(np.float64),
            cholespy.MatrixType.COO,
        )
        self.factor_nnz = None

    def solve(self, rhs):
        m, k = rhs.shape
        values = rhs.numpy().reshape(m, 3 * k)
        solution = np.empty_like(values)
        self._solver.solve(np.ascontiguousarray(values), solution)
        rhs.assign(solution.reshape(m, k, 3))


def make_solver(kind, matrix, device, points=None):
    """The solver ``kind`` (one of SOLVERS) for ``matrix`` with right-hand
    sides on ``device``; "auto": sequential on the CPU, levels on CUDA."""
    if kind not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {kind!r}")
    if kind == "auto":
        kind = "levels" if device.is_cuda else "sequential"
    if kind in ("sequential", "cholmod") and device.is_cuda:
        raise ValueError(f'solver="{kind}" runs on the CPU only; on {device} use "levels" or "auto"')
    if kind == "sequential":
        return SequentialLDL(matrix)
    if kind == "cholmod":
        return CholmodSolver(matrix)
    return LevelScheduledLDL(matrix, device, points=points)
