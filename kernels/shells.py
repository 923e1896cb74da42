"""Shell-space refinement: edge-length and dihedral-angle residuals, their
Jacobians, and the products and reductions of a damped Gauss-Newton step
solved by conjugate gradients.

Positions ``x`` are (k, n) vec3d in vertex order (normalised coordinates);
vectors of the linear solve are (m, k) vec3d in the ARAP solver's row order,
so the ARAP factor applies to them directly. Every sum runs in a fixed
order (per-row gathers over CSR lists, tile sums over fixed chunks of rows):
the results are bitwise the same from run to run, with no atomics.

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

#: Rows (or terms, triangles) per partial sum of a reduction: one block of REDUCE_THREADS threads on CUDA
#: sums them, a thread every REDUCE_THREADS-th (one thread on Warp's CPU backend), then one block a frame
#: sums the partials (not one thread over every partial). Not tuned on a GPU yet.
CHUNK = wp.constant(1024)
REDUCE_THREADS = 256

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
    full: int,  # 0: the residuals only (the last trial's, for its energy)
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
    if full == 0:
        return
    grad_out[i, frame] = grad
    if edge_term[i, 0] >= 0:
        term_grad_out[edge_term[i, 0], frame] = -grad
    if edge_term[i, 1] >= 0:
        term_grad_out[edge_term[i, 1], frame] = grad


@wp.func
def place_gradient(term_grad_out: wp.array2d(dtype=wp.vec3d), place: int, frame: int, g: wp.vec3d):
    """A gradient into its place in the rows' order (-1: a fixed vertex's, dropped)."""
    if place >= 0:
        term_grad_out[place, frame] = g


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
    full: int,  # 0: the residuals only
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
    if full == 0:
        return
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
    # from the registers, not read back from grad_out
    place_gradient(term_grad_out, hinge_term[4 * i], frame, g0)
    place_gradient(term_grad_out, hinge_term[4 * i + 1], frame, g1)
    place_gradient(term_grad_out, hinge_term[4 * i + 2], frame, g2)
    place_gradient(term_grad_out, hinge_term[4 * i + 3], frame, g3)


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


@wp.func
def row_sums(values: wp.array2d(dtype=wp.float64), term_grad: wp.array2d(dtype=wp.vec3d),
             term_offsets: wp.array(dtype=wp.int32), term_value: wp.array(dtype=wp.int32),
             h_offsets: wp.array(dtype=wp.int32), h_columns: wp.array(dtype=wp.int32),
             h_values: wp.array(dtype=wp.float64), p: wp.array2d(dtype=wp.vec3d), damped: int, row: int, frame: int,
             first: int, step: int):
    """A row's ``sum term_grad * value`` and ``(H p)_row`` (0 unless ``damped``), over the entries
    ``first``, ``first + step``, ... of its lists, in order."""
    acc = wp.vec3d()
    q = term_offsets[row] + first
    while q < term_offsets[row + 1]:
        acc += term_grad[q, frame] * values[term_value[q], frame]
        q += step
    hp = wp.vec3d()
    if damped != 0:
        q = h_offsets[row] + first
        while q < h_offsets[row + 1]:
            hp += h_values[q] * p[h_columns[q], frame]
            q += step
    return acc, hp


@wp.func
def normal_row(acc: wp.vec3d, hp: wp.vec3d, values: wp.array2d(dtype=wp.float64), sign: wp.float64,
               damping: wp.array(dtype=wp.float64), volume_grad: wp.array2d(dtype=wp.vec3d), row: int,
               frame: int) -> wp.vec3d:
    """``sign (J^T v)_row + mu (H p)_row`` from the row's sums, with the volume row's share."""
    if volume_grad.shape[0] > 0:
        acc += values[values.shape[0] - 1, frame] * volume_grad[row, frame]
    acc = sign * acc
    if damping.shape[0] > 0:
        acc += damping[frame] * hp
    return acc


@wp.func
def heavy_row(term_offsets: wp.array(dtype=wp.int32), h_offsets: wp.array(dtype=wp.int32), row: int,
              heavy: int) -> int:
    """1 where a row has more than ``heavy`` entries in its lists (``heavy_normal_product_kernel``'s)."""
    count = term_offsets[row + 1] - term_offsets[row] + h_offsets[row + 1] - h_offsets[row]
    if count > heavy:
        return 1
    return 0


@wp.kernel(enable_backward=False)
def normal_product_kernel(
    # inputs
    values: wp.array2d(dtype=wp.float64),  # (e + h (+ 1), k) a value per term (r or J p), then the volume's
    term_grad: wp.array2d(dtype=wp.vec3d),  # (terms, k) the gradients, row by row
    term_offsets: wp.array(dtype=wp.int32),  # (m + 1,) CSR over the rows
    term_value: wp.array(dtype=wp.int32),  # (terms,) the value each term multiplies (e, or e + h' for hinge h')
    sign: wp.float64,  # the result is sign * J^T values (+ the damping term)
    damping: wp.array(dtype=wp.float64),  # (k,) mu, or empty: no damping term
    h_offsets: wp.array(dtype=wp.int32),  # (m + 1,) H over the same rows (CSR)
    h_columns: wp.array(dtype=wp.int32),
    h_values: wp.array(dtype=wp.float64),
    p: wp.array2d(dtype=wp.vec3d),  # (m, k) the vector the damping term multiplies
    volume_grad: wp.array2d(dtype=wp.vec3d),  # (m, k) the volume row of J (its value: the last of values), or (0, k)
    heavy: int,  # rows with more entries than this are left to heavy_normal_product_kernel
    # outputs
    out: wp.array2d(dtype=wp.vec3d),  # (m, k)
):
    """``sign J^T v + mu H p`` per row: each row sums its own terms in a
    fixed order (a gather, no atomics). Launched over (m, k)."""
    row, frame = wp.tid()
    if heavy_row(term_offsets, h_offsets, row, heavy) == 1:
        return
    acc, hp = row_sums(values, term_grad, term_offsets, term_value, h_offsets, h_columns, h_values, p,
                       damping.shape[0], row, frame, 0, 1)
    out[row, frame] = normal_row(acc, hp, values, sign, damping, volume_grad, row, frame)


@wp.kernel(enable_backward=False)
def heavy_normal_product_kernel(
    # inputs: as normal_product_kernel's
    values: wp.array2d(dtype=wp.float64),
    term_grad: wp.array2d(dtype=wp.vec3d),
    term_offsets: wp.array(dtype=wp.int32),
    term_value: wp.array(dtype=wp.int32),
    sign: wp.float64,
    damping: wp.array(dtype=wp.float64),
    h_offsets: wp.array(dtype=wp.int32),
    h_columns: wp.array(dtype=wp.int32),
    h_values: wp.array(dtype=wp.float64),
    p: wp.array2d(dtype=wp.vec3d),
    volume_grad: wp.array2d(dtype=wp.vec3d),
    heavy_rows: wp.array(dtype=wp.int32),  # (r,) the rows normal_product_kernel leaves out
    # outputs
    out: wp.array2d(dtype=wp.vec3d),  # (m, k)
):
    """normal_product_kernel's rows of many entries (a fan's centre: hundreds), a block of threads per row
    (one thread walking them would keep the whole launch waiting). Launched tiled over (r, k)."""
    i, frame, lane = wp.tid()
    row = heavy_rows[i]
    acc, hp = row_sums(values, term_grad, term_offsets, term_value, h_offsets, h_columns, h_values, p,
                       damping.shape[0], row, frame, lane, wp.block_dim())
    acc = wp.tile_sum(wp.tile(acc, preserve_type=True))[0]
    hp = wp.tile_sum(wp.tile(hp, preserve_type=True))[0]
    if lane == 0:
        out[row, frame] = normal_row(acc, hp, values, sign, damping, volume_grad, row, frame)


@wp.func
def block_total(acc: wp.float64) -> wp.float64:
    """The sum of ``acc`` over the threads of this block (a tile reduction, in a fixed order: deterministic).
    Every thread of the block must call it."""
    return wp.tile_sum(wp.tile(acc))[0]


@wp.kernel(enable_backward=False)
def dot_blocks_kernel(
    # inputs
    a: wp.array2d(dtype=wp.vec3d),  # (count, k)
    b: wp.array2d(dtype=wp.vec3d),  # (count, k)
    # outputs
    partial_out: wp.array2d(dtype=wp.float64),  # (k, blocks) blocks = ceil(count / CHUNK)
):
    """Per frame and chunk of CHUNK rows, ``sum a . b``; the block's threads take every block_dim-th row
    (coalesced). Launched tiled over (k, blocks)."""
    frame, block, lane = wp.tid()
    start = block * CHUNK
    stop = wp.min(start + CHUNK, a.shape[0])
    acc = wp.float64(0.0)
    row = start + lane
    while row < stop:
        acc += wp.dot(a[row, frame], b[row, frame])
        row += wp.block_dim()
    total = block_total(acc)
    if lane == 0:
        partial_out[frame, block] = total


@wp.kernel(enable_backward=False)
def square_blocks_kernel(
    # inputs
    r: wp.array2d(dtype=wp.float64),  # (count, k)
    # outputs
    partial_out: wp.array2d(dtype=wp.float64),  # (k, blocks) blocks = ceil(count / CHUNK)
):
    """Per frame and chunk of CHUNK rows, ``sum r^2``. Launched tiled over (k, blocks)."""
    frame, block, lane = wp.tid()
    start = block * CHUNK
    stop = wp.min(start + CHUNK, r.shape[0])
    acc = wp.float64(0.0)
    row = start + lane
    while row < stop:
        acc += r[row, frame] * r[row, frame]
        row += wp.block_dim()
    total = block_total(acc)
    if lane == 0:
        partial_out[frame, block] = total


@wp.func
def partials_total(partial: wp.array2d(dtype=wp.float64), frame: int, lane: int) -> wp.float64:
    """The sum of row ``frame`` of ``partial`` over this block's threads (every thread must call it)."""
    acc = wp.float64(0.0)
    block = lane
    while block < partial.shape[1]:
        acc += partial[frame, block]
        block += wp.block_dim()
    return block_total(acc)


@wp.kernel(enable_backward=False)
def sum_partials_kernel(
    # inputs
    partial: wp.array2d(dtype=wp.float64),  # (k, blocks)
    # outputs
    total_out: wp.array(dtype=wp.float64),  # (k,)
):
    """Launched tiled over k (a block per frame)."""
    frame, lane = wp.tid()
    total = partials_total(partial, frame, lane)
    if lane == 0:
        total_out[frame] = total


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
def block_inverse_kernel(
    # inputs
    term_grad: wp.array2d(dtype=wp.vec3d),  # (terms, k) the gradients, row by row
    term_offsets: wp.array(dtype=wp.int32),  # (m + 1,) CSR over the rows
    h_diagonal: wp.array(dtype=wp.float64),  # (m,) H_ii
    damping: wp.array(dtype=wp.float64),  # (k,) mu
    # outputs
    inverse_out: wp.array2d(dtype=wp.mat33d),  # (m, k) (the row's 3 x 3 block of J^T J + mu H_ii I)^-1
):
    """The block-Jacobi part of the preconditioner (edges and hinges; no volume row). Launched over (m, k)."""
    row, frame = wp.tid()
    block = wp.mat33d()
    for term in range(term_offsets[row], term_offsets[row + 1]):
        g = term_grad[term, frame]
        block += wp.outer(g, g)
    d = damping[frame] * h_diagonal[row]
    block += wp.mat33d(d, wp.float64(0.0), wp.float64(0.0), wp.float64(0.0), d, wp.float64(0.0), wp.float64(0.0),
                       wp.float64(0.0), d)
    inverse_out[row, frame] = wp.inverse(block)


@wp.kernel(enable_backward=False)
def jacobi_scale_kernel(
    # inputs
    block_trace: wp.array(dtype=wp.float64),  # (k,) the traces of the blocks of J^T J, summed
    damping: wp.array(dtype=wp.float64),  # (k,) mu
    h_trace: wp.float64,  # 3 sum H_ii
    jacobi: wp.float64,  # the block part's weight
    # outputs
    scale_out: wp.array(dtype=wp.float64),  # (k,) jacobi trace(D) / trace(H): H^-1 and D^-1 on one scale
):
    """Launched over k."""
    frame = wp.tid()
    scale_out[frame] = jacobi * ratio_or_zero(block_trace[frame] + damping[frame] * h_trace, h_trace)


@wp.kernel(enable_backward=False)
def jacobi_add_kernel(
    # inputs
    inverse: wp.array2d(dtype=wp.mat33d),  # (m, k) from block_inverse_kernel
    scale: wp.array(dtype=wp.float64),  # (k,) from jacobi_scale_kernel
    residual: wp.array2d(dtype=wp.vec3d),  # (m, k) r
    # in: H^-1 r; out: H^-1 r + scale D^-1 r
    z_out: wp.array2d(dtype=wp.vec3d),  # (m, k)
):
    """Launched over (m, k)."""
    row, frame = wp.tid()
    z_out[row, frame] = z_out[row, frame] + scale[frame] * (inverse[row, frame] @ residual[row, frame])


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


# -- the volume term: the capped enclosed volume (refine/targets.py, ShellVolume) -----------------------------
#
# Points of index n + l are the apex of hole l (the mean of its vertices);
# triangles are the faces and the caps over those extended indices.


@wp.func
def extended_point(x: wp.array2d(dtype=wp.vec3d), apex: wp.array2d(dtype=wp.vec3d), index: int,
                   frame: int) -> wp.vec3d:
    n = x.shape[1]
    if index < n:
        return x[frame, index]
    return apex[frame, index - n]


@wp.kernel(enable_backward=False)
def apex_kernel(
    # inputs
    x: wp.array2d(dtype=wp.vec3d),  # (k, n)
    loop_offsets: wp.array(dtype=wp.int32),  # (L + 1,)
    loop_vertices: wp.array(dtype=wp.int32),
    keep: wp.array(dtype=wp.int32),  # (k,) 1: left alone
    # outputs
    apex_out: wp.array2d(dtype=wp.vec3d),  # (k, L)
):
    """Launched tiled over (k, L): a block per hole, its threads split the hole's vertices."""
    frame, loop, lane = wp.tid()
    if keep[frame] == 1:
        return
    acc = wp.vec3d()
    q = loop_offsets[loop] + lane
    while q < loop_offsets[loop + 1]:
        acc += x[frame, loop_vertices[q]]
        q += wp.block_dim()
    total = wp.tile_sum(wp.tile(acc, preserve_type=True))[0]
    if lane == 0:
        apex_out[frame, loop] = total / wp.float64(loop_offsets[loop + 1] - loop_offsets[loop])


@wp.kernel(enable_backward=False)
def volume_partial_kernel(
    # inputs
    x: wp.array2d(dtype=wp.vec3d),  # (k, n)
    apex: wp.array2d(dtype=wp.vec3d),  # (k, L)
    triangles: wp.array(dtype=wp.vec3i),  # (T,)
    keep: wp.array(dtype=wp.int32),  # (k,)
    # outputs
    partial_out: wp.array2d(dtype=wp.float64),  # (k, blocks) sums of a . (b x c) (6 times the volume)
):
    """Per frame and chunk of CHUNK triangles. Launched tiled over (k, blocks)."""
    frame, block, lane = wp.tid()
    if keep[frame] == 1:
        return
    start = block * CHUNK
    stop = wp.min(start + CHUNK, triangles.shape[0])
    acc = wp.float64(0.0)
    i = start + lane
    while i < stop:
        tri = triangles[i]
        a = extended_point(x, apex, tri[0], frame)
        acc += wp.dot(a, wp.cross(extended_point(x, apex, tri[1], frame), extended_point(x, apex, tri[2], frame)))
        i += wp.block_dim()
    total = block_total(acc)
    if lane == 0:
        partial_out[frame, block] = total


@wp.kernel(enable_backward=False)
def volume_residual_kernel(
    # inputs
    times: wp.array(dtype=wp.float64),  # (k,)
    partial: wp.array2d(dtype=wp.float64),  # (k, blocks) from volume_partial_kernel
    volume_scale: wp.float64,  # sqrt(w_v e)
    v0: wp.float64,
    v1: wp.float64,
    keep: wp.array(dtype=wp.int32),  # (k,)
    # outputs
    residual_out: wp.array(dtype=wp.float64),  # (k,) sqrt(w_v e) (V - V(t)) / V(t) (a row of the values)
    scale_out: wp.array(dtype=wp.float64),  # (k,) sqrt(w_v e) / V(t), 0 unless 0 < t < 1
):
    """Launched tiled over k (a block per frame)."""
    frame, lane = wp.tid()
    if keep[frame] == 1:
        return
    acc = partials_total(partial, frame, lane)
    if lane == 0:
        t = times[frame]
        rest = (wp.float64(1.0) - t) * v0 + t * v1
        scale = refined(t) * volume_scale / rest
        residual_out[frame] = scale * (acc / wp.float64(6.0) - rest)
        scale_out[frame] = scale


@wp.func
def incident_gradient(x: wp.array2d(dtype=wp.vec3d), apex: wp.array2d(dtype=wp.vec3d),
                      triangles: wp.array(dtype=wp.vec3i), offsets: wp.array(dtype=wp.int32),
                      incidence: wp.array(dtype=wp.int32), point: int, frame: int, first: int,
                      step: int) -> wp.vec3d:
    """6 times d volume / d (extended) point: the cross product of the other two
    corners, in the triangle's order, over the triangles at ``point`` (those
    ``first``, ``first + step``, ... of its list)."""
    acc = wp.vec3d()
    q = offsets[point] + first
    while q < offsets[point + 1]:
        tri = triangles[incidence[q] // 3]
        slot = incidence[q] % 3
        b = extended_point(x, apex, tri[(slot + 1) % 3], frame)
        c = extended_point(x, apex, tri[(slot + 2) % 3], frame)
        acc += wp.cross(b, c)
        q += step
    return acc


@wp.kernel(enable_backward=False)
def apex_gradient_kernel(
    # inputs
    x: wp.array2d(dtype=wp.vec3d),  # (k, n)
    apex: wp.array2d(dtype=wp.vec3d),  # (k, L)
    triangles: wp.array(dtype=wp.vec3i),  # (T,)
    offsets: wp.array(dtype=wp.int32),  # (n + L + 1,) CSR of each extended point's corners
    incidence: wp.array(dtype=wp.int32),  # 3 triangle + slot
    keep: wp.array(dtype=wp.int32),  # (k,)
    # outputs
    apex_grad_out: wp.array2d(dtype=wp.vec3d),  # (k, L), 6 times d volume / d apex
):
    """Launched tiled over (k, L): a block per hole, its threads split the cap's triangles."""
    frame, loop, lane = wp.tid()
    if keep[frame] == 1:
        return
    acc = incident_gradient(x, apex, triangles, offsets, incidence, x.shape[1] + loop, frame, lane, wp.block_dim())
    total = wp.tile_sum(wp.tile(acc, preserve_type=True))[0]
    if lane == 0:
        apex_grad_out[frame, loop] = total


@wp.func
def volume_row(g: wp.vec3d, apex_grad: wp.array2d(dtype=wp.vec3d), loop_offsets: wp.array(dtype=wp.int32),
               vertex_loop: wp.array(dtype=wp.int32), scale: wp.array(dtype=wp.float64), v: int,
               frame: int) -> wp.vec3d:
    """The volume residual's gradient at vertex ``v`` from 6 d volume / d x_v (``g``): the apex's share
    goes to its hole's vertices."""
    loop = vertex_loop[v]
    if loop >= 0:
        g += apex_grad[frame, loop] / wp.float64(loop_offsets[loop + 1] - loop_offsets[loop])
    return (scale[frame] / wp.float64(6.0)) * g


@wp.kernel(enable_backward=False)
def volume_gradient_kernel(
    # inputs
    x: wp.array2d(dtype=wp.vec3d),  # (k, n)
    apex: wp.array2d(dtype=wp.vec3d),  # (k, L)
    apex_grad: wp.array2d(dtype=wp.vec3d),  # (k, L)
    triangles: wp.array(dtype=wp.vec3i),  # (T,)
    offsets: wp.array(dtype=wp.int32),  # (n + L + 1,)
    incidence: wp.array(dtype=wp.int32),
    loop_offsets: wp.array(dtype=wp.int32),  # (L + 1,)
    vertex_loop: wp.array(dtype=wp.int32),  # (n,) -1: on no hole
    free_vertex: wp.array(dtype=wp.int32),  # (m,)
    scale: wp.array(dtype=wp.float64),  # (k,) from volume_residual_kernel
    keep: wp.array(dtype=wp.int32),  # (k,)
    heavy: int,  # vertices in more triangles than this are left to heavy_volume_gradient_kernel
    # outputs
    grad_out: wp.array2d(dtype=wp.vec3d),  # (m, k) the volume residual's gradient at the free vertices
):
    """Launched over (m, k)."""
    row, frame = wp.tid()
    if keep[frame] == 1:
        return
    v = free_vertex[row]
    if offsets[v + 1] - offsets[v] > heavy:
        return
    g = incident_gradient(x, apex, triangles, offsets, incidence, v, frame, 0, 1)
    grad_out[row, frame] = volume_row(g, apex_grad, loop_offsets, vertex_loop, scale, v, frame)


@wp.kernel(enable_backward=False)
def heavy_volume_gradient_kernel(
    # inputs: as volume_gradient_kernel's
    x: wp.array2d(dtype=wp.vec3d),
    apex: wp.array2d(dtype=wp.vec3d),
    apex_grad: wp.array2d(dtype=wp.vec3d),
    triangles: wp.array(dtype=wp.vec3i),
    offsets: wp.array(dtype=wp.int32),
    incidence: wp.array(dtype=wp.int32),
    loop_offsets: wp.array(dtype=wp.int32),
    vertex_loop: wp.array(dtype=wp.int32),
    free_vertex: wp.array(dtype=wp.int32),
    scale: wp.array(dtype=wp.float64),
    keep: wp.array(dtype=wp.int32),
    heavy_rows: wp.array(dtype=wp.int32),  # (r,) the rows volume_gradient_kernel leaves out
    # outputs
    grad_out: wp.array2d(dtype=wp.vec3d),  # (m, k)
):
    """volume_gradient_kernel's rows in many triangles, a block of threads per row. Launched tiled over (r, k)."""
    i, frame, lane = wp.tid()
    if keep[frame] == 1:
        return
    row = heavy_rows[i]
    v = free_vertex[row]
    g = incident_gradient(x, apex, triangles, offsets, incidence, v, frame, lane, wp.block_dim())
    g = wp.tile_sum(wp.tile(g, preserve_type=True))[0]
    if lane == 0:
        grad_out[row, frame] = volume_row(g, apex_grad, loop_offsets, vertex_loop, scale, v, frame)
