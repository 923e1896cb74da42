"""Shell-space refinement: edge-length and dihedral-angle residuals, their
Jacobians, and the products and reductions of a damped Gauss-Newton step
solved by conjugate gradients.

Positions ``x`` are (k, n) vec3d in vertex order (normalised coordinates);
vectors of the linear solve are (m, k) vec3d in the ARAP solver's row order,
so the ARAP factor applies to them directly. Every sum runs in a fixed
order (per-row gathers over CSR lists, per-block partial sums): the results
are bitwise the same from run to run, with no atomics.

Residuals (unitless), for a frame at time t:

- edge e = (a, b): ``r_e = sqrt(w_e) (|x_b - x_a| - L_e(t)) / L_e(t)``,
  ``L(t) = (1-t) l0 + t l1``; ``d r_e / d x_b = sqrt(w_e) u / L_e`` (u the unit
  edge vector), ``d r_e / d x_a`` its negative.
- hinge h = (x0, x1, x2, x3) (edge x0 -> x1 as the first face runs it, x2 and
  x3 the faces' third vertices): ``r_h = s_h wrap(theta - Theta_h(t))``,
  ``theta = atan2(((nA x nB) . e) / |e|, nA . nB)``, ``nA = e x (x2 - x0)``,
  ``nB = (x3 - x0) x e``; the gradients of Bridson, Marino & Fedkiw (2003).
"""

import warp as wp

#: Rows (or terms) per partial sum of a reduction.
BLOCK = wp.constant(256)

_PI = wp.constant(wp.float64(3.14159265358979323846))


@wp.func
def wrap_angle(a: wp.float64) -> wp.float64:
    """``a`` moved by a multiple of 2 pi into [-pi, pi)."""
    two_pi = wp.float64(2.0) * _PI
    return a - two_pi * wp.floor((a + _PI) / two_pi)


@wp.func
def refined(t: wp.float64) -> wp.float64:
    """1 for a time the refinement works on (0 < t < 1), else 0: at the ends the
    poses are exact, outside [0, 1] the blended lengths may pass zero, and
    the frame stays the ARAP one (every residual and gradient zero)."""
    if t > wp.float64(0.0) and t < wp.float64(1.0):
        return wp.float64(1.0)
    return wp.float64(0.0)


@wp.func
def rest_length(t: wp.float64, l0: wp.float64, l1: wp.float64) -> wp.float64:
    return (wp.float64(1.0) - t) * l0 + t * l1


@wp.func
def rest_angle(t: wp.float64, theta0: wp.float64, theta1: wp.float64) -> wp.float64:
    return (wp.float64(1.0) - t) * theta0 + t * theta1


@wp.kernel(enable_backward=False)
def edge_terms_kernel(
    # inputs
    times: wp.array(dtype=wp.float64),  # (k,)
    x: wp.array2d(dtype=wp.vec3d),  # (k, n)
    edges: wp.array(dtype=wp.vec2i),  # (e,) (a, b)
    l0: wp.array(dtype=wp.float64),  # (e,)
    l1: wp.array(dtype=wp.float64),  # (e,)
    sqrt_weight: wp.array(dtype=wp.float64),  # (e,)
    edge_term: wp.array2d(dtype=wp.int32),  # (e, 2) place of d r_e / d x_a, d x_b in term_grad_out, -1: fixed
    keep: wp.array(dtype=wp.int32),  # (k,) 1: the frame's terms are there already, left alone
    # outputs
    residual_out: wp.array2d(dtype=wp.float64),  # (e, k)
    grad_out: wp.array2d(dtype=wp.vec3d),  # (e, k) d r_e / d x_b
    term_grad_out: wp.array2d(dtype=wp.vec3d),  # (terms, k) the gradients in the order the rows sum them
):
    """Launched over (e, k)."""
    i, frame = wp.tid()
    if keep[frame] == 1:
        return
    t = times[frame]
    rest = rest_length(t, l0[i], l1[i])
    s = sqrt_weight[i]
    d = x[frame, edges[i][1]] - x[frame, edges[i][0]]
    length = wp.length(d)
    residual = wp.float64(0.0)
    grad = wp.vec3d()
    if refined(t) > wp.float64(0.0):
        residual = s * (length - rest) / rest
        if length > wp.float64(0.0):
            grad = (s / (length * rest)) * d
    residual_out[i, frame] = residual
    grad_out[i, frame] = grad
    if edge_term[i, 0] >= 0:
        term_grad_out[edge_term[i, 0], frame] = -grad
    if edge_term[i, 1] >= 0:
        term_grad_out[edge_term[i, 1], frame] = grad


