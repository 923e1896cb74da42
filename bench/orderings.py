"""Minimum degree against nested dissection, for the level-scheduled solve.

    python bench/orderings.py

For the horse and the 198k-face bent bar: nonzeros of L, launches a pass
(levels of the contracted elimination tree), chains, the longest chain and
the height of the elimination tree in rows (the solve's critical path).
"""

import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

import meshes  # noqa: E402
from gpu import capture_free_block  # noqa: E402

import warpmorph as wm  # noqa: E402
from warpmorph.solve import ordering  # noqa: E402
from warpmorph.solve.factor import LDLFactor  # noqa: E402
from warpmorph.solve.levels import elimination_chains  # noqa: E402


def tree_height(lower):
    """Rows on the longest leaf-to-root path of the elimination tree."""
    m = lower.shape[0]
    has_parent = np.diff(lower.indptr) > 0
    parent = np.full(m, -1)
    parent[has_parent] = lower.indices[lower.indptr[:-1][has_parent]]
    height = np.ones(m, dtype=np.int64)
    for j in range(m):  # children come before their parent
        p = parent[j]
        if p >= 0 and height[j] + 1 > height[p]:
            height[p] = height[j] + 1
    return int(height.max(initial=0))


def main():
    seen = capture_free_block()
    print("| mesh | order | nnz(L) | launches a pass | chains | longest chain | tree height (rows) |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for name, V, T, F in (meshes.horse(), meshes.bent_bar(200_000)):
        wm.ARAPMorph(V, T, F, device="cpu")
        matrix = seen["matrix"]
        for label, pre_order in (("MMD", None), ("nested dissection", ordering.nested_dissection(matrix, seen["points"]))):
            factor = LDLFactor(matrix, pre_order=pre_order)
            chain_of, level = elimination_chains(factor.lower)
            print(f"| {name} | {label} | {factor.nnz / 1e6:.3f}M | {level.max() + 1} | {level.size} | "
                  f"{np.bincount(chain_of).max()} | {tree_height(factor.lower)} |", flush=True)


if __name__ == "__main__":
    main()
