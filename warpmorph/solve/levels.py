"""``"levels"``, 0.2's CUDA default: the factor in nested-dissection order, its
elimination tree cut into chains, each level of chains one launch."""

import threading

import numpy as np
import warp as wp

from ..kernels import triangular_solve as ts
from . import ordering
from .base import Solver, _csr_of_lower, _float64, _int32
from .factor import LDLFactor
from .supernodes import elimination_tree

#: Warp's CPU backend keeps a tile kernel's shared memory in one static
#: variable, and a CPU launch releases the GIL: two threads running the
#: chain kernel at once corrupt each other (a crash, seen). One lock for every
#: level-scheduled solve on the CPU.
_CPU_TILE_LOCK = threading.Lock()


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
    parent = elimination_tree(lower)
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