@wp.kernel(enable_backward=False)
def hinge_terms_kernel(
    # inputs
    times: wp.array(dtype=wp.float64),  # (k,)
    x: wp.array2d(dtype=wp.vec3d),  # (k, n)
    hinge: wp.array(dtype=wp.vec4i),  # (h,) (x0, x1, x2, x3)
    theta0: wp.array(dtype=wp.float64),  # (h,)
    theta1: wp.array(dtype=wp.float64),  # (h,) within pi of theta0
    sqrt_weight: wp.array(dtype=wp.float64),  # (h,) sqrt(bending weight * hinge weight)
    hinge_term: wp.array(dtype=wp.int32),  # (4 h,) place of d r_h / d x_s in term_grad_out, -1: fixed
    keep: wp.array(dtype=wp.int32),  # (k,) 1: the frame's terms are there already, left alone
    # outputs
    residual_out: wp.array2d(dtype=wp.float64),  # (h, k)
    grad_out: wp.array2d(dtype=wp.vec3d),  # (4 h, k) d r_h / d x_s at row 4 h + s
    term_grad_out: wp.array2d(dtype=wp.vec3d),  # (terms, k)
):
    """Launched over (h, k). A hinge with a collapsed face or edge gets a
    zero gradient (its residual is still reported)."""
    i, frame = wp.tid()
    if keep[frame] == 1:
        return
    v = hinge[i]
    x0 = x[frame, v[0]]
    x1 = x[frame, v[1]]
    x2 = x[frame, v[2]]
    x3 = x[frame, v[3]]
    e = x1 - x0
    na = wp.cross(e, x2 - x0)
    nb = wp.cross(x3 - x0, e)
    length = wp.length(e)
    aa = wp.dot(na, na)
    bb = wp.dot(nb, nb)
    s = refined(times[frame]) * sqrt_weight[i]
    theta = wp.float64(0.0)
    if length > wp.float64(0.0):
        theta = wp.atan2(wp.dot(wp.cross(na, nb), e) / length, wp.dot(na, nb))
    residual_out[i, frame] = s * wrap_angle(theta - rest_angle(times[frame], theta0[i], theta1[i]))
    g0 = wp.vec3d()
    g1 = wp.vec3d()
    g2 = wp.vec3d()
    g3 = wp.vec3d()
    if length > wp.float64(0.0) and aa > wp.float64(0.0) and bb > wp.float64(0.0):
        ua = na / aa
        ub = nb / bb
        g2 = -(s * length) * ua
        g3 = -(s * length) * ub
        g0 = -(s / length) * (wp.dot(x2 - x1, e) * ua + wp.dot(x3 - x1, e) * ub)
        g1 = (s / length) * (wp.dot(x2 - x0, e) * ua + wp.dot(x3 - x0, e) * ub)
    grad_out[4 * i, frame] = g0
    grad_out[4 * i + 1, frame] = g1
    grad_out[4 * i + 2, frame] = g2
    grad_out[4 * i + 3, frame] = g3
    for slot in range(4):
        place = hinge_term[4 * i + slot]
        if place >= 0:
            term_grad_out[place, frame] = grad_out[4 * i + slot, frame]


@wp.func
def solver_value(p: wp.array2d(dtype=wp.vec3d), vertex_row: wp.array(dtype=wp.int32), vertex: int,
                 frame: int) -> wp.vec3d:
    """Entry of a solver-order vector at ``vertex`` (0 for a fixed vertex)."""
    row = vertex_row[vertex]
    if row < 0:
        return wp.vec3d()
    return p[row, frame]


@wp.kernel(enable_backward=False)
def jacobian_product_kernel(
    # inputs
    edges: wp.array(dtype=wp.vec2i),  # (e,)
    edge_grad: wp.array2d(dtype=wp.vec3d),  # (e, k)
    hinge: wp.array(dtype=wp.vec4i),  # (h,)
    hinge_grad: wp.array2d(dtype=wp.vec3d),  # (4 h, k)
    vertex_row: wp.array(dtype=wp.int32),  # (n,) row of each vertex in p, -1 fixed
    p: wp.array2d(dtype=wp.vec3d),  # (m, k) in solver order
    # outputs
    jp_out: wp.array2d(dtype=wp.float64),  # (e + h, k) J p, edges first
):
    """``J p`` per term. Launched over (e + h, k)."""
    i, frame = wp.tid()
    n_edges = edges.shape[0]
    if i < n_edges:
        d = solver_value(p, vertex_row, edges[i][1], frame) - solver_value(p, vertex_row, edges[i][0], frame)
        jp_out[i, frame] = wp.dot(edge_grad[i, frame], d)
    else:
        j = i - n_edges
        v = hinge[j]
        acc = wp.float64(0.0)
        for s in range(4):
            acc += wp.dot(hinge_grad[4 * j + s, frame], solver_value(p, vertex_row, v[s], frame))
        jp_out[i, frame] = acc


