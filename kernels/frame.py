"""Per-frame work: the interpolated transforms ``A_j(t)`` and the right-hand
side ``g(t)`` of the least-squares system, for one or many ``t`` at once."""

import warp as wp


@wp.func
def rotation_about_axis(axis: wp.vec3d, angle: wp.float64) -> wp.mat33d:
    """Rodrigues: the rotation by ``angle`` radians about the unit ``axis``."""
    s = wp.sin(angle)
    c = wp.cos(angle)
    one = wp.float64(1.0)
    x = axis[0]
    y = axis[1]
    z = axis[2]
    C = one - c
    return wp.mat33d(
        c + x * x * C, x * y * C - z * s, x * z * C + y * s,
        y * x * C + z * s, c + y * y * C, y * z * C - x * s,
        z * x * C - y * s, z * y * C + x * s, c + z * z * C,
    )  # fmt: skip


@wp.kernel(enable_backward=False)
def interpolated_transforms_kernel(
    # inputs
    times: wp.array(dtype=wp.float64),  # (k,)
    axis: wp.array(dtype=wp.vec3d),  # (f,)
    angle: wp.array(dtype=wp.float64),  # (f,)
    stretch: wp.array(dtype=wp.mat33d),  # (f,)
    # outputs
    transform_out: wp.array2d(dtype=wp.mat33d),  # (k, f) A_j(t) = R_j(t) ((1-t) I + t S_j)
):
    frame, j = wp.tid()
    t = times[frame]
    blend = (wp.float64(1.0) - t) * wp.identity(3, dtype=wp.float64) + t * stretch[j]
    transform_out[frame, j] = rotation_about_axis(axis[j], t * angle[j]) * blend


@wp.kernel(enable_backward=False)
def face_rhs_kernel(
    # inputs
    times: wp.array(dtype=wp.float64),  # (k,)
    axis: wp.array(dtype=wp.vec3d),  # (f,)
    angle: wp.array(dtype=wp.float64),  # (f,)
    coef: wp.array2d(dtype=wp.vec3d),  # (f, rows) c_k
    stretched_coef: wp.array2d(dtype=wp.vec3d),  # (f, rows) S_j c_k
    # outputs
    contrib_out: wp.array2d(dtype=wp.vec3d),  # (k, f * rows) A_j(t) c_k
):
    """Each face's share of the right-hand side: ``A_j(t) c_k`` for its unknowns k.

    ``A_j(t) c_k = R_j(t) ((1-t) c_k + t S_j c_k)``, so with ``S_j c_k``
    precomputed a face costs one rotation and one matrix-vector product per row.
    """
    frame, j = wp.tid()
    t = times[frame]
    R = rotation_about_axis(axis[j], t * angle[j])
    rows = coef.shape[1]
    s = wp.float64(1.0) - t
    for k in range(rows):
        contrib_out[frame, j * rows + k] = R * (s * coef[j, k] + t * stretched_coef[j, k])


@wp.kernel(enable_backward=False)
def gather_rhs_kernel(
    # inputs
    times: wp.array(dtype=wp.float64),  # (k,)
    contrib: wp.array2d(dtype=wp.vec3d),  # (k, f * rows)
    slot_offsets: wp.array(dtype=wp.int32),  # (m + 1,) CSR over the solver's rows
    slots: wp.array(dtype=wp.int32),  # (f * rows,) entries of contrib that each row sums
    anchor_rhs_source: wp.array(dtype=wp.vec3d),  # (m,) H_fa p_anchor
    anchor_rhs_target: wp.array(dtype=wp.vec3d),  # (m,) H_fa q_anchor
    # outputs
    rhs_out: wp.array2d(dtype=wp.vec3d),  # (k, m)
):
    """``g(t)`` as a gather: each unknown sums its own faces' shares in a fixed
    order (no atomics, bitwise the same on every device), minus the pull of
    the anchors on their linear paths."""
    frame, row = wp.tid()
    acc = wp.vec3d()
    for p in range(slot_offsets[row], slot_offsets[row + 1]):
        acc += contrib[frame, slots[p]]
    t = times[frame]
    rhs_out[frame, row] = acc - (wp.float64(1.0) - t) * anchor_rhs_source[row] - t * anchor_rhs_target[row]


@wp.kernel(enable_backward=False)
def scatter_solution_kernel(
    # inputs
    times: wp.array(dtype=wp.float64),  # (k,)
    solution: wp.array2d(dtype=wp.vec3d),  # (k, m) in the solver's column order
    solution_slot: wp.array(dtype=wp.int32),  # (n,) column of each vertex, -1: on its linear path
    source: wp.array(dtype=wp.vec3d),  # (n,)
    target: wp.array(dtype=wp.vec3d),  # (n,)
    # outputs
    points_out: wp.array2d(dtype=wp.vec3d),  # (k, n)
):
    frame, i = wp.tid()
    slot = solution_slot[i]
    if slot >= 0:
        points_out[frame, i] = solution[frame, slot]
    else:
        t = times[frame]
        points_out[frame, i] = (wp.float64(1.0) - t) * source[i] + t * target[i]
