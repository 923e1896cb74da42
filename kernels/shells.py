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
def edge_residual(x: wp.array2d(dtype=wp.vec3d), frame: int, a: int, b: int, rest: wp.float64,
                  sqrt_weight: wp.float64) -> wp.float64:
    d = x[frame, b] - x[frame, a]
    return sqrt_weight * (wp.length(d) - rest) / rest


@wp.func
def dihedral_angle(x0: wp.vec3d, x1: wp.vec3d, x2: wp.vec3d, x3: wp.vec3d) -> wp.float64:
    """Signed turning angle at the hinge x0 -> x1 (0 where flat), radians."""
    e = x1 - x0
    na = wp.cross(e, x2 - x0)
    nb = wp.cross(x3 - x0, e)
    return wp.atan2(wp.dot(wp.cross(na, nb), e) / wp.length(e), wp.dot(na, nb))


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
    # outputs
    residual_out: wp.array2d(dtype=wp.float64),  # (e, k)
    grad_out: wp.array2d(dtype=wp.vec3d),  # (e, k) d r_e / d x_b
):
    """Launched over (e, k)."""
    i, frame = wp.tid()
    rest = rest_length(times[frame], l0[i], l1[i])
    d = x[frame, edges[i][1]] - x[frame, edges[i][0]]
    length = wp.length(d)
    residual_out[i, frame] = sqrt_weight[i] * (length - rest) / rest
    grad = wp.vec3d()
    if length > wp.float64(0.0):
        grad = (sqrt_weight[i] / (length * rest)) * d
    grad_out[i, frame] = grad


@wp.kernel(enable_backward=False)
def hinge_terms_kernel(
    # inputs
    times: wp.array(dtype=wp.float64),  # (k,)
    x: wp.array2d(dtype=wp.vec3d),  # (k, n)
    hinge: wp.array(dtype=wp.vec4i),  # (h,) (x0, x1, x2, x3)
    theta0: wp.array(dtype=wp.float64),  # (h,)
    theta1: wp.array(dtype=wp.float64),  # (h,) within pi of theta0
    sqrt_weight: wp.array(dtype=wp.float64),  # (h,) sqrt(bending weight * hinge weight)
    # outputs
    residual_out: wp.array2d(dtype=wp.float64),  # (h, k)
    grad_out: wp.array2d(dtype=wp.vec3d),  # (4 h, k) d r_h / d x_s at row 4 h + s
):
    """Launched over (h, k). A hinge with a collapsed face or edge gets a
    zero gradient (its residual is still reported)."""
    i, frame = wp.tid()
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
    s = sqrt_weight[i]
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


@wp.kernel(enable_backward=False)
def trial_residuals_kernel(
    # inputs
    times: wp.array(dtype=wp.float64),  # (k,)
    x: wp.array2d(dtype=wp.vec3d),  # (k, n)
    edges: wp.array(dtype=wp.vec2i),  # (e,)
    l0: wp.array(dtype=wp.float64),  # (e,)
    l1: wp.array(dtype=wp.float64),  # (e,)
    edge_sqrt_weight: wp.array(dtype=wp.float64),  # (e,)
    hinge: wp.array(dtype=wp.vec4i),  # (h,)
    theta0: wp.array(dtype=wp.float64),  # (h,)
    theta1: wp.array(dtype=wp.float64),  # (h,)
    hinge_sqrt_weight: wp.array(dtype=wp.float64),  # (h,)
    # outputs
    residual_out: wp.array2d(dtype=wp.float64),  # (e + h, k) edges first
):
    """The residuals alone (no Jacobian), for the energy of a trial step.
    Launched over (e + h, k)."""
    i, frame = wp.tid()
    t = times[frame]
    n_edges = edges.shape[0]
    if i < n_edges:
        residual_out[i, frame] = edge_residual(x, frame, edges[i][0], edges[i][1], rest_length(t, l0[i], l1[i]),
                                               edge_sqrt_weight[i])
    else:
        j = i - n_edges
        v = hinge[j]
        theta = wp.float64(0.0)
        if wp.length(x[frame, v[1]] - x[frame, v[0]]) > wp.float64(0.0):
            theta = dihedral_angle(x[frame, v[0]], x[frame, v[1]], x[frame, v[2]], x[frame, v[3]])
        residual_out[i, frame] = hinge_sqrt_weight[j] * wrap_angle(theta - rest_angle(t, theta0[j], theta1[j]))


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
    vertex_row: wp.array(dtype=wp.int32),  # (n,) solver row of each vertex, -1 fixed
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
    edge_grad: wp.array2d(dtype=wp.vec3d),  # (e, k)
    hinge_grad: wp.array2d(dtype=wp.vec3d),  # (4 h, k)
    term_offsets: wp.array(dtype=wp.int32),  # (m + 1,) CSR over solver rows
    terms: wp.array(dtype=wp.int32),  # 2 e' + 1 for an edge e' ending at the row's vertex, 2 e' for one starting
                                      # there; -(4 h' + s) - 1 for slot s of hinge h'
    sign: wp.float64,  # the result is sign * J^T values (+ the damping term)
    damping: wp.array(dtype=wp.float64),  # (k,) mu, or empty: no damping term
    h_offsets: wp.array(dtype=wp.int32),  # (m + 1,) H in solver order (CSR)
    h_columns: wp.array(dtype=wp.int32),
    h_values: wp.array(dtype=wp.float64),
    p: wp.array2d(dtype=wp.vec3d),  # (m, k) the vector the damping term multiplies
    # outputs
    out: wp.array2d(dtype=wp.vec3d),  # (m, k)
):
    """``sign J^T v + mu H p`` per solver row: each row sums its own terms in a
    fixed order (a gather, no atomics). Launched over (m, k)."""
    row, frame = wp.tid()
    n_edges = edge_grad.shape[0]
    acc = wp.vec3d()
    for q in range(term_offsets[row], term_offsets[row + 1]):
        code = terms[q]
        if code >= 0:
            e = code // 2
            g = edge_grad[e, frame] * values[e, frame]
            if code % 2 == 1:
                acc += g
            else:
                acc -= g
        else:
            slot = -code - 1
            acc += hinge_grad[slot, frame] * values[n_edges + slot // 4, frame]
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
    energy: wp.array(dtype=wp.float64),  # (k,)
    trial_energy: wp.array(dtype=wp.float64),  # (k,)
    # outputs
    damping_out: wp.array(dtype=wp.float64),  # (k,) halved after a step taken, 4x after one dropped
):
    """Launched over k."""
    frame = wp.tid()
    if trial_energy[frame] < energy[frame]:
        damping_out[frame] = wp.float64(0.5) * damping_out[frame]
    else:
        damping_out[frame] = wp.float64(4.0) * damping_out[frame]


@wp.kernel(enable_backward=False)
def fill_kernel(
    # inputs
    value: wp.float64,
    # outputs
    out: wp.array(dtype=wp.float64),  # (k,)
):
    out[wp.tid()] = value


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
