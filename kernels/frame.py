"""Per-frame work: the interpolated transforms ``A_j(t)`` and the right-hand
side ``g(t)`` of the least-squares system, for one or many ``t`` at once."""

import warp as wp

from .native_threads import ON_TWO_THREADS_WORKER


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


# -- CPU: the same stages as single-thread loops in native C++ ----------------
#
# Launched with dim 1 on the CPU only (CUDA runs the per-thread kernels above).
# Warp's generated array access wraps negative indices and multiplies runtime
# strides on every load; over flat pointers the loops below run 2-3x faster
# (bench/NOTES.md, "Per-face shares and gather on the CPU"). Each sums in the
# same order as its per-thread kernel; the gather and the scatter are bitwise
# the same, the face loop within an ulp of libm's sin and cos.

# sin and cos of th[b] into sn[b], cs[b] for the nb angles of a block, in a
# loop the compiler vectorises (libm's sin and cos are scalar calls, and were
# 40 % of the loop). fdlibm's method, within an ulp of libm: th = n pi/2 + y
# (Cody-Waite, pi/2 in two parts, y = yh + yl), |y| <= pi/4, then fdlibm's
# __kernel_sin and __kernel_cos polynomials on y, and the quadrant n mod 4.
# Exact reduction needs |n| < 2^20: larger angles (never met in a morph) go
# to libm.
_SIN_COS_BLOCK = r"""
            for (int b = 0; b < nb; ++b) {
#if defined(__CUDA_ARCH__)
                const double n = rint(th[b] * 6.36619772367581382433e-01);  // 2 / pi
#else
                const double n = __builtin_rint(th[b] * 6.36619772367581382433e-01);  // inlined: the loop vectorises
#endif
                const double r = th[b] - n * 1.57079632673412561417e+00;  // pi/2, first 33 bits
                const double w = n * 6.07710050650619224932e-11;  // pi/2, the rest
                const double yh = r - w;
                const double yl = (r - yh) - w;
                const double z = yh * yh, v = z * yh;
                const double ps = 8.33333333332248946124e-03 + z * (-1.98412698298579493134e-04 + z * (
                    2.75573137070700676789e-06 + z * (-2.50507602534068634195e-08 + z * 1.58969099521155010221e-10)));
                const double sin_y = yh - ((z * (0.5 * yl - v * ps) - yl) - v * -1.66666666666666324348e-01);
                const double pc = z * (4.16666666666666019037e-02 + z * (-1.38888888888741095749e-03 + z * (
                    2.48015872894767294178e-05 + z * (-2.75573143513906633035e-07 + z * (
                    2.08757232129817482790e-09 + z * -1.13596475577881948265e-11)))));
                const double hz = 0.5 * z, one_hz = 1.0 - hz;
                const double cos_y = one_hz + (((1.0 - one_hz) - hz) + (z * pc - yh * yl));
                const long long q = (long long)n;  // quadrant: sin, cos of y + q pi/2
                const double s1 = (q & 1) ? cos_y : sin_y, c1 = (q & 1) ? sin_y : cos_y;
                sn[b] = (q & 2) ? -s1 : s1;
                cs[b] = ((q + 1) & 2) ? -c1 : c1;
            }
            for (int b = 0; b < nb; ++b) {
                if (!(fabs(th[b]) < 1.0e6)) { sn[b] = sin(th[b]); cs[b] = cos(th[b]); }
            }
"""

