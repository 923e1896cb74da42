"""Supernodes of the LDL^T factor: blocks that reproduce L exactly, nested patterns, the tree."""

import numpy as np
import pytest
import scipy.sparse as sp

from warpmorph import shapes
from warpmorph.solve import supernodes as S
from warpmorph.solve.factor import LDLFactor


def mesh_matrix(subdivisions=2):
    """A graph Laplacian of an icosphere plus a diagonal shift: SPD, mesh sparsity."""
    V, F = shapes.icosphere(subdivisions)
    n = V.shape[0]
    edges = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    A = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n)).tocsr()
    A = ((A + A.T) > 0).astype(np.float64)
    rng = np.random.default_rng(3)
    return sp.csr_matrix(sp.diags(np.asarray(A.sum(axis=1)).ravel() + 0.1 + rng.random(n)) - A)


def blocks_as_matrix(factor):
    """L (unit diagonal, dense) rebuilt from the dense blocks alone."""
    sn = factor.supernodes
    L = np.zeros((factor.size, factor.size))
    for k in range(sn.count):
        w, h = sn.width[k], sn.height[k]
        block = factor.values[sn.block_start[k]:sn.block_start[k + 1]].reshape(h, w)
        rows = sn.rows[sn.row_start[k]:sn.row_start[k + 1]]
        L[np.ix_(rows, np.arange(sn.start[k], sn.start[k + 1]))] = block
    return L


@pytest.mark.parametrize("relax", [None, S.RELAX])
def test_blocks_reproduce_the_factor_of_the_matrix(relax):
    H = mesh_matrix()
    factor = S.supernodal_factor(LDLFactor(H), relax=relax)
    L = blocks_as_matrix(factor)
    # the blocks are the postordered L exactly, unit diagonal, nothing above it
    assert np.array_equal(L, factor.lower.toarray() + np.eye(factor.size))
    # and still factor H in the new row order: H[i, j] = (L D L^T)[pos i, pos j]
    P = sp.csr_matrix((np.ones(factor.size), (factor.position, np.arange(factor.size))))
    assert np.abs(L @ np.diag(factor.diag) @ L.T - (P @ H @ P.T).toarray()).max() < 1e-12 * abs(H).max()
    assert factor.nnz == LDLFactor(H).nnz
    sn = factor.supernodes
    stored = int((sn.width * (sn.width - 1) // 2 + sn.width * (sn.height - sn.width)).sum())
    assert stored - factor.nnz == sn.explicit_zeros
    if relax is None:
        assert sn.explicit_zeros == 0
    else:
        assert sn.count < S.supernodal_factor(LDLFactor(H), relax=None).supernodes.count


def test_supernodes_are_tree_paths_with_one_pattern():
    factor = S.supernodal_factor(LDLFactor(mesh_matrix()))
    sn = factor.supernodes
    parent = S.elimination_tree(factor.lower)
    L = factor.lower
    for k in range(sn.count):
        c0, c1 = sn.start[k], sn.start[k + 1]
        assert np.all(parent[c0:c1 - 1] == np.arange(c0 + 1, c1))
        rows = sn.rows[sn.row_start[k]:sn.row_start[k + 1]]
        assert np.array_equal(rows[:c1 - c0], np.arange(c0, c1))
        assert np.all(np.diff(rows) > 0)
        for c in range(c0, c1):  # every column's rows lie in the block's pattern
            assert set(L.indices[L.indptr[c]:L.indptr[c + 1]].tolist()) <= set(rows.tolist())
        if sn.parent[k] >= 0:
            p = sn.parent[k]
            assert p > k and sn.start[p] <= rows[c1 - c0] < sn.start[p + 1]
            assert sn.level[p] > sn.level[k]
        else:
            assert rows.size == c1 - c0
    order, level_start = sn.level_schedule()
    assert np.array_equal(np.sort(order), np.arange(sn.count))
    assert np.all(np.diff(sn.level[order]) >= 0) and level_start[-1] == sn.count


def test_postorder_keeps_subtrees_contiguous():
    lower = LDLFactor(mesh_matrix()).lower
    parent = S.elimination_tree(lower)
    order = S.postorder(parent, np.diff(lower.indptr))
    assert np.array_equal(np.sort(order), np.arange(parent.size))
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    new_parent = np.where(parent[order] >= 0, rank[np.maximum(parent[order], 0)], -1)
    size = np.ones(parent.size, dtype=np.int64)
    for node in range(parent.size):  # children before parents: subtree sizes in one sweep
        if new_parent[node] >= 0:
            assert new_parent[node] > node
            size[new_parent[node]] += size[node]
    # node v's subtree is exactly the size[v] nodes ending at v
    for v in range(parent.size):
        top = np.arange(v - size[v] + 1, v + 1)
        u = top.copy()
        for _ in range(parent.size):  # walk up until every node has reached v or a root
            done = (u == v) | (u < 0)
            if done.all():
                break
            u = np.where(done, u, new_parent[np.maximum(u, 0)])
        assert np.all(u == v)


def test_a_path_relaxes_into_blocks_of_the_allowed_width():
    # tridiagonal: L has one entry below the diagonal per column, each column's parent the next
    m = 10
    H = sp.diags([np.full(m - 1, -1.0), np.full(m, 3.0), np.full(m - 1, -1.0)], [-1, 0, 1])
    lower = sp.csc_matrix(sp.diags(np.full(m - 1, -0.4), -1))
    fundamental = S.find_supernodes(lower, relax=None)
    # only the last two columns share a pattern (the first one's pattern is the next column)
    assert fundamental.count == m - 1 and fundamental.explicit_zeros == 0
    relaxed = S.find_supernodes(lower, relax=((4, 1.0),))
    assert np.array_equal(relaxed.start, [0, 4, 8, 10])
    # a 4-wide block of a path stores 6 + 4 entries, 4 of them nonzero (the last one's column
    # has one below the block); the 2-wide last block stores 1, all nonzero
    assert relaxed.explicit_zeros == 2 * (10 - 4)
    assert np.array_equal(relaxed.level, [0, 1, 2]) and np.array_equal(relaxed.parent, [1, 2, -1])
    factor = S.supernodal_factor(LDLFactor(H), relax=((4, 1.0),))
    assert np.array_equal(blocks_as_matrix(factor), factor.lower.toarray() + np.eye(m))


def test_an_order_that_is_not_topological_is_refused():
    lower = sp.csc_matrix(sp.diags(np.full(4, 0.5), -1))
    with pytest.raises(ValueError, match="topological"):
        S.permute_lower(lower, np.array([4, 3, 2, 1, 0]))


def test_an_exact_cancellation_keeps_its_place_in_the_factor():
    # l_21 = (h_21 - l_10 d_0 l_20) / d_1 = (1 - 1) / 1 = 0: SuperLU drops it, the structure has it
    H = sp.csc_matrix(np.array([[1.0, 1.0, 1.0], [1.0, 2.0, 1.0], [1.0, 1.0, 3.0]]))
    factor = LDLFactor(H, pre_order=np.arange(3))
    lower = factor.lower.toarray()
    assert np.array_equal(lower, [[0, 0, 0], [1, 0, 0], [1, 0, 0]])
    assert factor.lower.nnz == 3  # the zero at (2, 1) is stored
    assert np.array_equal(S.elimination_tree(factor.lower), [1, 2, -1])
    sf = S.supernodal_factor(factor, relax=None)
    assert sf.supernodes.count == 1 and sf.supernodes.explicit_zeros == 0  # the zero is L's own
    assert np.array_equal(sf.values.reshape(3, 3), [[1, 0, 0], [1, 1, 0], [1, 0, 1]])
