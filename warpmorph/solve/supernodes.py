"""Supernodes of an ``L D L^T`` factor: its columns grouped into dense blocks.

A supernode is a run of consecutive columns ``c0 .. c1 - 1`` of ``L`` in which
each column's parent in the elimination tree is the next column. Below its
diagonal block, such a run has one row pattern, that of its last column
(the patterns of a tree path are nested), so the supernode is one dense block
of ``height x width`` entries: its diagonal block (unit lower triangular) on
top, the rows below under it. A substitution then reads one row index per
block row instead of one per entry, and the block's values stream from
memory in order.

*Fundamental* supernodes hold no zeros: a column joins the run when its
pattern is the next column's plus that column. *Relaxed* supernodes also take
runs whose patterns differ, paying with a few explicit zeros for wider blocks
(CHOLMOD's rule, ``RELAX``).

The factor is first put in a postorder of its elimination tree, the largest
child last: this keeps every subtree's columns contiguous (so the two passes
can be split by subtree) and makes the runs long. A postorder is a
topological order of the tree, so the relabelled ``L`` is exactly the factor
of the relabelled matrix; only the row of each unknown (``position``) changes.

Plain numpy; the solvers copy the arrays into Warp arrays themselves.
"""

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

#: Relaxed merging (CHOLMOD's defaults): two neighbouring supernodes are merged
#: when the merged block is at most ``width`` columns wide and at most
#: ``zeros`` of its stored strictly-lower entries are explicit zeros, for the
#: first ``(width, zeros)`` pair that allows it.
RELAX = ((4, 1.0), (16, 0.8), (48, 0.1), (np.inf, 0.05))


@dataclass(frozen=True)
class Supernodes:
    """The supernode partition of a factor's columns (every array int64).

    Attributes
    ----------
    start : (s + 1,) supernode ``k`` holds the columns ``start[k]:start[k + 1]``
    row_start : (s + 1,) supernode ``k``'s rows are ``rows[row_start[k]:row_start[k + 1]]``
    rows : (r,) each supernode's row pattern: its own columns first
        (``start[k] .. start[k + 1] - 1``), then the rows below, increasing
    parent : (s,) the supernodal elimination tree: the supernode holding the
        first row below ``k`` (always ``> k``), -1 for a root
    level : (s,) height above the leaves (0: no supernode below it); the
        supernodes of one level are independent in both passes
    block_start : (s + 1,) where supernode ``k``'s dense block starts in a
        value array of ``block_start[-1]`` entries (``height * width`` each)
    explicit_zeros : int, stored strictly-lower entries that are zero in ``L``
        (0 for fundamental supernodes)
    """

    start: np.ndarray
    row_start: np.ndarray
    rows: np.ndarray
    parent: np.ndarray
    level: np.ndarray
    block_start: np.ndarray
    explicit_zeros: int

    @property
    def count(self):
        """int, number of supernodes."""
        return self.start.size - 1

    @property
    def width(self):
        """(s,) int64, columns of each supernode."""
        return np.diff(self.start)

    @property
    def height(self):
        """(s,) int64, rows of each supernode's block (its width plus the rows below)."""
        return np.diff(self.row_start)

    def level_schedule(self):
        """Supernodes sorted by level, leaves first.

        Returns
        -------
        order : (s,) int64, supernodes by level (increasing index within a level)
        level_start : (levels + 1,) int64, level ``l`` is ``order[level_start[l]:level_start[l + 1]]``
        """
        order = np.lexsort((np.arange(self.count), self.level))
        level_start = np.searchsorted(self.level[order], np.arange(self.level.max(initial=-1) + 2))
        return order, level_start


@dataclass(frozen=True)
class SupernodalFactor:
    """An ``LDLFactor`` in postorder, with its supernodes and dense blocks.

    ``H = P^T L D L^T P`` as before; unknown ``i`` sits at row ``position[i]``.

    Attributes
    ----------
    size : int, m
    position : (m,) int32, row of the postordered factor that unknown i occupies
    lower : (m, m) CSC, strictly lower part of the postordered L, sorted indices
    diag : (m,) float64, D in postorder
    supernodes : Supernodes
    values : (supernodes.block_start[-1],) float64, the dense blocks: supernode
        ``k``'s block is ``values[block_start[k]:block_start[k + 1]]``, row-major
        ``(height[k], width[k])``, row ``r`` standing for factor row
        ``rows[row_start[k] + r]``; its top ``width x width`` part is the unit
        lower triangle (ones on the diagonal, zeros above), the explicit zeros
        of relaxation stored as 0.0
    nnz : int, nonzeros of L below the diagonal (explicit zeros not counted)
    """

    size: int
    position: np.ndarray
    lower: sp.csc_matrix
    diag: np.ndarray
    supernodes: Supernodes
    values: np.ndarray
    nnz: int


