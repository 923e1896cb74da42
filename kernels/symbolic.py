"""Symbolic Cholesky: the elimination tree, the nonzeros of ``L`` and its
pattern for a given order, without the numbers (to compare orders by their
fill, and to close a factor's pattern).

Liu's algorithm for the tree (ancestors with path compression), then each
row's pattern as the subtree of the tree that its nonzeros reach
(``cs_ereach`` of CSparse): O(nnz(L)) steps. Native C++ over flat arrays, one
thread on the CPU; the body is empty when compiled for CUDA.
"""

import warp as wp

_SYMBOLIC = r"""
#if !defined(__CUDA_ARCH__)
    const int m = indptr.shape[0] - 1;
    const int* __restrict__ ap = indptr.data;
    const int* __restrict__ ai = indices.data;
    int* __restrict__ parent = parent_out.data;
    int* __restrict__ count = count_out.data;
    int* __restrict__ row_count = row_count_out.data;
    int* __restrict__ ancestor = work.data;
    int* __restrict__ mark = work.data + m;
    for (int i = 0; i < m; ++i) { parent[i] = -1; ancestor[i] = -1; mark[i] = -1; count[i] = 0; }
    for (int i = 0; i < m; ++i) {
        for (int p = ap[i]; p < ap[i + 1]; ++p) {
            for (int j = ai[p]; j != -1 && j < i; ) {
                const int next = ancestor[j];
                ancestor[j] = i;
                if (next == -1) { parent[j] = i; break; }
                j = next;
            }
        }
    }
    for (int i = 0; i < m; ++i) {
        mark[i] = i;
        int in_row = 0;
        for (int p = ap[i]; p < ap[i + 1]; ++p) {
            for (int j = ai[p]; j < i && mark[j] != i; j = parent[j]) {
                mark[j] = i;
                count[j] += 1;
                in_row += 1;
            }
        }
        row_count[i] = in_row;
    }
#endif
"""

# The same walk again, writing each row's pattern (unsorted) at its offset.
_PATTERN = r"""
#if !defined(__CUDA_ARCH__)
    const int m = indptr.shape[0] - 1;
    const int* __restrict__ ap = indptr.data;
    const int* __restrict__ ai = indices.data;
    const int* __restrict__ parent = parent_in.data;
    const int* __restrict__ rp = row_start.data;
    int* __restrict__ out = cols_out.data;
    int* __restrict__ mark = work.data;
    for (int i = 0; i < m; ++i) mark[i] = -1;
    for (int i = 0; i < m; ++i) {
        mark[i] = i;
        int q = rp[i];
        for (int p = ap[i]; p < ap[i + 1]; ++p) {
            for (int j = ai[p]; j < i && mark[j] != i; j = parent[j]) {
                mark[j] = i;
                out[q++] = j;
            }
        }
    }
#endif
"""


@wp.func_native(_SYMBOLIC)
def _symbolic(
    indptr: wp.array(dtype=wp.int32),
    indices: wp.array(dtype=wp.int32),
    work: wp.array(dtype=wp.int32),
    parent_out: wp.array(dtype=wp.int32),
    count_out: wp.array(dtype=wp.int32),
    row_count_out: wp.array(dtype=wp.int32),
): ...


@wp.kernel(enable_backward=False)
def symbolic_cholesky_kernel(
    # inputs: the pattern of the matrix's strictly lower part by rows (CSR), in the order to test
    indptr: wp.array(dtype=wp.int32),  # (m + 1,)
    indices: wp.array(dtype=wp.int32),  # (nnz,) columns < row
    work: wp.array(dtype=wp.int32),  # (2 m,) scratch
    # outputs
    parent_out: wp.array(dtype=wp.int32),  # (m,) elimination tree, -1: a root
    count_out: wp.array(dtype=wp.int32),  # (m,) nonzeros of each column of L below the diagonal
    row_count_out: wp.array(dtype=wp.int32),  # (m,) nonzeros of each row of L left of the diagonal
):
    """Launched with dim 1 on the CPU."""
    _symbolic(indptr, indices, work, parent_out, count_out, row_count_out)


@wp.func_native(_PATTERN)
def _pattern(
    indptr: wp.array(dtype=wp.int32),
    indices: wp.array(dtype=wp.int32),
    parent_in: wp.array(dtype=wp.int32),
    row_start: wp.array(dtype=wp.int32),
    work: wp.array(dtype=wp.int32),
    cols_out: wp.array(dtype=wp.int32),
): ...


@wp.kernel(enable_backward=False)
def symbolic_pattern_kernel(
    # inputs: as symbolic_cholesky_kernel's, and its tree
    indptr: wp.array(dtype=wp.int32),  # (m + 1,)
    indices: wp.array(dtype=wp.int32),  # (nnz,)
    parent_in: wp.array(dtype=wp.int32),  # (m,)
    row_start: wp.array(dtype=wp.int32),  # (m + 1,) where each row of L starts (its row counts summed)
    work: wp.array(dtype=wp.int32),  # (m,) scratch
    # outputs
    cols_out: wp.array(dtype=wp.int32),  # (row_start[m],) the columns of each row of L, unsorted
):
    """The pattern of L by rows. Launched with dim 1 on the CPU."""
    _pattern(indptr, indices, parent_in, row_start, work, cols_out)
