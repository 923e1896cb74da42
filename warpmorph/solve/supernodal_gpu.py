"""``"supernodal"``, the CUDA default: the host's ``L D L^T`` factor cut into
supernodes, each solved as a dense triangle, the supernodal elimination tree
level by level.

Per level of the supernodal tree, forward pass (leaves first):

1. every row of the level's supernodes gathers its entries of L outside its
   own supernode (columns of supernodes finished earlier): one block of 32
   threads per row and frame (``triangular_solve.ldl_chains_kernel`` with
   one-row chains), so a large separator's rows are spread over many blocks;
2. each supernode solves its dense unit triangle, one block per supernode
   and frame (``supernodal_solve.supernode_triangles_kernel``).

The backward pass runs the levels in reverse: each column gathers its
entries below its supernode (and takes ``1 / D``), then the transposed
triangle. All launches go into the frame's CUDA graph as before. The
partition (``supernode_partition``) is one plain function of the factor, to be
swapped for another (e.g. ``solve/supernodes.find_supernodes``) without
touching the solve. The factor is postordered first
(``solve/supernodes.postorder``), so elimination-tree chains are column ranges.

The elimination order is chosen per mesh (``order="auto"``): minimum degree
and, where positions are given, geometric nested dissection are both
factorised, and the one with the lower modelled solve time
(``solve_cost``: fill read once per pass, plus a fixed cost per level and per
panel on the critical path) is kept.
"""

import numpy as np
import scipy.sparse as sp
import warp as wp

from ..kernels import supernodal_solve as sk
from ..kernels import triangular_solve as ts
from . import ordering
from .base import Solver, _float64, _int32
from .factor import LDLFactor
from .levels import LevelScheduledLDL
from .supernodes import elimination_tree, permute_lower, postorder

#: Explicit zeros allowed in a supernode's triangle: at least this share of it holds entries of L.
MIN_DENSITY = 0.5
#: Threads per triangle block on CUDA (a multiple of 32).
BLOCK_DIM = 256

# The solve-time model of ``solve_cost`` (seconds; an H100-sized guess, used only to rank orders)
_LEVEL_SECONDS = 5e-6  # two launches per level and pass, in a graph
_PANEL_SECONDS = 1.5e-6  # two block barriers and a warp's small triangle per panel
_BLOCK_BYTES_PER_SECOND = 50e9  # what one block streams of its own triangle
_DEVICE_BYTES_PER_SECOND = 1.5e12  # the factor read by the whole device


