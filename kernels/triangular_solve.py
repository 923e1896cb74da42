"""Forward and backward substitution with an ``L D L^T`` factor (CSC), for
any number of frames at once, three right-hand-side columns (x, y, z) each.

The substitution is sequential by nature: one thread walks the whole factor
once and updates every frame's columns as it goes, so ``k`` frames read the
factor once, not ``k`` times. Right-hand sides are laid out ``(m, k)``: the
frames of one unknown sit side by side in memory.
"""

import warp as wp


@wp.kernel(enable_backward=False)
def ldl_solve_one_kernel(
    # inputs: strictly lower part of the unit lower triangular L (CSC), D^-1
    colptr: wp.array(dtype=wp.int32),  # (m + 1,)
    rows: wp.array(dtype=wp.int32),  # (nnz,)
    vals: wp.array(dtype=wp.float64),  # (nnz,)
    diag_inv: wp.array(dtype=wp.float64),  # (m,)
    # in: right-hand side in the factor's order; out: solution
    rhs: wp.array2d(dtype=wp.vec3d),  # (m, 1)
):
    """One frame: the same as ``ldl_solve_kernel`` with k = 1, without the frame loop."""
    m = diag_inv.shape[0]
    for j in range(m):
        y = rhs[j, 0]
        for p in range(colptr[j], colptr[j + 1]):
            i = rows[p]
            rhs[i, 0] = rhs[i, 0] - vals[p] * y
    for jj in range(m):
        j = m - 1 - jj
        acc = rhs[j, 0] * diag_inv[j]
        for p in range(colptr[j], colptr[j + 1]):
            acc = acc - vals[p] * rhs[rows[p], 0]
        rhs[j, 0] = acc


@wp.kernel(enable_backward=False)
def ldl_solve_kernel(
    # inputs: strictly lower part of the unit lower triangular L (CSC), D^-1
    colptr: wp.array(dtype=wp.int32),  # (m + 1,)
    rows: wp.array(dtype=wp.int32),  # (nnz,)
    vals: wp.array(dtype=wp.float64),  # (nnz,)
    diag_inv: wp.array(dtype=wp.float64),  # (m,)
    # in: right-hand sides in the factor's order; out: solutions
    rhs: wp.array2d(dtype=wp.vec3d),  # (m, k)
):
    m = diag_inv.shape[0]
    k = rhs.shape[1]
    # forward, L y = b: column j of L pushes y_j into the rows below it
    for j in range(m):
        for p in range(colptr[j], colptr[j + 1]):
            i = rows[p]
            v = vals[p]
            for f in range(k):
                rhs[i, f] = rhs[i, f] - v * rhs[j, f]
    # backward, L^T x = D^-1 y: row j of L^T is column j of L
    for jj in range(m):
        j = m - 1 - jj
        d = diag_inv[j]
        for f in range(k):
            rhs[j, f] = rhs[j, f] * d
        for p in range(colptr[j], colptr[j + 1]):
            i = rows[p]
            v = vals[p]
            for f in range(k):
                rhs[j, f] = rhs[j, f] - v * rhs[i, f]