@wp.kernel(enable_backward=False)
def normal_product_kernel(
    # inputs
    values: wp.array2d(dtype=wp.float64),  # (e + h, k) a value per term (r or J p)
    term_grad: wp.array2d(dtype=wp.vec3d),  # (terms, k) the gradients, row by row
    term_offsets: wp.array(dtype=wp.int32),  # (m + 1,) CSR over the rows
    term_value: wp.array(dtype=wp.int32),  # (terms,) the value each term multiplies (e, or e + h' for hinge h')
    sign: wp.float64,  # the result is sign * J^T values (+ the damping term)
    damping: wp.array(dtype=wp.float64),  # (k,) mu, or empty: no damping term
    h_offsets: wp.array(dtype=wp.int32),  # (m + 1,) H over the same rows (CSR)
    h_columns: wp.array(dtype=wp.int32),
    h_values: wp.array(dtype=wp.float64),
    p: wp.array2d(dtype=wp.vec3d),  # (m, k) the vector the damping term multiplies
    # outputs
    out: wp.array2d(dtype=wp.vec3d),  # (m, k)
):
    """``sign J^T v + mu H p`` per row: each row sums its own terms in a
    fixed order (a gather, no atomics). Launched over (m, k)."""
    row, frame = wp.tid()
    acc = wp.vec3d()
    for q in range(term_offsets[row], term_offsets[row + 1]):
        acc += term_grad[q, frame] * values[term_value[q], frame]
    acc = sign * acc
    if damping.shape[0] > 0:
        hp = wp.vec3d()
        for q in range(h_offsets[row], h_offsets[row + 1]):
            hp += h_values[q] * p[h_columns[q], frame]
        acc += damping[frame] * hp
    out[row, frame] = acc


@wp.kernel(enable_backward=False)
def dot_partial_kernel(
    # inputs
    a: wp.array2d(dtype=wp.vec3d),  # (m, k)
    b: wp.array2d(dtype=wp.vec3d),  # (m, k)
    # outputs
    partial_out: wp.array2d(dtype=wp.float64),  # (k, blocks)
):
    """Per frame and block of BLOCK rows, ``sum a . b``. Launched over (k, blocks)."""
    frame, block = wp.tid()
    start = block * BLOCK
    stop = wp.min(start + BLOCK, a.shape[0])
    acc = wp.float64(0.0)
    for row in range(start, stop):
        acc += wp.dot(a[row, frame], b[row, frame])
    partial_out[frame, block] = acc


@wp.kernel(enable_backward=False)
def square_partial_kernel(
    # inputs
    r: wp.array2d(dtype=wp.float64),  # (count, k)
    # outputs
    partial_out: wp.array2d(dtype=wp.float64),  # (k, blocks)
):
    """Per frame and block of BLOCK rows, ``sum r^2``. Launched over (k, blocks)."""
    frame, block = wp.tid()
    start = block * BLOCK
    stop = wp.min(start + BLOCK, r.shape[0])
    acc = wp.float64(0.0)
    for row in range(start, stop):
        acc += r[row, frame] * r[row, frame]
    partial_out[frame, block] = acc


@wp.kernel(enable_backward=False)
def sum_partials_kernel(
    # inputs
    partial: wp.array2d(dtype=wp.float64),  # (k, blocks)
    # outputs
    total_out: wp.array(dtype=wp.float64),  # (k,)
):
    """Launched over k."""
    frame = wp.tid()
    acc = wp.float64(0.0)
    for block in range(partial.shape[1]):
        acc += partial[frame, block]
    total_out[frame] = acc


@wp.func
def ratio_or_zero(num: wp.float64, den: wp.float64) -> wp.float64:
    if den > wp.float64(0.0):
        return num / den
    return wp.float64(0.0)


