"""Per-frame work: the interpolated transforms ``A_j(t)`` and the right-hand
side ``g(t)`` of the least-squares system, for one or many ``t`` at once."""

import warp as wp


@wp.func
def sin_cos(x: wp.float64) -> wp.vec2d:
    """``(sin x, cos x)`` to float64 round-off for |x| up to about 1e6.

    Reduction to [-pi/4, pi/4] by multiples of pi/2 (pi/2 split in two parts,
    Cody-Waite) and Taylor polynomials there; about twice as fast as two libm
    calls on Warp's CPU backend, where the per-face kernel is bound by them.
    """
    q = wp.round(x * wp.float64(0.63661977236758134308))  # 2 / pi
    r = (x - q * wp.float64(1.5707963267341256)) - q * wp.float64(6.077100506506192e-11)
    r2 = r * r
    sn = r * (wp.float64(1.0) + r2 * (wp.float64(-0.16666666666666666) + r2 * (wp.float64(0.008333333333333333) + r2 * (
        wp.float64(-0.0001984126984126984) + r2 * (wp.float64(2.7557319223985893e-06) + r2 * (
            wp.float64(-2.505210838544172e-08) + r2 * (wp.float64(1.6059043836821613e-10) + r2 * (
                wp.float64(-7.647163731819816e-13) + r2 * wp.float64(2.8114572543455206e-15)))))))))
    cs = wp.float64(1.0) + r2 * (wp.float64(-0.5) + r2 * (wp.float64(0.041666666666666664) + r2 * (
        wp.float64(-0.001388888888888889) + r2 * (wp.float64(2.48015873015873e-05) + r2 * (wp.float64(-2.755731922398589e-07) + r2 * (
            wp.float64(2.08767569878681e-09) + r2 * (wp.float64(-1.1470745597729725e-11) + r2 * (
                wp.float64(4.779477332387385e-14)))))))))
    k = int(q) % 4
    if k < 0:
        k += 4
    if k == 0:
        return wp.vec2d(sn, cs)
    if k == 1:
        return wp.vec2d(cs, -sn)
    if k == 2:
        return wp.vec2d(-sn, -cs)
    return wp.vec2d(-cs, sn)


@wp.func
def rotation_about_axis(axis: wp.vec3d, angle: wp.float64) -> wp.mat33d:
    """Rodrigues: the rotation by ``angle`` radians about the unit ``axis``."""
    sc = sin_cos(angle)
    s = sc[0]
    c = sc[1]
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
    stretch_basis: wp.array(dtype=wp.mat33d),  # (f,)
    stretch_values: wp.array(dtype=wp.vec3d),  # (f,)
    # outputs
    transform_out: wp.array2d(dtype=wp.mat33d),  # (k, f) A_j(t) = R_j(t) ((1-t) I + t S_j)
):
    frame, j = wp.tid()
    t = times[frame]
    blend = stretch_blend(t, stretch_basis[j], stretch_values[j])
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
    # outputs
    contrib_out: wp.array2d(dtype=wp.vec3d),  # (f * rows, k) A_j(t) c_k
):
    """Each face's share of the right-hand side: ``A_j(t) c_k`` for its unknowns k.

    For t in [0, 1], ``A_j(t) c_k = R_j(t) ((1-t) c_k + t S_j c_k)``: with
    ``S_j c_k`` precomputed a face costs one rotation and one matrix-vector
    product per row. Outside [0, 1] the clamped stretch is built from its
    eigenvectors instead. Launched over (f, k): a face's frames are written
    side by side.
    """
    j, frame = wp.tid()
    t = times[frame]
    R = rotation_about_axis(axis[j], t * angle[j])
    rows = coef.shape[1]
    if t >= wp.float64(0.0) and t <= wp.float64(1.0):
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
    solution: wp.array2d(dtype=wp.vec3d),  # (m, k) in the factor's order
    solution_row: wp.array(dtype=wp.int32),  # (n,) factor row of each vertex, -1: on its linear path
    source: wp.array(dtype=wp.vec3d),  # (n,)
    target: wp.array(dtype=wp.vec3d),  # (n,)
    # outputs
    points_out: wp.array2d(dtype=wp.vec3d),  # (k, n)
):
    """Launched over (n, k)."""
    i, frame = wp.tid()
    row = solution_row[i]
    if row >= 0:
        points_out[frame, i] = solution[row, frame]
    else:
        t = times[frame]
        points_out[frame, i] = (wp.float64(1.0) - t) * source[i] + t * target[i]