def supernodal_factor(factor, relax=RELAX):
    """``factor`` (an ``LDLFactor``) postordered, cut into supernodes, with its blocks.

    Parameters
    ----------
    factor : warpmorph.solve.factor.LDLFactor (or anything with ``lower``,
        ``diag``, ``position``)
    relax : sequence of (width, zero fraction) pairs (see ``RELAX``), or None
        for fundamental supernodes only

    Returns
    -------
    SupernodalFactor
    """
    position, lower, diag = postordered(factor)
    supernodes = find_supernodes(lower, relax=relax)
    return SupernodalFactor(
        size=int(lower.shape[0]), position=position, lower=lower, diag=diag, supernodes=supernodes,
        values=dense_blocks(lower, supernodes), nnz=int(lower.nnz),
    )


def postordered(factor):
    """``factor`` relabelled in a postorder of its elimination tree, the
    heaviest child last (see the module docstring).

    Parameters
    ----------
    factor : LDLFactor (``lower``, ``diag``, ``position``)

    Returns
    -------
    position : (m,) int32, row of unknown i in the postordered factor
    lower : (m, m) CSC, strictly lower part of the postordered L, sorted indices
    diag : (m,) float64, D in postorder
    """
    lower = sp.csc_matrix(factor.lower)
    lower.sort_indices()
    order = postorder(elimination_tree(lower), np.diff(lower.indptr))
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return (rank[np.asarray(factor.position)].astype(np.int32), permute_lower(lower, order),
            np.asarray(factor.diag, dtype=np.float64)[order])


def elimination_tree(lower):
    """Parent of each column in the elimination tree of ``L``.

    Parameters
    ----------
    lower : (m, m) CSC, strictly lower part of L, sorted indices

    Returns
    -------
    (m,) int64: the first row below the diagonal of each column, -1 for a root
    """
    m = lower.shape[0]
    has_parent = np.diff(lower.indptr) > 0
    parent = np.full(m, -1, dtype=np.int64)
    parent[has_parent] = lower.indices[lower.indptr[:-1][has_parent]]
    return parent


def postorder(parent, weight=None):
    """A postorder of a forest: every subtree contiguous, children before parents.

    Parameters
    ----------
    parent : (m,) int, parent of each node (> the node), -1 for a root
    weight : (m,) or None; children are visited by increasing weight, so the
        heaviest child comes right before its parent (for long supernodes,
        pass each column's count)

    Returns
    -------
    (m,) int64, ``order[k]`` is the node placed k-th
    """
    parent = np.asarray(parent, dtype=np.int64)
    m = parent.size
    weight = np.zeros(m) if weight is None else np.asarray(weight)
    # children of every node (and the roots, under a virtual node m) by increasing weight
    up = np.where(parent >= 0, parent, m)
    by_parent = np.lexsort((np.arange(m), weight, up))
    child_start = np.searchsorted(up[by_parent], np.arange(m + 2))
    children = by_parent.tolist()
    child_start = child_start.tolist()
    order = []
    # iterative depth-first search: (node, next child slot); heaviest child visited last
    stack = [(m, child_start[m])]
    while stack:
        node, slot = stack.pop()
        if slot < child_start[node + 1]:
            stack.append((node, slot + 1))
            child = children[slot]
            stack.append((child, child_start[child]))
        elif node < m:
            order.append(node)
    return np.asarray(order, dtype=np.int64)


def permute_lower(lower, order):
    """``L`` with its rows and columns relabelled: column ``order[k]`` becomes
    column k. ``order`` must be a topological order of the elimination tree
    (children first), so the result is strictly lower too.

    Parameters
    ----------
    lower : (m, m) CSC strictly lower
    order : (m,) int permutation

    Returns
    -------
    (m, m) CSC, sorted indices
    """
    permuted = sp.csc_matrix(sp.csc_matrix(lower)[order][:, order])
    permuted.sort_indices()
    rows = permuted.indices
    cols = np.repeat(np.arange(permuted.shape[1]), np.diff(permuted.indptr))
    if (rows <= cols).any():
        raise ValueError("order is not a topological order of the elimination tree")
    return permuted