@wp.kernel(enable_backward=False)
def cg_step_kernel(
    # inputs
    rz: wp.array(dtype=wp.float64),  # (k,) r . z
    pq: wp.array(dtype=wp.float64),  # (k,) p . A p
    p: wp.array2d(dtype=wp.vec3d),  # (m, k)
    q: wp.array2d(dtype=wp.vec3d),  # (m, k) A p
    # outputs
    step_out: wp.array2d(dtype=wp.vec3d),  # (m, k) += alpha p
    residual_out: wp.array2d(dtype=wp.vec3d),  # (m, k) -= alpha q
    z_out: wp.array2d(dtype=wp.vec3d),  # (m, k) the new residual, to be preconditioned in place
):
    """Launched over (m, k)."""
    row, frame = wp.tid()
    alpha = ratio_or_zero(rz[frame], pq[frame])
    step_out[row, frame] = step_out[row, frame] + alpha * p[row, frame]
    r = residual_out[row, frame] - alpha * q[row, frame]
    residual_out[row, frame] = r
    z_out[row, frame] = r


@wp.kernel(enable_backward=False)
def cg_direction_kernel(
    # inputs
    rz_new: wp.array(dtype=wp.float64),  # (k,)
    rz: wp.array(dtype=wp.float64),  # (k,)
    z: wp.array2d(dtype=wp.vec3d),  # (m, k)
    # outputs
    p_out: wp.array2d(dtype=wp.vec3d),  # (m, k) z + beta p
):
    """Launched over (m, k)."""
    row, frame = wp.tid()
    p_out[row, frame] = z[row, frame] + ratio_or_zero(rz_new[frame], rz[frame]) * p_out[row, frame]


@wp.kernel(enable_backward=False)
def trial_points_kernel(
    # inputs
    x: wp.array2d(dtype=wp.vec3d),  # (k, n)
    step: wp.array2d(dtype=wp.vec3d),  # (m, k) solver order
    vertex_row: wp.array(dtype=wp.int32),  # (n,)
    # outputs
    trial_out: wp.array2d(dtype=wp.vec3d),  # (k, n)
):
    """Launched over (k, n)."""
    frame, i = wp.tid()
    trial_out[frame, i] = x[frame, i] + solver_value(step, vertex_row, i, frame)


@wp.kernel(enable_backward=False)
def accept_points_kernel(
    # inputs
    energy: wp.array(dtype=wp.float64),  # (k,) at x
    trial_energy: wp.array(dtype=wp.float64),  # (k,) at the trial
    trial: wp.array2d(dtype=wp.vec3d),  # (k, n)
    # outputs
    x_out: wp.array2d(dtype=wp.vec3d),  # (k, n) becomes the trial where it lowers the energy
):
    """Launched over (k, n)."""
    frame, i = wp.tid()
    if trial_energy[frame] < energy[frame]:
        x_out[frame, i] = trial[frame, i]


@wp.kernel(enable_backward=False)
def update_damping_kernel(
    # inputs
    trial_energy: wp.array(dtype=wp.float64),  # (k,)
    # outputs
    energy_out: wp.array(dtype=wp.float64),  # (k,) at x: the trial's where the step is taken
    damping_out: wp.array(dtype=wp.float64),  # (k,) halved after a step taken, 4x after one dropped
    keep_out: wp.array(dtype=wp.int32),  # (k,) 1 where the step is taken: the trial's terms are x's
):
    """After accept_points_kernel. Launched over k."""
    frame = wp.tid()
    if trial_energy[frame] < energy_out[frame]:
        damping_out[frame] = wp.float64(0.5) * damping_out[frame]
        energy_out[frame] = trial_energy[frame]
        keep_out[frame] = 1
    else:
        damping_out[frame] = wp.float64(4.0) * damping_out[frame]
        keep_out[frame] = 0


@wp.kernel(enable_backward=False)
def start_kernel(
    # inputs
    damping: wp.float64,
    # outputs
    damping_out: wp.array(dtype=wp.float64),  # (k,)
    keep_out: wp.array(dtype=wp.int32),  # (k,)
):
    """The first mu of every frame, and no terms yet. Launched over k."""
    frame = wp.tid()
    damping_out[frame] = damping
    keep_out[frame] = 0