class SupernodalLDL(Solver):
    """``L D L^T`` (SuperLU, on the host) solved by supernodes on any device.

    Parameters
    ----------
    matrix : (m, m) scipy sparse, symmetric positive definite
    device : Warp device
    points : (m, 3) float or None, a position for each unknown (enables the
        nested-dissection candidate)
    order : "auto" (the lower ``solve_cost`` of the candidates), "mmd" or "nd"
    block_dim : threads per triangle block on CUDA (1 on the CPU)
    max_size : int, columns of the largest supernode (at most ``MAX_SUPERNODE``)

    Attributes
    ----------
    order : str, the order used
    order_costs : dict, order -> (modelled seconds per 3-column solve, nnz(L), levels)
    supernodes : int
    levels : int, levels of the supernodal tree (2 launches each per pass)
    largest_supernode : int, its columns
    launches : (forward, backward) launches per pass
    """

    name = "supernodal"

    def __init__(self, matrix, device, points=None, order="auto", block_dim=BLOCK_DIM,
                 max_size=sk.MAX_SUPERNODE):
        self.device = wp.get_device(device)
        if not 1 <= max_size <= sk.MAX_SUPERNODE:
            raise ValueError(f"max_size must be in [1, {sk.MAX_SUPERNODE}], got {max_size}")
        if order not in ("auto", "mmd", "nd"):
            raise ValueError(f'order must be "auto", "mmd" or "nd", got {order!r}')
        if order == "nd" and points is None:
            raise ValueError('order="nd" needs a position for each unknown (points)')
        names = ["mmd", "nd"] if order == "auto" else [order]
        if points is None:
            names = ["mmd"]
        best = None
        self.order_costs = {}
        for name in names:
            pre_order = ordering.nested_dissection(matrix, points) if name == "nd" else None
            factor = LDLFactor(matrix, pre_order=pre_order)
            # postordered: each subtree's columns consecutive, the heaviest child last, so chains are ranges
            order_ = postorder(elimination_tree(factor.lower), weight=np.diff(factor.lower.indptr))
            plan = SupernodePlan(permute_lower(factor.lower, order_), max_size=max_size)
            cost = solve_cost(plan)
            self.order_costs[name] = (cost, factor.nnz, plan.levels)
            if best is None or cost < best[0]:
                best = (cost, name, factor, plan, order_)
        _, self.order, factor, plan, post = best
        self.factor = factor
        rank = np.empty_like(post)
        rank[post] = np.arange(post.size)
        diag = factor.diag[post]
        self.size, self.factor_nnz = factor.size, factor.nnz
        self.position = rank[factor.position].astype(np.int32)
        self.supernodes, self.levels = plan.col0.size, plan.levels
        self.largest_supernode = int(plan.size.max(initial=0))
        self.block_dim = int(block_dim) if self.device.is_cuda else 1
        if self.device.is_cuda and self.block_dim % 32:
            raise ValueError(f"block_dim must be a multiple of 32 on CUDA, got {block_dim}")
        d = self.device
        forward, backward = plan.outside
        one_row = _int32(np.arange(self.size + 1), d)
        level_rows = _int32(plan.level_rows, d)
        self._gathers = [
            [_int32(forward.indptr, d), _int32(forward.indices, d), _float64(forward.data, d),
             _float64(1.0 / diag, d), 0, level_rows, one_row],
            [_int32(backward.indptr, d), _int32(backward.indices, d), _float64(backward.data, d),
             _float64(1.0 / diag, d), 1, level_rows, one_row],
        ]
        self._triangles = [_int32(plan.col0, d), _int32(plan.size, d),
                           wp.array(plan.square_start, dtype=wp.int64, device=d), _float64(plan.squares, d)]
        # per level: (first row, rows, forward gather needed, first supernode, supernodes)
        self._steps = plan.steps
        self.launches = (sum(1 + s[2] for s in plan.steps), 2 * plan.levels)

    solve = LevelScheduledLDL.solve  # _launch, under the CPU tile lock on the CPU

    def _launch(self, rhs):
        k = rhs.shape[1]
        d = self.device
        col0, size, square_start, squares = self._triangles
        for backward, steps in ((0, self._steps), (1, self._steps[::-1])):
            for first_row, rows, gather, first_sn, count in steps:
                if gather or backward:
                    wp.launch_tiled(ts.ldl_chains_kernel, dim=(rows, k),
                                    inputs=self._gathers[backward] + [first_row, rhs], block_dim=32, device=d)
                wp.launch(sk.supernode_triangles_kernel, dim=count * k * self.block_dim,
                          inputs=[col0, size, square_start, squares, backward, first_sn, self.block_dim, rhs],
                          block_dim=self.block_dim, device=d)


class SupernodePlan:
    """The supernodes of a factor, their levels and their dense triangles.

    Parameters
    ----------
    lower : (m, m) CSC, strictly lower part of L, sorted indices

    Attributes
    ----------
    col0, size : (S,) int32, first column and columns of each supernode, ordered by level
    level_of : (S,) int64, its level (0: depends on no other supernode)
    levels : int
    square_start : (S,) int64, offset of its s x s square in ``squares``
    squares : (sum s^2,) float64, each triangle by columns below the diagonal, transposed above
    level_rows : (m,) int64, the rows of the supernodes, level by level
    outside : (forward CSR, backward CSC), the entries of L outside every triangle
    steps : list of (first row, rows, forward gather needed, first supernode, supernodes), one per level
    """

    def __init__(self, lower, max_size=sk.MAX_SUPERNODE, min_density=MIN_DENSITY):
        m = lower.shape[0]
        starts = supernode_partition(lower, max_size, min_density)
        piece = np.repeat(np.arange(starts.size - 1), np.diff(starts))
        level = supernode_levels(lower, piece, starts.size - 1)
        by_level = np.argsort(level, kind="stable")
        self.col0 = starts[:-1][by_level].astype(np.int32)
        self.size = np.diff(starts)[by_level].astype(np.int32)
        self.level_of = level[by_level]
        self.levels = int(level.max(initial=-1) + 1)
        sq = self.size.astype(np.int64) ** 2
        self.square_start = np.concatenate([[0], np.cumsum(sq)[:-1]]).astype(np.int64)
        # squares, in the supernodes' level order
        rank = np.empty_like(by_level)
        rank[by_level] = np.arange(by_level.size)
        cols = np.repeat(np.arange(m), np.diff(lower.indptr))
        rows = lower.indices
        inside = piece[rows] == piece[cols]
        sn = rank[piece[cols[inside]]]
        a = cols[inside] - self.col0[sn]
        b = rows[inside] - self.col0[sn]
        s = self.size[sn].astype(np.int64)
        self.squares = np.zeros(int(sq.sum()), dtype=np.float64)
        self.squares[self.square_start[sn] + a * s + b] = lower.data[inside]
        self.squares[self.square_start[sn] + b * s + a] = lower.data[inside]
        outside = sp.csc_matrix((lower.data[~inside], (rows[~inside], cols[~inside])), shape=(m, m))
        outside.sort_indices()
        forward = outside.tocsr()
        forward.sort_indices()
        self.outside = (forward, outside)
        # rows level by level: each supernode's columns, supernodes in level order
        self.level_rows = (np.repeat(self.col0.astype(np.int64) - np.concatenate([[0], np.cumsum(self.size)[:-1]]),
                                     self.size) + np.arange(m))
        sn_bounds = np.searchsorted(self.level_of, np.arange(self.levels + 1))
        row_bounds = np.concatenate([[0], np.cumsum(self.size)])[sn_bounds]
        has_outside = np.diff(forward.indptr) > 0
        self.steps = []
        for lv in range(self.levels):
            r0, r1 = int(row_bounds[lv]), int(row_bounds[lv + 1])
            gather = bool(has_outside[self.level_rows[r0:r1]].any())
            self.steps.append((r0, r1 - r0, gather, int(sn_bounds[lv]), int(sn_bounds[lv + 1] - sn_bounds[lv])))


