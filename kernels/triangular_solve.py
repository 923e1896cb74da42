"""Forward and backward substitution over sparse LU factors (CSC), three
right-hand-side columns (x, y, z) per frame.

One thread walks one frame's whole solve: the substitution is sequential by
nature. The diagonals are stored apart, inverted.
"""

import warp as wp


@wp.kernel(enable_backward=False)
def lu_solve_kernel(
    # inputs
    lower_colptr: wp.array(dtype=wp.int32),  # (m + 1,) strictly lower part of L
    lower_rows: wp.array(dtype=wp.int32),
    lower_vals: wp.array(dtype=wp.float64),
    lower_diag_inv: wp.array(dtype=wp.float64),  # (m,)
    upper_colptr: wp.array(dtype=wp.int32),  # (m + 1,) strictly upper part of U
    upper_rows: wp.array(dtype=wp.int32),
    upper_vals: wp.array(dtype=wp.float64),
    upper_diag_inv: wp.array(dtype=wp.float64),  # (m,)
    # in: right-hand sides (already row-permuted); out: solutions (column-permuted)
    rhs: wp.array2d(dtype=wp.vec3d),  # (k, m)
):
    frame = wp.tid()
    m = lower_diag_inv.shape[0]
    for j in range(m):
        y = rhs[frame, j] * lower_diag_inv[j]
        rhs[frame, j] = y
        for p in range(lower_colptr[j], lower_colptr[j + 1]):
            i = lower_rows[p]
            rhs[frame, i] = rhs[frame, i] - lower_vals[p] * y
    for jj in range(m):
        j = m - 1 - jj
        x = rhs[frame, j] * upper_diag_inv[j]
        rhs[frame, j] = x
        for p in range(upper_colptr[j], upper_colptr[j + 1]):
            i = upper_rows[p]
            rhs[frame, i] = rhs[frame, i] - upper_vals[p] * x