@wp.kernel(enable_backward=False)
def write_frames_kernel(
    # inputs
    times: wp.array(dtype=wp.float64),  # (k,)
    x: wp.array2d(dtype=wp.vec3d),  # (k, n) normalised coordinates
    source: wp.array(dtype=wp.vec3d),  # (n,) as given
    target: wp.array(dtype=wp.vec3d),  # (n,) as given
    scale: wp.float64,
    offset: wp.vec3d,
    # outputs
    points_out: wp.array2d(dtype=wp.vec3d),  # (k, n) caller's coordinates
):
    """The caller's coordinates; t = 0 and t = 1 give the poses exactly.
    Launched over (k, n)."""
    frame, i = wp.tid()
    t = times[frame]
    if t == wp.float64(0.0):
        points_out[frame, i] = source[i]
    elif t == wp.float64(1.0):
        points_out[frame, i] = target[i]
    else:
        points_out[frame, i] = scale * x[frame, i] + offset


# -- CPU: single-thread native loops ------------------------------------------
#
# Launched with dim 1 on the CPU only (CUDA runs the per-thread kernels
# above); plain C++ over flat pointers, no compiler builtins, so the module
# still compiles for CUDA.

# J^T v and J^T J p + mu H p in one pass over the terms: one thread adds each
# term's share to its vertices in term order (edges, then hinges), so the
# sums are in a fixed order without the per-row lists the parallel gather
# needs (and the gradients are read once, front to back).
_GAUSS_NEWTON_PRODUCT = r"""
    const int m = out.shape[0];
    const int k = out.shape[1];
    const int n_edges = edges.shape[0];
    const int n_hinges = hinge.shape[0];
    const int* __restrict__ ev = (const int*)edges.data;
    const int* __restrict__ hv = (const int*)hinge.data;
    const double* __restrict__ eg = (const double*)edge_grad.data;
    const double* __restrict__ hg = (const double*)hinge_grad.data;
    const int* __restrict__ vr = vertex_row.data;
    const double* __restrict__ val = values.data;
    const double* __restrict__ pp = (const double*)p.data;
    double* __restrict__ o = (double*)out.data;
    for (long long e = 0; e < 3LL * m * k; ++e) o[e] = 0.0;
    // v = g . p (or the given value), then out += c g, at the term's free vertices (row r >= 0)
    for (long long i = 0; i < n_edges; ++i) {
        const int ra = vr[ev[2 * i]], rb = vr[ev[2 * i + 1]];
        for (int f = 0; f < k; ++f) {
            const double* g = eg + 3 * (i * k + f);
            double v;
            if (use_p) {
                double d0 = 0.0, d1 = 0.0, d2 = 0.0;
                if (rb >= 0) {
                    const double* pb = pp + 3 * ((long long)rb * k + f);
                    d0 = pb[0]; d1 = pb[1]; d2 = pb[2];
                }
                if (ra >= 0) {
                    const double* pa = pp + 3 * ((long long)ra * k + f);
                    d0 -= pa[0]; d1 -= pa[1]; d2 -= pa[2];
                }
                v = g[0] * d0 + g[1] * d1 + g[2] * d2;
            } else {
                v = val[i * k + f];
            }
            const double c = sign * v;
            if (ra >= 0) {
                double* dst = o + 3 * ((long long)ra * k + f);
                dst[0] -= c * g[0]; dst[1] -= c * g[1]; dst[2] -= c * g[2];
            }
            if (rb >= 0) {
                double* dst = o + 3 * ((long long)rb * k + f);
                dst[0] += c * g[0]; dst[1] += c * g[1]; dst[2] += c * g[2];
            }
        }
    }
    for (long long j = 0; j < n_hinges; ++j) {
        int r[4];
        for (int s = 0; s < 4; ++s) r[s] = vr[hv[4 * j + s]];
        for (int f = 0; f < k; ++f) {
            const double* g = hg + 3 * (4 * j * k + f);
            double v = 0.0;
            if (use_p) {
                for (int s = 0; s < 4; ++s) {
                    if (r[s] < 0) continue;
                    const double* ps = pp + 3 * ((long long)r[s] * k + f);
                    const double* gs = g + 3 * s * k;
                    v += gs[0] * ps[0] + gs[1] * ps[1] + gs[2] * ps[2];
                }
            } else {
                v = val[(n_edges + j) * k + f];
            }
            const double c = sign * v;
            for (int s = 0; s < 4; ++s) {
                if (r[s] < 0) continue;
                const double* gs = g + 3 * s * k;
                double* dst = o + 3 * ((long long)r[s] * k + f);
                dst[0] += c * gs[0]; dst[1] += c * gs[1]; dst[2] += c * gs[2];
            }
        }
    }
    if (damping.shape[0] > 0) {
        const int* __restrict__ ho = h_offsets.data;
        const int* __restrict__ hc = h_columns.data;
        const double* __restrict__ hvals = h_values.data;
        for (int row = 0; row < m; ++row) {
            for (int f = 0; f < k; ++f) {
                double h0 = 0.0, h1 = 0.0, h2 = 0.0;
                for (int q = ho[row]; q < ho[row + 1]; ++q) {
                    const double* pc = pp + 3 * ((long long)hc[q] * k + f);
                    h0 += hvals[q] * pc[0];
                    h1 += hvals[q] * pc[1];
                    h2 += hvals[q] * pc[2];
                }
                double* dst = o + 3 * ((long long)row * k + f);
                const double mu = damping.data[f];
                dst[0] += mu * h0;
                dst[1] += mu * h1;
                dst[2] += mu * h2;
            }
        }
    }
"""


