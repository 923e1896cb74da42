"""Sparse matrix-vector kernels for the iterative (GPU-resident) solve."""

import warp as wp


@wp.kernel(enable_backward=False)
def csr_matvec_kernel(
    # inputs
    rowptr: wp.array(dtype=wp.int32),  # (m + 1,)
    cols: wp.array(dtype=wp.int32),  # (nnz,)
    vals: wp.array(dtype=wp.float64),  # (nnz,)
    x: wp.array(dtype=wp.vec3d),  # (m,)
    y: wp.array(dtype=wp.vec3d),  # (m,)
    alpha: wp.float64,
    beta: wp.float64,
    # outputs
    z_out: wp.array(dtype=wp.vec3d),  # (m,) alpha H x + beta y
):
    i = wp.tid()
    acc = wp.vec3d()
    for p in range(rowptr[i], rowptr[i + 1]):
        acc += vals[p] * x[cols[p]]
    z_out[i] = alpha * acc + beta * y[i]


@wp.kernel(enable_backward=False)
def diagonal_scale_kernel(
    # inputs
    diag_inv: wp.array(dtype=wp.float64),  # (m,)
    x: wp.array(dtype=wp.vec3d),  # (m,)
    y: wp.array(dtype=wp.vec3d),  # (m,)
    alpha: wp.float64,
    beta: wp.float64,
    # outputs
    z_out: wp.array(dtype=wp.vec3d),  # (m,) alpha D^-1 x + beta y
):
    i = wp.tid()
    z_out[i] = alpha * diag_inv[i] * x[i] + beta * y[i]
