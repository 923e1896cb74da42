"""Once-per-morph work for every face: extra vertices, frames, affine fits,
polar decompositions and the least-squares coefficient rows.

Notation (see DESIGN.md): a face (a, b, c) of the source has the frame
``P = [p_b - p_a, p_c - p_a, p_e - p_a]`` (columns), ``p_e`` its extra vertex;
the affine fit is ``A = Q P^-1`` and ``A = R S`` its polar decomposition.
"""

import warp as wp


@wp.func
def extra_vertex_offset(pa: wp.vec3d, pb: wp.vec3d, pc: wp.vec3d) -> wp.vec3d:
    """``p_e - p_a`` with ``p_e = centroid + w * unit normal``, ``w`` the mean edge length."""
    e1 = pb - pa
    e2 = pc - pa
    normal = wp.normalize(wp.cross(e1, e2))
    w = (wp.length(e1) + wp.length(e2) + wp.length(pc - pb)) / wp.float64(3.0)
    return (e1 + e2) / wp.float64(3.0) + w * normal


@wp.func
def face_frame(pa: wp.vec3d, pb: wp.vec3d, pc: wp.vec3d) -> wp.mat33d:
    """The 3x3 frame ``[p_b - p_a, p_c - p_a, p_e - p_a]`` as columns."""
    e1 = pb - pa
    e2 = pc - pa
    e3 = extra_vertex_offset(pa, pb, pc)
    return wp.matrix_from_cols(e1, e2, e3)


@wp.kernel(enable_backward=False)
def extra_vertices_kernel(
    # inputs
    points: wp.array(dtype=wp.vec3d),  # (n,)
    faces: wp.array(dtype=wp.vec3i),  # (f,)
    # outputs
    extra_out: wp.array(dtype=wp.vec3d),  # (f,)
):
    j = wp.tid()
    face = faces[j]
    pa = points[face[0]]
    extra_out[j] = pa + extra_vertex_offset(pa, points[face[1]], points[face[2]])


@wp.kernel(enable_backward=False)
def affine_fit_kernel(
    # inputs
    source: wp.array(dtype=wp.vec3d),  # (n,)
    target: wp.array(dtype=wp.vec3d),  # (n,)
    faces: wp.array(dtype=wp.vec3i),  # (f,)
    # outputs
    frame_inv_out: wp.array(dtype=wp.mat33d),  # (f,) P^-1 of the source face
    affine_out: wp.array(dtype=wp.mat33d),  # (f,) A = Q P^-1
):
    j = wp.tid()
    face = faces[j]
    P = face_frame(source[face[0]], source[face[1]], source[face[2]])
    Q = face_frame(target[face[0]], target[face[1]], target[face[2]])
    P_inv = wp.inverse(P)
    frame_inv_out[j] = P_inv
    affine_out[j] = Q * P_inv