@wp.func_native(_GAUSS_NEWTON_PRODUCT)
def _gauss_newton_product(
    edges: wp.array(dtype=wp.vec2i),
    edge_grad: wp.array2d(dtype=wp.vec3d),
    hinge: wp.array(dtype=wp.vec4i),
    hinge_grad: wp.array2d(dtype=wp.vec3d),
    vertex_row: wp.array(dtype=wp.int32),
    values: wp.array2d(dtype=wp.float64),
    use_p: wp.int32,
    sign: wp.float64,
    damping: wp.array(dtype=wp.float64),
    h_offsets: wp.array(dtype=wp.int32),
    h_columns: wp.array(dtype=wp.int32),
    h_values: wp.array(dtype=wp.float64),
    p: wp.array2d(dtype=wp.vec3d),
    out: wp.array2d(dtype=wp.vec3d),
): ...


@wp.kernel(enable_backward=False)
def cpu_gauss_newton_product_kernel(
    # inputs, every array contiguous
    edges: wp.array(dtype=wp.vec2i),  # (e,)
    edge_grad: wp.array2d(dtype=wp.vec3d),  # (e, k)
    hinge: wp.array(dtype=wp.vec4i),  # (h,)
    hinge_grad: wp.array2d(dtype=wp.vec3d),  # (4 h, k)
    vertex_row: wp.array(dtype=wp.int32),  # (n,) row of each vertex in p and out, -1 fixed
    values: wp.array2d(dtype=wp.float64),  # (e + h, k) the values v (read when use_p is 0)
    use_p: wp.int32,  # 1: v = J p
    sign: wp.float64,
    damping: wp.array(dtype=wp.float64),  # (k,) mu, or empty: no damping term
    h_offsets: wp.array(dtype=wp.int32),  # (m + 1,) H over the rows (CSR)
    h_columns: wp.array(dtype=wp.int32),
    h_values: wp.array(dtype=wp.float64),
    p: wp.array2d(dtype=wp.vec3d),  # (m, k)
    # outputs
    out: wp.array2d(dtype=wp.vec3d),  # (m, k) sign J^T v + mu H p
):
    """jacobian_product_kernel and normal_product_kernel as one loop (dim 1, CPU)."""
    _gauss_newton_product(edges, edge_grad, hinge, hinge_grad, vertex_row, values, use_p, sign, damping, h_offsets,
                          h_columns, h_values, p, out)


@wp.kernel(enable_backward=False)
def permute_kernel(
    # inputs
    source: wp.array2d(dtype=wp.vec3d),  # (m, k)
    index: wp.array(dtype=wp.int32),  # (m,) the row of source that each row of out takes
    # outputs
    out: wp.array2d(dtype=wp.vec3d),  # (m, k), not source
):
    """Launched over (m, k)."""
    row, frame = wp.tid()
    out[row, frame] = source[index[row], frame]


_PERMUTE = r"""
    const int m = out.shape[0];
    const int k = out.shape[1];
    const double* __restrict__ src = (const double*)source.data;
    const int* __restrict__ ix = index.data;
    double* __restrict__ o = (double*)out.data;
    for (long long row = 0; row < m; ++row) {
        const double* in = src + 3LL * ix[row] * k;
        for (int e = 0; e < 3 * k; ++e) o[3 * row * k + e] = in[e];
    }
"""


@wp.func_native(_PERMUTE)
def _permute(source: wp.array2d(dtype=wp.vec3d), index: wp.array(dtype=wp.int32), out: wp.array2d(dtype=wp.vec3d)):
    ...


