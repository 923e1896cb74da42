"""Right-hand sides between the frame's layout and a column-major matrix
(for libraries that take dense column-major matrices, such as cuDSS)."""

import warp as wp


@wp.kernel(enable_backward=False)
def rows_to_columns_kernel(
    # inputs
    x: wp.array2d(dtype=wp.vec3d),  # (m, k): row i, frame f, coordinate c
    # outputs
    columns: wp.array(dtype=wp.float64),  # (3 k m,): column 3 f + c, row i at (3 f + c) m + i
):
    """Launched over (m, k)."""
    i, f = wp.tid()
    m = x.shape[0]
    v = x[i, f]
    for c in range(3):
        columns[(3 * f + c) * m + i] = v[c]


@wp.kernel(enable_backward=False)
def columns_to_rows_kernel(
    # inputs
    columns: wp.array(dtype=wp.float64),  # (3 k m,) column-major
    # outputs
    x: wp.array2d(dtype=wp.vec3d),  # (m, k)
):
    """Launched over (m, k)."""
    i, f = wp.tid()
    m = x.shape[0]
    x[i, f] = wp.vec3d(columns[3 * f * m + i], columns[(3 * f + 1) * m + i], columns[(3 * f + 2) * m + i])
