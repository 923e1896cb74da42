"""Geometric nested dissection: an elimination order with a shallow, wide
elimination tree, for the level-scheduled (GPU) substitution.

Unknowns are split in two by the median of their positions along the
longest extent; the unknowns of one half that touch the other form the
separator, ordered last; each half is ordered the same way, recursively.
Rows of the two halves never depend on each other, so a pass over the
factor runs them side by side. Minimum degree (SuperLU's MMD) fills about as
little but makes a much deeper tree (bench/NOTES.md has both, measured).
"""

import numpy as np
import scipy.sparse as sp

#: Parts of at most this many unknowns are not split further.
LEAF_SIZE = 64


def nested_dissection(matrix, points, leaf_size=LEAF_SIZE):
    """An elimination order of ``matrix``'s unknowns.

    Parameters
    ----------
    matrix : (m, m) scipy sparse, symmetric sparsity pattern (the coupling graph)
    points : (m, 3) float, a position for each unknown
    leaf_size : int

    Returns
    -------
    (m,) int64 permutation: unknown ``order[k]`` is eliminated k-th
    """
    if leaf_size < 1:
        raise ValueError(f"leaf_size must be at least 1, got {leaf_size}")
    graph = sp.csr_matrix(matrix)
    m = graph.shape[0]
    points = np.asarray(points, dtype=np.float64)
    part = np.zeros(m, dtype=np.int64)  # which open part each unknown is in
    # every unknown gets a sort key; a part owns a key interval [lo, hi) and
    # gives its left half the first third, its right half the second and its
    # separator the last, so separators come after the halves they separate
    order_key = np.zeros(m, dtype=np.float64)
    stack = [(np.arange(m), 0.0, 1.0)]
    while stack:
        members, lo, hi = stack.pop()
        if members.size <= leaf_size:
            order_key[members] = lo + (hi - lo) * np.arange(members.size) / max(members.size, 1)
            continue
        coords = points[members]
        axis = int(np.argmax(coords.max(axis=0) - coords.min(axis=0)))
        rank = np.argsort(coords[:, axis], kind="stable")
        left = np.zeros(members.size, dtype=bool)
        left[rank[: members.size // 2]] = True
        part[members] = np.where(left, 1, 2)
        left_members = members[left]
        # separator: unknowns of the left half with a neighbour in the right half
        rows = graph[left_members]
        touches = np.zeros(left_members.size, dtype=bool)
        owner = np.repeat(np.arange(left_members.size), np.diff(rows.indptr))
        crossing = part[rows.indices] == 2
        touches[owner[crossing]] = True
        separator = left_members[touches]
        inner_left = left_members[~touches]
        right_members = members[~left]
        part[members] = 0
        third = (hi - lo) / 3.0
        # keys: left half, right half, then the separator
        stack.append((inner_left, lo, lo + third))
        stack.append((right_members, lo + third, lo + 2 * third))
        order_key[separator] = lo + 2 * third + third * np.arange(separator.size) / max(separator.size, 1)
    return np.argsort(order_key, kind="stable")
