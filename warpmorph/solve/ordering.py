"""Elimination orders, and the choice among them by measured fill.

``choose_factor`` factors ``H`` once in the order that fills least among
SuperLU's minimum degree (after reverse Cuthill-McKee), METIS's nested
dissection (when the optional ``pymetis`` is installed) and, for the GPU, the
geometric nested dissection below (the shallowest tree). The fill of each
candidate is counted symbolically (``kernels/symbolic.py``: the elimination
tree and the column counts of ``L``, no numbers), so only the chosen order is
factorised (minimum degree's order comes from SuperLU's incomplete
factorisation with every entry dropped: the same order, almost no work).

Geometric nested dissection: an elimination order with a shallow, wide
elimination tree, for the level-scheduled (GPU) substitution.

Unknowns are split in two by the median of their positions along the
longest extent; the unknowns of one half that touch the other form the
separator, ordered last; each half is ordered the same way, recursively.
Rows of the two halves never depend on each other, so a pass over the
factor runs them side by side. Minimum degree (SuperLU's MMD) fills about as
little but makes a much deeper tree (bench/NOTES.md has both, measured).
"""

import importlib.util
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import reverse_cuthill_mckee

from .factor import LDLFactor, symbolic_factor
from .supernodes import elimination_tree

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


#: An order replaces minimum degree only when it fills at least this much less
#: (its factorisation then costs a second one at set-up).
MIN_GAIN = 0.03
#: Below this many unknowns the CPU takes minimum degree without counting the
#: other candidates: their fill hardly matters there, and counting them cost
#: 2.2 ms of an 8 ms set-up on an 80-face icosphere (measured).
COMPARE_FROM = 2000


@dataclass(frozen=True)
class OrderFill:
    """The symbolic factor of one order.

    Attributes
    ----------
    name : str
    nnz : int, nonzeros of L below the diagonal
    height : int, rows on the longest path of the elimination tree (the
        critical path of a level-scheduled substitution)
    """

    name: str
    nnz: int
    height: int


def symbolic_fill(matrix, order, name=""):
    """Nonzeros of ``L`` and height of the elimination tree of ``matrix`` in ``order``.

    Parameters
    ----------
    matrix : (m, m) scipy sparse, symmetric pattern
    order : (m,) int permutation, unknown ``order[k]`` eliminated k-th
    name : str, for the result

    Returns
    -------
    OrderFill
    """
    order = np.asarray(order, dtype=np.int64)
    permuted = sp.csr_matrix(sp.csr_matrix(matrix)[order][:, order])
    lower = sp.tril(permuted, k=-1, format="csr")
    lower.sort_indices()
    parent, count, _ = symbolic_factor(lower)
    return OrderFill(name, int(count.astype(np.int64).sum()), _tree_height(parent))


def _tree_height(parent):
    """Nodes on the longest leaf-to-root path of a forest (parents after children)."""
    depth = np.ones(parent.size, dtype=np.int64)
    depth_list, parent_list = depth.tolist(), parent.tolist()
    for k, p in enumerate(parent_list):
        if p >= 0 and depth_list[k] + 1 > depth_list[p]:
            depth_list[p] = depth_list[k] + 1
    return max(depth_list, default=0)


def mmd_order(matrix):
    """SuperLU's minimum-degree order on ``H + H^T`` after reverse
    Cuthill-McKee (``LDLFactor``'s default order), without factorising:
    SuperLU's incomplete factorisation computes the same column order first
    and, dropping every entry, then costs almost nothing (0.07 s against
    0.34 s for the 29k-vertex face scan, measured).

    Returns
    -------
    (m,) int64 permutation, unknown ``order[k]`` eliminated k-th, or None
    where the incomplete factorisation fails (then factorise to learn it)
    """
    matrix = sp.csr_matrix(matrix)
    pre_order = reverse_cuthill_mckee(matrix, symmetric_mode=True)
    try:
        ilu = spla.spilu(sp.csc_matrix(matrix[pre_order][:, pre_order]), permc_spec="MMD_AT_PLUS_A",
                         diag_pivot_thresh=0.0, drop_tol=1e300, fill_factor=1, options={"SymmetricMode": True})
    except RuntimeError:
        return None
    order = np.empty(matrix.shape[0], dtype=np.int64)
    order[ilu.perm_c] = pre_order
    return order


def metis_order(matrix):
    """METIS's nested dissection of ``matrix``'s graph (``pymetis``), or None
    when pymetis is not installed.

    Returns
    -------
    (m,) int64 permutation, unknown ``order[k]`` eliminated k-th, or None
    """
    if importlib.util.find_spec("pymetis") is None:
        return None
    import pymetis

    graph = sp.csr_matrix(matrix, copy=True)
    graph.setdiag(0)
    graph.eliminate_zeros()
    perm, _ = pymetis.nested_dissection(
        adjacency=pymetis.CSRAdjacency(graph.indptr.astype(np.int32), graph.indices.astype(np.int32)))
    return np.asarray(perm, dtype=np.int64)


def choose_factor(matrix, points=None, prefer_shallow=False, compare_from=COMPARE_FROM):
    """``L D L^T`` of ``matrix`` in the candidate order that fills least.

    Parameters
    ----------
    matrix : (m, m) scipy sparse, symmetric positive definite
    points : (m, 3) float or None, a position per unknown (for the geometric
        nested dissection; None: not a candidate)
    prefer_shallow : bool, for a level-scheduled (GPU) solve: among orders
        within 1.5x the least fill, take the one with the lowest tree
    compare_from : int, systems of fewer unknowns take minimum degree
        unless ``prefer_shallow`` (``fills`` then holds only its entry)

    Returns
    -------
    factor : LDLFactor
    name : str, "mmd", "metis" or "nd"
    fills : list of OrderFill, every candidate measured
    """
    if matrix.shape[0] < compare_from and not prefer_shallow:
        factor = LDLFactor(matrix)
        return factor, "mmd", [OrderFill("mmd", factor.nnz, _tree_height(elimination_tree(factor.lower)))]
    mmd = mmd_order(matrix)
    factor = None
    if mmd is None:  # learn minimum degree's order by factorising in it
        factor = LDLFactor(matrix)
        mmd = np.argsort(factor.position)
    fills = [symbolic_fill(matrix, mmd, "mmd")]
    orders = {"mmd": mmd}
    metis = metis_order(matrix)
    if metis is not None:
        orders["metis"] = metis
        fills.append(symbolic_fill(matrix, metis, "metis"))
    if points is not None and prefer_shallow:
        orders["nd"] = nested_dissection(matrix, points)
        fills.append(symbolic_fill(matrix, orders["nd"], "nd"))
    least = min(f.nnz for f in fills)
    if prefer_shallow:
        best = min((f for f in fills if f.nnz <= 1.5 * least), key=lambda f: (f.height, f.nnz))
    else:
        best = min(fills, key=lambda f: f.nnz)
        if best.name != "mmd" and best.nnz > (1.0 - MIN_GAIN) * fills[0].nnz:
            best = fills[0]
    if factor is None or best.name != "mmd":
        factor = LDLFactor(matrix, pre_order=orders[best.name])
    return factor, best.name, fills