_RHS_IN_RANGE = r"""
    // Rodrigues, as rotation_about_axis above: R = co I + s [a]x + (1 - co) a a^T
    // about the unit axis a = (x, y, z); entry i of R goes to R[i * stride]
    auto rotation = [](double s, double co, double x, double y, double z, double* R, int stride) {
        const double C = 1.0 - co;
        R[0] = co + x * x * C; R[stride] = x * y * C - z * s; R[2 * stride] = x * z * C + y * s;
        R[3 * stride] = y * x * C + z * s; R[4 * stride] = co + y * y * C; R[5 * stride] = y * z * C - x * s;
        R[6 * stride] = z * x * C - y * s; R[7 * stride] = z * y * C + x * s; R[8 * stride] = co + z * z * C;
    };
    // the shares A_j(t) c_k = R_j(t) ((1 - t) c_k + t S_j c_k) of a face's rows into sh[3 r], r < rows:
    // rows 1.. from c_k at cq, S_j c_k at sq (3 (rows - 1) each), row 0 as minus their sum, since a face's
    // c_k sum to zero (its fit does not change under a translation): a third less to read a face
    auto face_shares = [](const double* R, int stride, double t, const double* cq, const double* sq, int rows,
                          double* sh) {
        const double u = 1.0 - t;
        double s0 = 0.0, s1 = 0.0, s2 = 0.0;
        for (int r = 1; r < rows; ++r) {
            const double* cr = cq + 3 * (r - 1);
            const double* sr = sq + 3 * (r - 1);
            const double v0 = u * cr[0] + t * sr[0], v1 = u * cr[1] + t * sr[1], v2 = u * cr[2] + t * sr[2];
            const double a0 = R[0] * v0 + R[stride] * v1 + R[2 * stride] * v2;
            const double a1 = R[3 * stride] * v0 + R[4 * stride] * v1 + R[5 * stride] * v2;
            const double a2 = R[6 * stride] * v0 + R[7 * stride] * v1 + R[8 * stride] * v2;
            sh[3 * r] = a0; sh[3 * r + 1] = a1; sh[3 * r + 2] = a2;
            s0 += a0; s1 += a1; s2 += a2;
        }
        sh[0] = -s0; sh[1] = -s1; sh[2] = -s2;
    };

    const int E = 256;
    // g(t) of the k frames at tt into g ((m, k) vec3d, row-major). Faces in
    // order, a block at a time, frames [f0, f1) at once (at most E), angles
    // (face b, frame f) at b * kf + f: each row receives its shares of a frame
    // in increasing slot order, the order in which gather_rhs_kernel sums them.
    // Faces [j_begin, j_end) only; with defer (one frame), the share of slot q
    // goes to deferred + 3 defer[q - rows j_begin] where that is >= 0 (zeroed
    // there first), to its row of g otherwise.
    auto faces_of = [&](const double* __restrict__ tt, const int k, double* __restrict__ g, const int j_begin,
                        const int j_end, const int* __restrict__ defer, double* __restrict__ deferred) {
    // locals, not captures: the compiler then knows no store to g changes them
    const int n_faces = j_end;
    const int rows = coef.shape[1] + 1;
    const double* __restrict__ ax = (const double*)axis.data;
    const double* __restrict__ an = angle.data;
    const double* __restrict__ c = (const double*)coef.data;
    const double* __restrict__ sc = (const double*)stretched_coef.data;
    const int* __restrict__ dest = slot_row.data;
    const int q_begin = j_begin * rows;
    double th[E], sn[E], cs[E];
    double R[9 * E];  // a block's rotations, entry i of angle e at R[i * E + e]
    double acc[3 * E], shr[3 * 3 * E];  // a face's shares of kf frames: minus row 0's, rows 1.. (at 3 E (r - 1))
    for (int f0 = 0; f0 < k; f0 += E) {
    const int f1 = k - f0 < E ? k : f0 + E;
    const int kf = f1 - f0;
    const double* __restrict__ tf = tt + f0;
    const int per_block = kf < E / 32 ? 32 : E / kf;  // 32 faces measured best for k = 1
    for (int j0 = j_begin; j0 < n_faces; j0 += per_block) {
        const int faces_here = n_faces - j0 < per_block ? n_faces - j0 : per_block;
        const int nb = faces_here * kf;
        for (int b = 0; b < faces_here; ++b)
            for (int f = 0; f < kf; ++f) th[b * kf + f] = tf[f] * an[j0 + b];
""" + _SIN_COS_BLOCK + r"""
        for (int b = 0; b < faces_here; ++b) {
            const int j = j0 + b;
            const double x = ax[3 * j], y = ax[3 * j + 1], z = ax[3 * j + 2];
            const double* cj = c + 3LL * (rows - 1) * j;
            const double* sj = sc + 3LL * (rows - 1) * j;
            double sh[12];
            if (k == 1) {  // the rotation stays in registers
                double R1[9];
                rotation(sn[b], cs[b], x, y, z, R1, 1);
                face_shares(R1, 1, tt[0], cj, sj, rows, sh);
                for (int r = 0; r < rows; ++r) {
                    const int q = j * rows + r;
                    if (dest[q] < 0) continue;
                    double* out = g + 3LL * dest[q];
                    if (defer != nullptr && defer[q - q_begin] >= 0) {
                        out = deferred + 3LL * defer[q - q_begin];
                        out[0] = 0.0; out[1] = 0.0; out[2] = 0.0;
                    }
                    out[0] += sh[3 * r]; out[1] += sh[3 * r + 1]; out[2] += sh[3 * r + 2];
                }
                continue;
            }
            // kf frames: as face_shares, frame by frame innermost (the loops vectorise over frames);
            // a face's row adds to kf consecutive vec3d of the row
            for (int f = 0; f < kf; ++f) rotation(sn[b * kf + f], cs[b * kf + f], x, y, z, R + b * kf + f, E);
            const double* __restrict__ Rb = R + b * kf;
            for (int e = 0; e < 3 * kf; ++e) acc[e] = 0.0;
            for (int r = 1; r < rows; ++r) {
                const double c0 = cj[3 * (r - 1)], c1 = cj[3 * (r - 1) + 1], c2 = cj[3 * (r - 1) + 2];
                const double s0 = sj[3 * (r - 1)], s1 = sj[3 * (r - 1) + 1], s2 = sj[3 * (r - 1) + 2];
                double* __restrict__ out = shr + 3 * E * (r - 1);
                for (int f = 0; f < kf; ++f) {
                    const double t = tf[f], u = 1.0 - t;
                    const double v0 = u * c0 + t * s0, v1 = u * c1 + t * s1, v2 = u * c2 + t * s2;
                    const double a0 = Rb[f] * v0 + Rb[E + f] * v1 + Rb[2 * E + f] * v2;
                    const double a1 = Rb[3 * E + f] * v0 + Rb[4 * E + f] * v1 + Rb[5 * E + f] * v2;
                    const double a2 = Rb[6 * E + f] * v0 + Rb[7 * E + f] * v1 + Rb[8 * E + f] * v2;
                    out[3 * f] = a0; out[3 * f + 1] = a1; out[3 * f + 2] = a2;
                    acc[3 * f] += a0; acc[3 * f + 1] += a1; acc[3 * f + 2] += a2;
                }
            }
            for (int r = 0; r < rows; ++r) {
                const int q = j * rows + r;
                if (dest[q] < 0) continue;
                double* __restrict__ out = g + 3LL * dest[q] * k + 3 * f0;
                if (r == 0) {
                    for (int e = 0; e < 3 * kf; ++e) out[e] += -acc[e];
                } else {
                    const double* __restrict__ in = shr + 3 * E * (r - 1);
                    for (int e = 0; e < 3 * kf; ++e) out[e] += in[e];
                }
            }
        }
    }
    }
    };
    // the anchors' pull, on the few rows it is not zero (a pass over every row was 17 % of the loop)
    auto pull = [&](const double* __restrict__ tt, const int k, double* __restrict__ g) {
    const int n_pulled = anchor_rows.shape[0];
    const int* __restrict__ pulled = anchor_rows.data;
    const double* __restrict__ src = (const double*)anchor_row_source.data;
    const double* __restrict__ tgt = (const double*)anchor_row_target.data;
    for (int a = 0; a < n_pulled; ++a) {
        const int i = pulled[a];
        for (int f = 0; f < k; ++f) {
            const double t = tt[f], u = 1.0 - t;
            double* out = g + 3 * ((long long)i * k + f);
            for (int e = 0; e < 3; ++e) out[e] = out[e] - u * src[3 * a + e] - t * tgt[3 * a + e];
        }
    }
    };
    auto one_set = [&](const double* __restrict__ tt, const int k, const int m, double* __restrict__ g) {
        for (long long e = 0; e < 3LL * m * k; ++e) g[e] = 0.0;
        faces_of(tt, k, g, 0, angle.shape[0], nullptr, nullptr);
        pull(tt, k, g);
    };
    bool paired = false;
#if !defined(__CUDA_ARCH__)
""" + ON_TWO_THREADS_WORKER + r"""
    // two threads (CPU): the second makes the second set of frames, into its
    // own array, so nothing is shared and each sum is the one-thread sum
    if (threads == 2 && create != 0 && split_face > 0 && times.shape[0] == 1) {
        // one frame: the faces from split_face on go to a second thread; a share
        // whose row also gets the first thread's waits in deferred until the join
        struct Half { decltype(faces_of)* run; const double* tt; double* g; int j0; int j1; const int* defer;
                      double* deferred; };
        double* g = (double*)rhs_out.data;
        const long long m = rhs_out.shape[0];
        for (long long e = 0; e < 3 * m; ++e) g[e] = 0.0;
        Half second{&faces_of, times.data, g, split_face, angle.shape[0], defer_slot.data, (double*)deferred.data};
        auto run_half = [](void* p) -> void* {
            const Half* h = (const Half*)p; (*h->run)(h->tt, 1, h->g, h->j0, h->j1, h->defer, h->deferred);
            return nullptr;
        };
        on_two_threads(run_half, &second, [&] { faces_of(times.data, 1, g, 0, split_face, nullptr, nullptr); });
        const int* __restrict__ row = defer_row.data;
        const double* __restrict__ late = (const double*)deferred.data;
        for (int d = 0; d < defer_row.shape[0]; ++d)  // in slot order, after the first thread's: one thread's sums
            for (int e = 0; e < 3; ++e) g[3LL * row[d] + e] += late[3 * d + e];
        pull(times.data, 1, g);
        paired = true;
    } else if (threads == 2 && create != 0) {
        struct Job { decltype(one_set)* run; const double* tt; int k; int m; double* g; };
        Job second{&one_set, times_b.data, times_b.shape[0], rhs_b.shape[0], (double*)rhs_b.data};
        auto run_job = [](void* p) -> void* {
            const Job* job = (const Job*)p; (*job->run)(job->tt, job->k, job->m, job->g); return nullptr;
        };
        on_two_threads(run_job, &second,
                       [&] { one_set(times.data, times.shape[0], rhs_out.shape[0], (double*)rhs_out.data); });
        paired = true;
    }
#endif
    if (!paired) one_set(times.data, times.shape[0], rhs_out.shape[0], (double*)rhs_out.data);
"""