@wp.func
def rotation_to_axis_angle(R: wp.mat33d) -> wp.vec4d:
    """Unit axis (xyz) and angle in [0, pi] (w) of a proper rotation.

    Goes through the quaternion (Shepperd's method), which stays accurate near
    pi where the skew part of R vanishes.
    """
    one = wp.float64(1.0)
    quarter = wp.float64(0.25)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    qw = wp.float64(0.0)
    qx = wp.float64(0.0)
    qy = wp.float64(0.0)
    qz = wp.float64(0.0)
    if tr >= R[0, 0] and tr >= R[1, 1] and tr >= R[2, 2]:
        s = wp.sqrt(one + tr) * wp.float64(2.0)
        qw = quarter * s
        qx = (R[2, 1] - R[1, 2]) / s
        qy = (R[0, 2] - R[2, 0]) / s
        qz = (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] >= R[1, 1] and R[0, 0] >= R[2, 2]:
        s = wp.sqrt(one + R[0, 0] - R[1, 1] - R[2, 2]) * wp.float64(2.0)
        qw = (R[2, 1] - R[1, 2]) / s
        qx = quarter * s
        qy = (R[0, 1] + R[1, 0]) / s
        qz = (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] >= R[2, 2]:
        s = wp.sqrt(one + R[1, 1] - R[0, 0] - R[2, 2]) * wp.float64(2.0)
        qw = (R[0, 2] - R[2, 0]) / s
        qx = (R[0, 1] + R[1, 0]) / s
        qy = quarter * s
        qz = (R[1, 2] + R[2, 1]) / s
    else:
        s = wp.sqrt(one + R[2, 2] - R[0, 0] - R[1, 1]) * wp.float64(2.0)
        qw = (R[1, 0] - R[0, 1]) / s
        qx = (R[0, 2] + R[2, 0]) / s
        qy = (R[1, 2] + R[2, 1]) / s
        qz = quarter * s
    if qw < wp.float64(0.0):
        qw = -qw
        qx = -qx
        qy = -qy
        qz = -qz
    v = wp.vec3d(qx, qy, qz)
    sin_half = wp.length(v)
    if sin_half < wp.float64(1.0e-300):
        return wp.vec4d(one, wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
    axis = v / sin_half
    return wp.vec4d(axis[0], axis[1], axis[2], wp.float64(2.0) * wp.atan2(sin_half, qw))


@wp.kernel(enable_backward=False)
def polar_decomposition_kernel(
    # inputs
    affine: wp.array(dtype=wp.mat33d),  # (f,)
    # outputs
    axis_out: wp.array(dtype=wp.vec3d),  # (f,) unit rotation axis of R
    angle_out: wp.array(dtype=wp.float64),  # (f,) rotation angle of R, radians in [0, pi]
    stretch_out: wp.array(dtype=wp.mat33d),  # (f,) symmetric S, A = R S
    stretch_basis_out: wp.array(dtype=wp.mat33d),  # (f,) V: S = V diag(sigma) V^T
    stretch_values_out: wp.array(dtype=wp.vec3d),  # (f,) sigma, negative on an inverted face
    det_out: wp.array(dtype=wp.float64),  # (f,) det A (< 0: the face is inverted)
):
    j = wp.tid()
    A = affine[j]
    U = wp.mat33d()
    sigma = wp.vec3d()
    V = wp.mat33d()
    wp.svd3(A, U, sigma, V)
    if wp.determinant(U) * wp.determinant(V) < wp.float64(0.0):
        # Closest proper rotation: flip the direction of the smallest singular value.
        k = 0
        if sigma[1] < sigma[k]:
            k = 1
        if sigma[2] < sigma[k]:
            k = 2
        sigma[k] = -sigma[k]
        for r in range(3):
            U[r, k] = -U[r, k]
    R = U * wp.transpose(V)
    S = V * wp.diag(sigma) * wp.transpose(V)
    aa = rotation_to_axis_angle(R)
    axis_out[j] = wp.vec3d(aa[0], aa[1], aa[2])
    angle_out[j] = aa[3]
    stretch_out[j] = wp.float64(0.5) * (S + wp.transpose(S))
    stretch_basis_out[j] = V
    stretch_values_out[j] = sigma
    det_out[j] = wp.determinant(A)


@wp.kernel(enable_backward=False)
def coefficient_rows_kernel(
    # inputs
    frame_inv: wp.array(dtype=wp.mat33d),  # (f,) P^-1
    stretch: wp.array(dtype=wp.mat33d),  # (f,) S
    weight: wp.array(dtype=wp.float64),  # (f,) energy weight of each face
    reduced: int,  # 1: extra vertices eliminated (3 rows), 0: full system (4 rows)
    # outputs
    coef_out: wp.array2d(dtype=wp.vec3d),  # (f, rows) w c_k, with B_j = sum_k v_k c_k^T
    stretched_coef_out: wp.array2d(dtype=wp.vec3d),  # (f, rows) w S c_k
):
    """Coefficient rows of the least-squares system, scaled by the face's weight.

    Row r of ``B_j`` is ``sum_k v_k[r] c_k`` over the face's unknowns
    k = a, b, c (, e), so face j (weight w) adds ``w c_k . c_l`` to ``H[k, l]``
    and ``w A_j(t) c_k`` to the right-hand side of unknown k. The rows come
    out as ``w c_k`` (``H`` is assembled from them divided by w). Eliminating
    the extra vertex ``e`` exactly replaces ``c_k`` by
    ``(I - c_e c_e^T / |c_e|^2) c_k``.
    """
    j = wp.tid()
    M = frame_inv[j]
    scale = weight[j]
    cb = wp.vec3d(M[0, 0], M[0, 1], M[0, 2])
    cc = wp.vec3d(M[1, 0], M[1, 1], M[1, 2])
    ce = wp.vec3d(M[2, 0], M[2, 1], M[2, 2])
    ca = -(cb + cc + ce)
    if reduced == 1:
        u = wp.normalize(ce)
        ca = ca - wp.dot(ca, u) * u
        cb = cb - wp.dot(cb, u) * u
        cc = cc - wp.dot(cc, u) * u
    S = stretch[j]
    coef_out[j, 0] = scale * ca
    coef_out[j, 1] = scale * cb
    coef_out[j, 2] = scale * cc
    stretched_coef_out[j, 0] = scale * (S * ca)
    stretched_coef_out[j, 1] = scale * (S * cb)
    stretched_coef_out[j, 2] = scale * (S * cc)
    if reduced == 0:
        coef_out[j, 3] = scale * ce
        stretched_coef_out[j, 3] = scale * (S * ce)