@wp.kernel(enable_backward=False)
def cpu_permute_kernel(
    # inputs: as permute_kernel, every array contiguous
    source: wp.array2d(dtype=wp.vec3d),  # (m, k)
    index: wp.array(dtype=wp.int32),  # (m,)
    # outputs
    out: wp.array2d(dtype=wp.vec3d),  # (m, k)
):
    """permute_kernel as one loop (dim 1, CPU)."""
    _permute(source, index, out)


# The residuals (and gradients) of every edge and hinge, as one loop each.
# Shared C++ pieces: the hinge angle and the wrap into [-pi, pi), as in
# dihedral_angle and wrap_angle above.
_HINGE_ANGLE = r"""
    const double two_pi = 6.28318530717958647692;
    const double pi = 3.14159265358979323846;
    auto wrap = [=](double a) { return a - two_pi * floor((a + pi) / two_pi); };
    auto sub = [](const double* a, const double* b, double* out) {
        out[0] = a[0] - b[0]; out[1] = a[1] - b[1]; out[2] = a[2] - b[2];
    };
    auto cross = [](const double* a, const double* b, double* out) {
        out[0] = a[1] * b[2] - a[2] * b[1]; out[1] = a[2] * b[0] - a[0] * b[2]; out[2] = a[0] * b[1] - a[1] * b[0];
    };
    auto dot = [](const double* a, const double* b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; };
    auto refined = [](double t) { return (t > 0.0 && t < 1.0) ? 1.0 : 0.0; };  // as refined() above
"""

_TERMS = _HINGE_ANGLE + r"""
    const int n_edges = edges.shape[0];
    const int n_hinges = hinge.shape[0];
    const int k = times.shape[0];
    const int n = x.shape[1];
    const double* __restrict__ tt = times.data;
    const double* __restrict__ xx = (const double*)x.data;
    const int* __restrict__ ev = (const int*)edges.data;
    const int* __restrict__ hv = (const int*)hinge.data;
    const int* __restrict__ et = edge_term.data;
    const int* __restrict__ ht = hinge_term.data;
    double* __restrict__ res = residual_out.data;
    double* __restrict__ eg = (double*)edge_grad_out.data;
    double* __restrict__ hg = (double*)hinge_grad_out.data;
    double* __restrict__ tg = (double*)term_grad_out.data;
    const bool with_terms = term_grad_out.shape[0] > 0;
    for (int f = 0; f < k; ++f) {
        if (keep.data[f] == 1) continue;
        const double t = tt[f], u = 1.0 - t, on = refined(t);
        const double* xf = xx + 3LL * n * f;
        for (long long i = 0; i < n_edges; ++i) {
            const double rest = u * l0.data[i] + t * l1.data[i];
            double d[3];
            sub(xf + 3 * ev[2 * i + 1], xf + 3 * ev[2 * i], d);
            const double length = sqrt(dot(d, d));
            const double s = edge_sqrt_weight.data[i];
            res[i * k + f] = on > 0.0 ? s * (length - rest) / rest : 0.0;
            const double c = (on > 0.0 && length > 0.0) ? s / (length * rest) : 0.0;
            double* g = eg + 3 * (i * k + f);
            for (int e = 0; e < 3; ++e) g[e] = c * d[e];
            if (with_terms && et[2 * i] >= 0) {
                double* o = tg + 3 * ((long long)et[2 * i] * k + f);
                for (int e = 0; e < 3; ++e) o[e] = -g[e];
            }
            if (with_terms && et[2 * i + 1] >= 0) {
                double* o = tg + 3 * ((long long)et[2 * i + 1] * k + f);
                for (int e = 0; e < 3; ++e) o[e] = g[e];
            }
        }
        for (long long j = 0; j < n_hinges; ++j) {
            const double* x0 = xf + 3 * hv[4 * j];
            const double* x1 = xf + 3 * hv[4 * j + 1];
            const double* x2 = xf + 3 * hv[4 * j + 2];
            const double* x3 = xf + 3 * hv[4 * j + 3];
            double e[3], a[3], b[3], na[3], nb[3], c[3];
            sub(x1, x0, e);
            sub(x2, x0, a);
            sub(x3, x0, b);
            cross(e, a, na);
            cross(b, e, nb);
            const double length = sqrt(dot(e, e));
            const double aa = dot(na, na), bb = dot(nb, nb);
            const double s = on * hinge_sqrt_weight.data[j];
            double theta = 0.0;
            if (length > 0.0) {
                cross(na, nb, c);
                theta = atan2(dot(c, e) / length, dot(na, nb));
            }
            res[(n_edges + j) * k + f] = s * wrap(theta - (u * theta0.data[j] + t * theta1.data[j]));
            double g[4][3] = {{0.0, 0.0, 0.0}, {0.0, 0.0, 0.0}, {0.0, 0.0, 0.0}, {0.0, 0.0, 0.0}};
            if (length > 0.0 && aa > 0.0 && bb > 0.0) {
                double d21[3], d31[3];
                sub(x2, x1, d21);
                sub(x3, x1, d31);
                const double c21 = dot(d21, e), c31 = dot(d31, e), c20 = dot(a, e), c30 = dot(b, e);
                for (int q = 0; q < 3; ++q) {
                    const double ua = na[q] / aa, ub = nb[q] / bb;
                    g[2][q] = -(s * length) * ua;
                    g[3][q] = -(s * length) * ub;
                    g[0][q] = -(s / length) * (c21 * ua + c31 * ub);
                    g[1][q] = (s / length) * (c20 * ua + c30 * ub);
                }
            }
            for (int slot = 0; slot < 4; ++slot) {
                double* o = hg + 3 * ((4 * j + slot) * k + f);
                for (int q = 0; q < 3; ++q) o[q] = g[slot][q];
                const int place = with_terms ? ht[4 * j + slot] : -1;
                if (place >= 0) {
                    double* p = tg + 3 * ((long long)place * k + f);
                    for (int q = 0; q < 3; ++q) p[q] = g[slot][q];
                }
            }
        }
    }
"""