@wp.func_native(_RHS_IN_RANGE)
def _rhs_in_range(
    times: wp.array(dtype=wp.float64),
    axis: wp.array(dtype=wp.vec3d),
    angle: wp.array(dtype=wp.float64),
    coef: wp.array2d(dtype=wp.vec3d),
    stretched_coef: wp.array2d(dtype=wp.vec3d),
    slot_row: wp.array(dtype=wp.int32),
    anchor_rows: wp.array(dtype=wp.int32),
    anchor_row_source: wp.array(dtype=wp.vec3d),
    anchor_row_target: wp.array(dtype=wp.vec3d),
    threads: int,
    create: wp.uint64,
    join: wp.uint64,
    worker: wp.uint64,
    times_b: wp.array(dtype=wp.float64),
    split_face: int,
    defer_slot: wp.array(dtype=wp.int32),
    defer_row: wp.array(dtype=wp.int32),
    rhs_out: wp.array2d(dtype=wp.vec3d),
    rhs_b: wp.array2d(dtype=wp.vec3d),
    deferred: wp.array(dtype=wp.vec3d),
): ...


@wp.kernel(enable_backward=False)
def cpu_rhs_in_range_kernel(
    # inputs
    times: wp.array(dtype=wp.float64),  # (k,) every one in [0, 1]
    axis: wp.array(dtype=wp.vec3d),  # (f,)
    angle: wp.array(dtype=wp.float64),  # (f,)
    coef: wp.array2d(dtype=wp.vec3d),  # (f, rows - 1) c_k of the rows after the first, contiguous (they sum to 0)
    stretched_coef: wp.array2d(dtype=wp.vec3d),  # (f, rows - 1) S_j c_k of the same rows, contiguous
    slot_row: wp.array(dtype=wp.int32),  # (f * rows,) solver row of each share, -1: a fixed unknown's
    anchor_rows: wp.array(dtype=wp.int32),  # (a,) the rows the anchors pull on
    anchor_row_source: wp.array(dtype=wp.vec3d),  # (a,) their H_fa p
    anchor_row_target: wp.array(dtype=wp.vec3d),  # (a,) their H_fa q
    threads: int,  # 2: the second set of frames (times_b -> rhs_b) on a second POSIX thread; 1: none
    create: wp.uint64,  # address of pthread_create (0: one thread)
    join: wp.uint64,  # address of pthread_join
    worker: wp.uint64,  # the helper thread's control block (warpmorph.solve.worker.address(); 0: none)
    times_b: wp.array(dtype=wp.float64),  # (kb,) the second set's times, every one in [0, 1]
    split_face: int,  # > 0, threads 2 and one frame: faces [split_face, f) on the second thread, no second set
    defer_slot: wp.array(dtype=wp.int32),  # (f * rows - split_face * rows,) GatherPlan.defer_slot
    defer_row: wp.array(dtype=wp.int32),  # (d,) GatherPlan.defer_row
    # outputs
    rhs_out: wp.array2d(dtype=wp.vec3d),  # (m, k), contiguous
    rhs_b: wp.array2d(dtype=wp.vec3d),  # (m, kb), contiguous, the second set's (threads 2 only)
    deferred: wp.array(dtype=wp.vec3d),  # (d,) scratch of the split frame
):
    """face_rhs_kernel's in-range path and gather_rhs_kernel in one pass over
    the faces: each share is added to its row as it is made, so no per-face
    shares are stored. Launched with dim 1 on the CPU; with two threads a
    second POSIX thread makes a second set of frames into its own array (as
    ``kernels/subtree_solve.py``, the thread functions are passed in as
    addresses), or one frame's faces are split at ``split_face``, each row
    still summed in the one-thread order; with one thread, the second set is
    not touched."""
    _rhs_in_range(times, axis, angle, coef, stretched_coef, slot_row, anchor_rows, anchor_row_source,
                  anchor_row_target, threads, create, join, worker, times_b, split_face, defer_slot, defer_row, rhs_out,
                  rhs_b, deferred)


