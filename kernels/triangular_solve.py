"""Forward and backward substitution with an ``L D L^T`` factor, three
right-hand-side columns (x, y, z) per frame.

``L`` is unit lower triangular; its strictly lower part is given twice, by
rows (CSR: the forward pass ``L y = b`` gathers ``y_i = b_i - sum_j L_ij y_j``)
and by columns (CSC: the backward pass ``L^T x = D^-1 y`` gathers
``x_j = y_j / d_j - sum_i L_ij x_i``), so both passes stream their entries in
order and accumulate in registers.

Two schedules:

- *sequential* (``ldl_sequential_kernel``): one thread walks the whole
  factor, the fastest order on a CPU core.
- *by chains of the elimination tree* (``ldl_chains_kernel``): the tree is
  cut into chains (paths whose nodes have one child each: a separator of the
  nested-dissection order is one chain); chains of one level of the
  contracted tree are independent, one launch runs them all, a block per
  chain. The GPU path; it runs unchanged on the CPU backend (block width 1).

Right-hand sides are laid out ``(m, k)``: the frames of one unknown sit side
by side.
"""

import warp as wp


# The sequential passes are written as native C++ inside the Warp kernels:
# Warp's generated array access wraps negative indices and multiplies by
# runtime strides on every load, which made the same loops 2.7x slower
# (46.5 ms against 13.9 ms on the 99k-vertex bar, bench/NOTES.md).
_SEQUENTIAL_SOLVE = r"""
    const int m = diag_inv.shape[0];
    const int w = width;
    const int* __restrict__ rp = rowptr.data;
    const int* __restrict__ ci = cols.data;
    const double* __restrict__ rv = row_vals.data;
    const int* __restrict__ cp = colptr.data;
    const int* __restrict__ ri = rows.data;
    const double* __restrict__ cv = col_vals.data;
    const double* __restrict__ dinv = diag_inv.data;
    double* __restrict__ x = b.data;
    int p = 0;
    if (w == 3) {
        for (int i = 0; i < m; ++i) {
            double a0 = x[3 * i], a1 = x[3 * i + 1], a2 = x[3 * i + 2];
            for (const int end = rp[i + 1]; p < end; ++p) {
                const double* s = x + 3 * ci[p];
                const double v = rv[p];
                a0 -= v * s[0]; a1 -= v * s[1]; a2 -= v * s[2];
            }
            x[3 * i] = a0; x[3 * i + 1] = a1; x[3 * i + 2] = a2;
        }
        p = cp[m] - 1;
        for (int j = m - 1; j >= 0; --j) {
            const double d = dinv[j];
            double a0 = x[3 * j] * d, a1 = x[3 * j + 1] * d, a2 = x[3 * j + 2] * d;
            for (const int start = cp[j]; p >= start; --p) {
                const double* s = x + 3 * ri[p];
                const double v = cv[p];
                a0 -= v * s[0]; a1 -= v * s[1]; a2 -= v * s[2];
            }
            x[3 * j] = a0; x[3 * j + 1] = a1; x[3 * j + 2] = a2;
        }
    } else {
        for (int i = 0; i < m; ++i) {
            double* out = x + (long long)i * w;
            for (const int end = rp[i + 1]; p < end; ++p) {
                const double* s = x + (long long)ci[p] * w;
                const double v = rv[p];
                for (int c = 0; c < w; ++c) out[c] -= v * s[c];
            }
        }
        p = cp[m] - 1;
        for (int j = m - 1; j >= 0; --j) {
            double* out = x + (long long)j * w;
            const double d = dinv[j];
            for (int c = 0; c < w; ++c) out[c] *= d;
            for (const int start = cp[j]; p >= start; --p) {
                const double* s = x + (long long)ri[p] * w;
                const double v = cv[p];
                for (int c = 0; c < w; ++c) out[c] -= v * s[c];
            }
        }
    }
"""


@wp.func_native(_SEQUENTIAL_SOLVE)
def _ldl_sequential(
    rowptr: wp.array(dtype=wp.int32),
    cols: wp.array(dtype=wp.int32),
    row_vals: wp.array(dtype=wp.float64),
    colptr: wp.array(dtype=wp.int32),
    rows: wp.array(dtype=wp.int32),
    col_vals: wp.array(dtype=wp.float64),
    diag_inv: wp.array(dtype=wp.float64),
    width: int,
    b: wp.array(dtype=wp.float64),
): ...


@wp.kernel(enable_backward=False)
def ldl_sequential_kernel(
    # inputs: strictly lower part of L by rows (CSR) and by columns (CSC), 1 / D
    rowptr: wp.array(dtype=wp.int32),  # (m + 1,)
    cols: wp.array(dtype=wp.int32),  # (nnz,)
    row_vals: wp.array(dtype=wp.float64),  # (nnz,)
    colptr: wp.array(dtype=wp.int32),  # (m + 1,)
    rows: wp.array(dtype=wp.int32),  # (nnz,)
    col_vals: wp.array(dtype=wp.float64),  # (nnz,)
    diag_inv: wp.array(dtype=wp.float64),  # (m,)
    width: int,  # 3 k: columns of the right-hand side (k frames)
    # in: right-hand sides (column c of row i at i * width + c), contiguous; out: solutions
    b: wp.array(dtype=wp.float64),  # (m * width,)
):
    """Both passes for k frames, each entry of L read once and applied to all
    3 k columns; one thread (launched with dim 1, on the CPU)."""
    _ldl_sequential(rowptr, cols, row_vals, colptr, rows, col_vals, diag_inv, width, b)


@wp.kernel(enable_backward=False)
def ldl_chains_kernel(
    # inputs
    indptr: wp.array(dtype=wp.int32),  # (m + 1,) CSR (forward) or CSC (backward) of L's strict part
    indices: wp.array(dtype=wp.int32),  # (nnz,)
    vals: wp.array(dtype=wp.float64),  # (nnz,)
    scale: wp.array(dtype=wp.float64),  # (m,) 1 / D (backward) or unused (forward)
    use_scale: int,  # 1: backward pass, x_r = b_r / d_r - sum; 0: forward, x_r = b_r - sum
    chain_rows: wp.array(dtype=wp.int32),  # (m,) the rows of every chain, each chain in its pass's order
    chain_start: wp.array(dtype=wp.int32),  # (c + 1,) where each chain's rows start in chain_rows
    first_chain: int,  # this launch runs chains first_chain, first_chain + 1, ...
    # in: right-hand sides; out: the launch's rows solved
    x: wp.array2d(dtype=wp.vec3d),  # (m, k)
):
    """One block per (chain, frame) walks the chain's rows in order.

    A chain is a path of the elimination tree: each of its rows needs only
    the rows before it in the chain and rows of chains finished by earlier
    launches. The block's threads split each row's entries and sum them with a
    tile reduction. Every thread writes the row's result itself, so later
    rows of the chain read values that the reading thread wrote: no barrier
    is needed beyond the one inside the reduction. Launched tiled over
    (chains, k).
    """
    block, frame, lane = wp.tid()
    step = wp.block_dim()
    c = first_chain + block
    q = chain_start[c]
    last = chain_start[c + 1]
    while q < last:
        r = chain_rows[q]
        own = x[r, frame]  # read before the reduction's barrier, written after it
        acc = wp.vec3d()
        p = indptr[r] + lane
        end = indptr[r + 1]
        while p < end:
            acc = acc + vals[p] * x[indices[p], frame]
            p += step
        total = wp.tile_sum(wp.tile(acc, preserve_type=True))[0]
        if use_scale == 1:
            own = own * scale[r]
        x[r, frame] = own - total
        q += 1