@wp.func_native(_TERMS)
def _terms(
    times: wp.array(dtype=wp.float64),
    x: wp.array2d(dtype=wp.vec3d),
    edges: wp.array(dtype=wp.vec2i),
    l0: wp.array(dtype=wp.float64),
    l1: wp.array(dtype=wp.float64),
    edge_sqrt_weight: wp.array(dtype=wp.float64),
    edge_term: wp.array2d(dtype=wp.int32),
    hinge: wp.array(dtype=wp.vec4i),
    theta0: wp.array(dtype=wp.float64),
    theta1: wp.array(dtype=wp.float64),
    hinge_sqrt_weight: wp.array(dtype=wp.float64),
    hinge_term: wp.array(dtype=wp.int32),
    keep: wp.array(dtype=wp.int32),
    residual_out: wp.array2d(dtype=wp.float64),
    edge_grad_out: wp.array2d(dtype=wp.vec3d),
    hinge_grad_out: wp.array2d(dtype=wp.vec3d),
    term_grad_out: wp.array2d(dtype=wp.vec3d),
): ...


@wp.kernel(enable_backward=False)
def cpu_terms_kernel(
    # inputs: as edge_terms_kernel and hinge_terms_kernel, every array contiguous
    times: wp.array(dtype=wp.float64),  # (k,)
    x: wp.array2d(dtype=wp.vec3d),  # (k, n)
    edges: wp.array(dtype=wp.vec2i),  # (e,)
    l0: wp.array(dtype=wp.float64),  # (e,)
    l1: wp.array(dtype=wp.float64),  # (e,)
    edge_sqrt_weight: wp.array(dtype=wp.float64),  # (e,)
    edge_term: wp.array2d(dtype=wp.int32),  # (e, 2)
    hinge: wp.array(dtype=wp.vec4i),  # (h,)
    theta0: wp.array(dtype=wp.float64),  # (h,)
    theta1: wp.array(dtype=wp.float64),  # (h,)
    hinge_sqrt_weight: wp.array(dtype=wp.float64),  # (h,)
    hinge_term: wp.array(dtype=wp.int32),  # (4 h,)
    keep: wp.array(dtype=wp.int32),  # (k,)
    # outputs
    residual_out: wp.array2d(dtype=wp.float64),  # (e + h, k)
    edge_grad_out: wp.array2d(dtype=wp.vec3d),  # (e, k)
    hinge_grad_out: wp.array2d(dtype=wp.vec3d),  # (4 h, k)
    term_grad_out: wp.array2d(dtype=wp.vec3d),  # (terms, k), or empty (0, k): not written
):
    """edge_terms_kernel and hinge_terms_kernel as one loop (dim 1, CPU)."""
    _terms(times, x, edges, l0, l1, edge_sqrt_weight, edge_term, hinge, theta0, theta1, hinge_sqrt_weight, hinge_term,
           keep, residual_out, edge_grad_out, hinge_grad_out, term_grad_out)