_GATHER = r"""
    const int m = rhs_out.shape[0];
    const int k = times.shape[0];
    const double* __restrict__ tt = times.data;
    const double* __restrict__ share = (const double*)contrib.data;
    const int* __restrict__ off = slot_offsets.data;
    const int* __restrict__ sl = slots.data;
    const double* __restrict__ src = (const double*)anchor_rhs_source.data;
    const double* __restrict__ tgt = (const double*)anchor_rhs_target.data;
    double* __restrict__ g = (double*)rhs_out.data;
    // the sum of row i's shares (width kk vec3d) at out, less the anchors' pull
    auto gather_row = [&](const int i, const int kk, double* out) {
        for (int e = 0; e < 3 * kk; ++e) out[e] = 0.0;
        for (int p = off[i]; p < off[i + 1]; ++p) {
            const double* in = share + 3LL * sl[p] * kk;
            for (int e = 0; e < 3 * kk; ++e) out[e] += in[e];
        }
        for (int f = 0; f < kk; ++f) {
            const double t = tt[f], u = 1.0 - t;
            for (int e = 0; e < 3; ++e) out[3 * f + e] = out[3 * f + e] - u * src[3 * i + e] - t * tgt[3 * i + e];
        }
    };
    for (int i = 0; i < m; ++i) {
        if (k == 1) {  // a constant width: the sums stay in registers
            gather_row(i, 1, g + 3LL * i);
        } else {
            gather_row(i, k, g + 3LL * i * k);
        }
    }
"""