def supernode_partition(lower, max_size=sk.MAX_SUPERNODE, min_density=MIN_DENSITY):
    """Supernodes: ranges of consecutive columns along elimination-tree chains.

    Columns ``j`` and ``j + 1`` may share a supernode when ``j + 1`` is the
    parent of ``j``; such runs are cut into pieces of at most ``max_size``
    columns, and a piece whose triangle holds fewer than ``min_density`` of
    its ``s (s - 1) / 2`` places is halved until it does.

    Parameters
    ----------
    lower : (m, m) CSC, strictly lower part of L, sorted indices
    max_size : int
    min_density : float in [0, 1]

    Returns
    -------
    (S + 1,) int64, the first column of each supernode, then m
    """
    m = lower.shape[0]
    parent = elimination_tree(lower)
    breaks = np.flatnonzero(parent[:-1] != np.arange(1, m)) + 1
    run_starts = np.concatenate([[0], breaks])
    run_ends = np.concatenate([breaks, [m]])
    # cut runs into pieces of at most max_size
    cuts = (run_ends - run_starts - 1) // max_size
    first = np.repeat(run_starts, cuts)
    nth = np.arange(first.size) - np.repeat(np.cumsum(cuts) - cuts, cuts) + 1
    starts = np.union1d(np.concatenate([run_starts, first + nth * max_size]), [m])
    cols = np.repeat(np.arange(m), np.diff(lower.indptr))
    rows = lower.indices
    while True:
        piece = np.repeat(np.arange(starts.size - 1), np.diff(starts))
        inside = piece[rows] == piece[cols]
        filled = np.bincount(piece[cols[inside]], minlength=starts.size - 1)
        s = np.diff(starts)
        sparse_pieces = np.flatnonzero((s > 1) & (filled < min_density * s * (s - 1) / 2))
        if sparse_pieces.size == 0:
            return starts.astype(np.int64)
        halves = starts[sparse_pieces] + s[sparse_pieces] // 2
        starts = np.union1d(starts, halves)


def supernode_levels(lower, piece, count):
    """The level of each supernode: one more than the highest supernode it
    depends on (0 for none), through the elimination tree.

    Parameters
    ----------
    lower : (m, m) CSC, strictly lower part of L
    piece : (m,) int, the supernode of each column (consecutive ranges)
    count : int, number of supernodes

    Returns
    -------
    (count,) int64
    """
    has_parent = np.diff(lower.indptr) > 0
    child = np.flatnonzero(has_parent)
    parent = lower.indices[lower.indptr[:-1][has_parent]]
    crossing = piece[child] != piece[parent]
    # children in increasing order: a supernode's level is final before any of its columns is a child
    child_piece = piece[child[crossing]].tolist()
    parent_piece = piece[parent[crossing]].tolist()
    level = [0] * count
    for c, p in zip(child_piece, parent_piece):
        if level[c] + 1 > level[p]:
            level[p] = level[c] + 1
    return np.asarray(level, dtype=np.int64)


def solve_cost(plan):
    """Modelled seconds of one 3-column solve with ``plan`` on a GPU (to rank
    orders, not to report): per pass, a fixed cost per level, the largest
    supernode of each level (its panels and its triangle streamed by one
    block), and the whole factor read once."""
    panels = np.ceil(plan.size / sk.PANEL)
    own = panels * _PANEL_SECONDS + 4.0 * plan.size.astype(np.float64) ** 2 / _BLOCK_BYTES_PER_SECOND
    critical = np.zeros(plan.levels)
    np.maximum.at(critical, plan.level_of, own)
    outside_nnz = plan.outside[1].nnz
    read = (12.0 * outside_nnz + 4.0 * float(np.sum(plan.size.astype(np.float64) ** 2))) / _DEVICE_BYTES_PER_SECOND
    return 2.0 * (plan.levels * _LEVEL_SECONDS + float(critical.sum()) + read)
