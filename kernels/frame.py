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


#: Outside [0, 1], each principal stretch of a face is kept at or above this
#: fraction of its value at the nearer end (1 at t = 0, sigma at t = 1), so an
#: extrapolated face shrinks but never passes through zero and inverts.
STRETCH_FLOOR = wp.constant(wp.float64(0.1))


@wp.func
def stretch_blend_values(t: wp.float64, sigma: wp.vec3d) -> wp.vec3d:
    """Principal values of ``(1-t) I + t S``, clamped outside [0, 1] (see STRETCH_FLOOR)."""
    one = wp.float64(1.0)
    lam = wp.vec3d()
    for i in range(3):
        value = (one - t) + t * sigma[i]
        end = one
        if t > one:
            end = sigma[i]
        if end > wp.float64(0.0) and (t < wp.float64(0.0) or t > one):
            value = wp.max(value, wp.float64(STRETCH_FLOOR) * end)
        lam[i] = value
    return lam


@wp.func
def stretch_blend(t: wp.float64, basis: wp.mat33d, sigma: wp.vec3d) -> wp.mat33d:
    """``(1-t) I + t S`` with S = basis diag(sigma) basis^T, clamped outside [0, 1]."""
    return basis * wp.diag(stretch_blend_values(t, sigma)) * wp.transpose(basis)


@wp.kernel(enable_backward=False)
def interpolated_transforms_kernel(
    # inputs
    times: wp.array(dtype=wp.float64),  # (k,)
    axis: wp.array(dtype=wp.vec3d),  # (f,)
    angle: wp.array(dtype=wp.float64),  # (f,)
    stretch: wp.array(dtype=wp.mat33d),  # (f,) S_j (A_j where linear_blend)
    stretch_basis: wp.array(dtype=wp.mat33d),  # (f,)
    stretch_values: wp.array(dtype=wp.vec3d),  # (f,)
    linear_blend: wp.array(dtype=wp.int32),  # (f,) 1: the face takes (1-t) I + t S_j at every t, unclamped
    # outputs
    transform_out: wp.array2d(dtype=wp.mat33d),  # (k, f) A_j(t) = R_j(t) ((1-t) I + t S_j)
):
    frame, j = wp.tid()
    t = times[frame]
    blend = stretch_blend(t, stretch_basis[j], stretch_values[j])
    if linear_blend[j] == 1:
        blend = (wp.float64(1.0) - t) * wp.identity(n=3, dtype=wp.float64) + t * stretch[j]
    transform_out[frame, j] = rotation_about_axis(axis[j], t * angle[j]) * blend


@wp.kernel(enable_backward=False)
def face_rhs_kernel(
    # inputs
    times: wp.array(dtype=wp.float64),  # (k,)
    axis: wp.array(dtype=wp.vec3d),  # (f,)
    angle: wp.array(dtype=wp.float64),  # (f,)
    coef: wp.array2d(dtype=wp.vec3d),  # (f, rows) c_k
    stretched_coef: wp.array2d(dtype=wp.vec3d),  # (f, rows) S_j c_k
    stretch_basis: wp.array(dtype=wp.mat33d),  # (f,)
    stretch_values: wp.array(dtype=wp.vec3d),  # (f,)
    linear_blend: wp.array(dtype=wp.int32),  # (f,) 1: the face takes (1-t) I + t S_j at every t, unclamped
    # outputs
    contrib_out: wp.array2d(dtype=wp.vec3d),  # (f * rows, k) A_j(t) c_k
):
    """Each face's share of the right-hand side: ``A_j(t) c_k`` for its unknowns k.

    For t in [0, 1], ``A_j(t) c_k = R_j(t) ((1-t) c_k + t S_j c_k)``: with
    ``S_j c_k`` precomputed a face costs one rotation and one matrix-vector
    product per row. Outside [0, 1] the clamped stretch is built from its
    eigenvectors instead, except on faces of the robust path's linear blend.
    Launched over (f, k): a face's frames are written side by side.
    """
    j, frame = wp.tid()
    t = times[frame]
    R = rotation_about_axis(axis[j], t * angle[j])
    rows = coef.shape[1]
    if (t >= wp.float64(0.0) and t <= wp.float64(1.0)) or linear_blend[j] == 1:
        s = wp.float64(1.0) - t
        for k in range(rows):
            contrib_out[j * rows + k, frame] = R * (s * coef[j, k] + t * stretched_coef[j, k])
    else:
        A = R * stretch_blend(t, stretch_basis[j], stretch_values[j])
        for k in range(rows):
            contrib_out[j * rows + k, frame] = A * coef[j, k]


@wp.kernel(enable_backward=False)
def gather_rhs_kernel(
    # inputs
    times: wp.array(dtype=wp.float64),  # (k,)
    contrib: wp.array2d(dtype=wp.vec3d),  # (f * rows, k)
    slot_offsets: wp.array(dtype=wp.int32),  # (m + 1,) CSR over the factor's rows
    slots: wp.array(dtype=wp.int32),  # (f * rows,) entries of contrib that each row sums
    anchor_rhs_source: wp.array(dtype=wp.vec3d),  # (m,) H_fa p_anchor
    anchor_rhs_target: wp.array(dtype=wp.vec3d),  # (m,) H_fa q_anchor
    # outputs
    rhs_out: wp.array2d(dtype=wp.vec3d),  # (m, k)
):
    """``g(t)`` as a gather: each unknown sums its own faces' shares in a fixed
    order (no atomics, bitwise the same on every device), minus the pull of
    the anchors on their linear paths. Launched over (m, k)."""
    row, frame = wp.tid()
    acc = wp.vec3d()
    for p in range(slot_offsets[row], slot_offsets[row + 1]):
        acc += contrib[slots[p], frame]
    t = times[frame]
    rhs_out[row, frame] = acc - (wp.float64(1.0) - t) * anchor_rhs_source[row] - t * anchor_rhs_target[row]


@wp.kernel(enable_backward=False)
def scatter_solution_kernel(
    # inputs
    times: wp.array(dtype=wp.float64),  # (k,)
    solution: wp.array2d(dtype=wp.vec3d),  # (m, k) in the solver's order, normalised coordinates
    solution_row: wp.array(dtype=wp.int32),  # (n,) solver row of each vertex, -1: on its linear path
    source: wp.array(dtype=wp.vec3d),  # (n,) as given
    target: wp.array(dtype=wp.vec3d),  # (n,) as given
    scale: wp.float64,  # normalised coordinates times scale plus offset are the caller's
    offset: wp.vec3d,
    # outputs
    points_out: wp.array2d(dtype=wp.vec3d),  # (k, n)
):
    """Launched over (n, k)."""
    i, frame = wp.tid()
    row = solution_row[i]
    if row >= 0:
        points_out[frame, i] = scale * solution[row, frame] + offset
    else:
        t = times[frame]
        points_out[frame, i] = (wp.float64(1.0) - t) * source[i] + t * target[i]