def find_supernodes(lower, relax=RELAX):
    """The (relaxed) supernode partition of a factor's columns.

    Parameters
    ----------
    lower : (m, m) CSC, strictly lower part of L, sorted indices (best in
        postorder, see ``postorder``)
    relax : sequence of (width, zero fraction) pairs, or None (fundamental only)

    Returns
    -------
    Supernodes
    """
    m = lower.shape[0]
    parent = elimination_tree(lower)
    count = np.diff(lower.indptr).astype(np.int64)
    # fundamental: column j continues j - 1's run when it is its parent and
    # its pattern is j - 1's less itself
    joins = np.zeros(m, dtype=bool)
    joins[1:] = (parent[:-1] == np.arange(1, m)) & (count[:-1] == count[1:] + 1)
    start = np.flatnonzero(~joins)
    if relax is not None and start.size:
        start = _relaxed(start, parent, count, m, relax)
    start = np.concatenate([start, [m]]).astype(np.int64)
    width = np.diff(start)
    last = start[1:] - 1
    below = count[last]
    height = width + below
    row_start = np.concatenate([[0], np.cumsum(height)]).astype(np.int64)
    # each block's rows: its columns, then its last column's pattern
    rows = np.empty(row_start[-1], dtype=np.int64)
    sn_of_row = np.repeat(np.arange(width.size), height)
    offset = np.arange(rows.size) - row_start[sn_of_row]
    own = offset < width[sn_of_row]
    rows[own] = start[sn_of_row[own]] + offset[own]
    below_rows = ~own
    k = sn_of_row[below_rows]
    rows[below_rows] = lower.indices[lower.indptr[last[k]] + offset[below_rows] - width[k]]
    supernode_of_column = np.repeat(np.arange(width.size), width)
    parent_sn = np.full(width.size, -1, dtype=np.int64)
    has_parent = below > 0
    parent_sn[has_parent] = supernode_of_column[rows[row_start[:-1][has_parent] + width[has_parent]]]
    level = np.zeros(width.size, dtype=np.int64)
    level_list = level.tolist()
    for s, p in zip(np.flatnonzero(has_parent).tolist(), parent_sn[has_parent].tolist()):
        if level_list[s] + 1 > level_list[p]:  # p > s: s's level is final when it is read
            level_list[p] = level_list[s] + 1
    level = np.asarray(level_list, dtype=np.int64)
    stored = int((width * (width - 1) // 2 + width * below).sum())
    return Supernodes(
        start=start, row_start=row_start, rows=rows, parent=parent_sn, level=level,
        block_start=np.concatenate([[0], np.cumsum(height * width)]).astype(np.int64),
        explicit_zeros=stored - int(lower.nnz),
    )


def _relaxed(start, parent, count, m, relax):
    """Merge neighbouring fundamental supernodes (first columns ``start``)
    along tree paths while ``relax`` allows the zeros it costs."""
    ends = np.concatenate([start[1:], [m]])
    # strictly-lower nonzeros of each fundamental supernode
    nnz = np.add.reduceat(count, start).tolist()
    starts, ends_list = start.tolist(), ends.tolist()
    count_list, parent_list = count.tolist(), parent.tolist()
    rules = [(float(w), float(z)) for w, z in relax]
    merged = [starts[0]]
    first, actual = starts[0], nnz[0]
    for b in range(1, len(starts)):
        c0, c1 = starts[b], ends_list[b]
        if parent_list[c0 - 1] == c0:
            w = c1 - first
            stored = w * (w - 1) // 2 + w * count_list[c1 - 1]
            zeros = (stored - actual - nnz[b]) / max(stored, 1)
            if any(w <= max_w and zeros <= max_z for max_w, max_z in rules):
                actual += nnz[b]
                continue
        merged.append(c0)
        first, actual = c0, nnz[b]
    return np.asarray(merged, dtype=np.int64)


def dense_blocks(lower, supernodes):
    """The dense blocks of ``L`` (see ``SupernodalFactor.values``).

    Parameters
    ----------
    lower : (m, m) CSC, strictly lower part of L, sorted indices
    supernodes : Supernodes of ``lower``

    Returns
    -------
    (supernodes.block_start[-1],) float64
    """
    sn = supernodes
    width, height = sn.width, sn.height
    values = np.zeros(sn.block_start[-1], dtype=np.float64)
    m = lower.shape[0]
    supernode_of_column = np.repeat(np.arange(sn.count), width)
    # block row of every factor row within the supernode of each column: the
    # rows of a block are increasing, so a search in the block's rows finds it
    cols = np.repeat(np.arange(m), np.diff(lower.indptr))
    k = supernode_of_column[cols]
    block_rows = sn.rows
    # global search: rows of each block are sorted; offset them by a key per block
    key = np.repeat(np.arange(sn.count, dtype=np.int64), height) * (m + 1) + block_rows
    r = np.searchsorted(key, k * (m + 1) + lower.indices) - sn.row_start[k]
    if not np.array_equal(block_rows[np.minimum(sn.row_start[k] + r, block_rows.size - 1)], lower.indices):
        raise ValueError("a column of lower has a row outside its supernode's pattern")
    c = cols - sn.start[k]
    values[sn.block_start[k] + r * width[k] + c] = lower.data
    diag_k = supernode_of_column
    c = np.arange(m) - sn.start[diag_k]
    values[sn.block_start[diag_k] + c * width[diag_k] + c] = 1.0
    return values