@wp.func_native(_GATHER)
def _gather(
    times: wp.array(dtype=wp.float64),
    contrib: wp.array2d(dtype=wp.vec3d),
    slot_offsets: wp.array(dtype=wp.int32),
    slots: wp.array(dtype=wp.int32),
    anchor_rhs_source: wp.array(dtype=wp.vec3d),
    anchor_rhs_target: wp.array(dtype=wp.vec3d),
    rhs_out: wp.array2d(dtype=wp.vec3d),
): ...


@wp.kernel(enable_backward=False)
def cpu_gather_rhs_kernel(
    # inputs: as gather_rhs_kernel, every array contiguous
    times: wp.array(dtype=wp.float64),  # (k,)
    contrib: wp.array2d(dtype=wp.vec3d),  # (f * rows, k)
    slot_offsets: wp.array(dtype=wp.int32),  # (m + 1,)
    slots: wp.array(dtype=wp.int32),  # (f * rows,)
    anchor_rhs_source: wp.array(dtype=wp.vec3d),  # (m,)
    anchor_rhs_target: wp.array(dtype=wp.vec3d),  # (m,)
    # outputs
    rhs_out: wp.array2d(dtype=wp.vec3d),  # (m, k)
):
    """gather_rhs_kernel as one loop over the rows (dim 1, CPU)."""
    _gather(times, contrib, slot_offsets, slots, anchor_rhs_source, anchor_rhs_target, rhs_out)


