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

import threading

import numpy as np
import warp as wp

from . import ordering
from .factorization import LDLFactor
from .kernels import triangular_solve as ts

SOLVERS = ("auto", "sequential", "levels", "cholmod")

#: Warp's CPU backend keeps a tile kernel's shared memory in one static
#: variable, and a CPU launch releases the GIL: two threads running the
#: chain kernel at once corrupt each other (a crash, seen). One lock for every
#: level-scheduled solve on the CPU.
_CPU_TILE_LOCK = threading.Lock()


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
        wp.launch(ts.ldl_sequential_kernel, dim=1, inputs=self._inputs + [3 * k, flat], device=self.device)


class LevelScheduledLDL(Solver):
    """``L D L^T`` with both passes run chain by chain, on any device.

    The factor is made once on the host (in nested-dissection order, for a
    shallow elimination tree, when ``points`` are given) and uploaded once.
    The elimination tree is cut into chains (see ``elimination_chains``); the
    forward pass runs the chains of each level of the contracted tree in one
    launch, a block per chain and frame, leaves first; the backward pass runs
    the same launches in reverse, each chain backwards.

    Parameters
    ----------
    matrix : (m, m) scipy sparse, symmetric positive definite
    device : Warp device
    points : (m, 3) float or None, a position for each unknown (for the
        nested-dissection order); None: the minimum-degree order
    block_dim : int, threads per chain (the entries of a row are split among them)

    Attributes
    ----------
    levels : int, launches per pass (levels of the contracted tree)
    chains : int, number of chains
    longest_chain : int, rows of the longest chain
    launches : (forward, backward) launches per pass
    """

    name = "levels"

    def __init__(self, matrix, device, points=None, block_dim=32):
        self.device = wp.get_device(device)
        pre_order = None if points is None else ordering.nested_dissection(matrix, points)
        factor = LDLFactor(matrix, pre_order=pre_order)
        self.factor = factor
        self.size, self.position, self.factor_nnz = factor.size, factor.position, factor.nnz
        self.block_dim = int(block_dim)
        chain_of, level = elimination_chains(factor.lower)
        # chains sorted by level; rows of a chain in increasing order
        chain_order = np.lexsort((np.arange(level.size), level))
        rank = np.empty_like(chain_order)
        rank[chain_order] = np.arange(chain_order.size)
        row_order = np.lexsort((np.arange(self.size), rank[chain_of]))
        counts = np.bincount(rank[chain_of], minlength=level.size)
        chain_start = np.concatenate([[0], np.cumsum(counts)])
        level_sorted = level[chain_order]
        level_start = np.searchsorted(level_sorted, np.arange(level_sorted.max(initial=-1) + 2))
        self.levels = int(level_start.size - 1)
        self.chains = int(level.size)
        self.longest_chain = int(counts.max(initial=0))
        self.launches = (self.levels, self.levels)
        backward_rows = _reverse_within(row_order, chain_start)
        rows = _csr_of_lower(factor.lower)
        d = self.device
        diag_inv = _float64(1.0 / factor.diag, d)
        starts = _int32(chain_start, d)
        steps = [(int(level_start[i]), int(level_start[i + 1] - level_start[i])) for i in range(self.levels)]
        self._passes = [
            ([_int32(rows.indptr, d), _int32(rows.indices, d), _float64(rows.data, d), diag_inv, 0,
              _int32(row_order, d), starts], steps),
            ([_int32(factor.lower.indptr, d), _int32(factor.lower.indices, d), _float64(factor.lower.data, d),
              diag_inv, 1, _int32(backward_rows, d), starts], steps[::-1]),
        ]

    def solve(self, rhs):
        if self.device.is_cuda:
            self._launch(rhs)
        else:
            with _CPU_TILE_LOCK:
                self._launch(rhs)

    def _launch(self, rhs):
        k = rhs.shape[1]
        for arrays, steps in self._passes:
            for first, count in steps:
                wp.launch_tiled(ts.ldl_chains_kernel, dim=(count, k), inputs=arrays + [first, rhs],
                                block_dim=self.block_dim, device=self.device)


def _reverse_within(rows, starts):
    """``rows`` with each segment ``starts[c]:starts[c + 1]`` reversed."""
    segment = np.repeat(np.arange(starts.size - 1), np.diff(starts))
    offset = np.arange(rows.size) - starts[segment]
    return rows[starts[segment + 1] - 1 - offset]


def elimination_chains(lower):
    """Cut the elimination tree of a factor into chains.

    A chain is a maximal path whose upper nodes each have exactly one child;
    contracting every chain to one node leaves a tree whose height is the
    number of launches a pass needs.

    Parameters
    ----------
    lower : (m, m) CSC, strictly lower part of L, sorted indices

    Returns
    -------
    chain_of : (m,) int64, the chain of each row
    level : (c,) int64, height of each chain in the contracted tree (0: no chain below it)
    """
    m = lower.shape[0]
    has_parent = np.diff(lower.indptr) > 0
    parent = np.full(m, -1, dtype=np.int64)
    parent[has_parent] = lower.indices[lower.indptr[:-1][has_parent]]
    children = np.bincount(parent[parent >= 0], minlength=m)
    only_child = np.full(m, -1, dtype=np.int64)
    with_parent = np.flatnonzero(parent >= 0)
    only_child[parent[with_parent]] = with_parent  # meaningful where children == 1
    # the bottom node of each node's chain, by pointer doubling
    bottom = np.where(children == 1, only_child, np.arange(m))
    while True:
        deeper = bottom[bottom]
        if np.array_equal(deeper, bottom):
            break
        bottom = deeper
    heads, chain_of = np.unique(bottom, return_inverse=True)
    # the chain below each chain's bottom node: heights, children before parents
    level = np.zeros(heads.size, dtype=np.int64)
    parent_chain = np.where(parent >= 0, chain_of[np.maximum(parent, 0)], -1)
    crossing = np.flatnonzero((parent >= 0) & (parent_chain != chain_of))
    crossing = crossing[np.argsort(crossing, kind="stable")]
    child_chain = chain_of[crossing].tolist()
    up_chain = parent_chain[crossing].tolist()
    level_list = level.tolist()
    for c, p in zip(child_chain, up_chain):  # rows in increasing order: a chain is final before it is read
        if level_list[c] + 1 > level_list[p]:
            level_list[p] = level_list[c] + 1
    return chain_of, np.asarray(level_list, dtype=np.int64)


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