_SCATTER = r"""
    // the k frames at tt from x ((m, k) vec3d) into out ((k, n) vec3d), vertex
    // by vertex: a solved row's k frames are read side by side, once
    auto one_set = [&](const double* __restrict__ tt, const int k, const double* __restrict__ x,
                       double* __restrict__ out) {
    // locals, not captures: the compiler then knows no store to out changes them
    const int n = solution_row.shape[0];
    const int* __restrict__ row = solution_row.data;
    const double* __restrict__ p = (const double*)source.data;
    const double* __restrict__ q = (const double*)target.data;
    const double o[3] = {offset[0], offset[1], offset[2]};
    const double scale_ = scale;
    if (k == 1) {  // one frame: a plain loop over the vertices
        const double t = tt[0], u = 1.0 - t;
        for (int i = 0; i < n; ++i) {
            double* point = out + 3LL * i;
            if (row[i] >= 0) {
                const double* xi = x + 3LL * row[i];
                for (int e = 0; e < 3; ++e) point[e] = scale_ * xi[e] + o[e];
            } else {
                for (int e = 0; e < 3; ++e) point[e] = u * p[3 * i + e] + t * q[3 * i + e];
            }
        }
        return;
    }
    for (int i = 0; i < n; ++i) {
        if (row[i] >= 0) {
            const double* xi = x + 3LL * row[i] * k;
            for (int f = 0; f < k; ++f) {
                double* point = out + 3LL * n * f + 3LL * i;
                for (int e = 0; e < 3; ++e) point[e] = scale_ * xi[3 * f + e] + o[e];
            }
        } else {
            for (int f = 0; f < k; ++f) {
                const double t = tt[f], u = 1.0 - t;
                double* point = out + 3LL * n * f + 3LL * i;
                for (int e = 0; e < 3; ++e) point[e] = u * p[3 * i + e] + t * q[3 * i + e];
            }
        }
    }
    };
    bool paired = false;
#if !defined(__CUDA_ARCH__)
""" + ON_TWO_THREADS_WORKER + r"""
    // two threads (CPU): the second writes the second set of frames (its own
    // solutions, its own frames of the output: a fresh output is paged in by both)
    if (threads == 2 && create != 0) {
        struct Job { decltype(one_set)* run; const double* tt; int k; const double* x; double* out; };
        Job second{&one_set, times_b.data, times_b.shape[0], (const double*)solution_b.data, (double*)points_b.data};
        auto run_job = [](void* p) -> void* {
            const Job* job = (const Job*)p; (*job->run)(job->tt, job->k, job->x, job->out); return nullptr;
        };
        on_two_threads(run_job, &second, [&] {
            one_set(times.data, times.shape[0], (const double*)solution.data, (double*)points_out.data);
        });
        paired = true;
    }
#endif
    if (!paired) one_set(times.data, times.shape[0], (const double*)solution.data, (double*)points_out.data);
"""


@wp.func_native(_SCATTER)
def _scatter(
    times: wp.array(dtype=wp.float64),
    solution: wp.array2d(dtype=wp.vec3d),
    solution_row: wp.array(dtype=wp.int32),
    source: wp.array(dtype=wp.vec3d),
    target: wp.array(dtype=wp.vec3d),
    scale: wp.float64,
    offset: wp.vec3d,
    threads: int,
    create: wp.uint64,
    join: wp.uint64,
    worker: wp.uint64,
    times_b: wp.array(dtype=wp.float64),
    solution_b: wp.array2d(dtype=wp.vec3d),
    points_out: wp.array2d(dtype=wp.vec3d),
    points_b: wp.array2d(dtype=wp.vec3d),
): ...


@wp.kernel(enable_backward=False)
def cpu_scatter_solution_kernel(
    # inputs: as scatter_solution_kernel, every array contiguous
    times: wp.array(dtype=wp.float64),  # (k,)
    solution: wp.array2d(dtype=wp.vec3d),  # (m, k)
    solution_row: wp.array(dtype=wp.int32),  # (n,)
    source: wp.array(dtype=wp.vec3d),  # (n,)
    target: wp.array(dtype=wp.vec3d),  # (n,)
    scale: wp.float64,
    offset: wp.vec3d,
    threads: int,  # 2: the second set (times_b, solution_b -> points_b) on a second POSIX thread; 1: none
    create: wp.uint64,  # address of pthread_create (0: one thread)
    join: wp.uint64,  # address of pthread_join
    worker: wp.uint64,  # the helper thread's control block (0: none)
    times_b: wp.array(dtype=wp.float64),  # (kb,)
    solution_b: wp.array2d(dtype=wp.vec3d),  # (m, kb)
    # outputs
    points_out: wp.array2d(dtype=wp.vec3d),  # (k, n)
    points_b: wp.array2d(dtype=wp.vec3d),  # (kb, n), the second set's (threads 2 only)
):
    """scatter_solution_kernel as one loop (dim 1, CPU); with two threads a
    second POSIX thread writes a second set of frames."""
    _scatter(times, solution, solution_row, source, target, scale, offset, threads, create, join, worker, times_b,
             solution_b, points_out, points_b)
