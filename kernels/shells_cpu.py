"""Shell-space refinement on the CPU: one frame's residuals, gradients and
conjugate-gradient products as native loops split over two POSIX threads.

The same steps as the per-thread kernels of ``kernels/shells.py`` (which
CUDA runs), fused into fewer passes over memory:

- ``terms_kernel``: every edge's and hinge's residual and gradient, the
  energy and ``-J^T r``, which it also writes as the conjugate gradients'
  first residual (vertex order) and the preconditioner's right-hand side
  (the solver's order); and each row's 3 x 3 block of ``J^T J``;
- ``direction_kernel``: after a solve, ``z`` (the solve's result plus the
  block-Jacobi part, the blocks inverted on a step's first call), ``r . z``
  and the next direction;
- ``product_kernel``: ``q = (J^T J + mu H) p``, ``p . q``, the conjugate
  gradients' step, and the next right-hand side (or, after the last
  iteration, the trial positions);
- ``accept_kernel``: the trial taken or dropped, ``mu`` halved or x4.

The terms are split in two halves (edges, then hinges, each halved), the
rows in two halves. A half's terms add their shares into that half's own
copy of the output (no two threads write one row); a pass over the rows
then adds the two copies. Every sum runs in the same order whether one or
two threads run the halves: the results are bitwise the same either way and
from run to run.

One frame (k = 1), every array contiguous. Edge and hinge residuals and
gradients as in ``kernels/shells.py``. The second half runs on the process's
helper thread (``warpmorph.solve.worker``: ``worker`` is its control block),
or where that is busy or absent on a thread made inside the kernel
(``pthread_create`` and ``pthread_join`` passed in as addresses, as in
``kernels/subtree_solve.py``); CPU only: the native bodies are empty when
compiled for CUDA.
"""

import warp as wp

from .native_threads import ON_TWO_THREADS_WORKER

# run(phase, n): Task::go() for both halves, on a second thread for the
# second half when n > 1 (the process's helper thread, warpmorph.solve.worker,
# or else a thread made for it), else one after the other on this thread.
# Passes over the terms take ``threads``, over the rows ``row_threads`` (a
# pass over few rows gains less than a thread costs).
_TWO_HALVES = ON_TWO_THREADS_WORKER + r"""
    auto body = [](void* q) -> void* { ((Task*)q)->go(); return nullptr; };
    auto run = [&](int phase, int n) {
        t0.phase = phase;
        t1.phase = phase;
        if (n > 1) {
            on_two_threads(body, &t1, [&] { t0.go(); });
        } else {
            t0.go();
            t1.go();
        }
    };
"""


# The four gradients of a hinge from its nine stored numbers: with
# ua = s nA / |nA|^2, ub = s nB / |nB|^2, l = |e|, A = c21 / l, B = c31 / l
# (c21 = (x2 - x1) . e, c31 = (x3 - x1) . e, and c20 = c21 + l^2), the
# gradients of kernels/shells.py are g0 = -(A ua + B ub),
# g1 = (A + l) ua + (B + l) ub, g2 = -l ua, g3 = -l ub. Nine numbers instead
# of twelve a hinge: the products read a quarter less.
_HINGE_GRADIENT = r"""
        static void hinge_gradient(const double* g, double (*gs)[3]) {
            const double l = g[6], A = g[7], B = g[8];
            for (int q = 0; q < 3; ++q) {
                const double ua = g[q], ub = g[3 + q];
                gs[0][q] = -(A * ua + B * ub);
                gs[1][q] = (A + l) * ua + (B + l) * ub;
                gs[2][q] = -l * ua;
                gs[3][q] = -l * ub;
            }
        }
"""

_TERMS = r"""
#if !defined(__CUDA_ARCH__)
    struct Task {
        double t; const double* x; const int* ev; const double* l0; const double* l1; const double* esw;
        const int* hv; const double* th0; const double* th1; const double* hsw; const int* vf; const int* rof;
        double* eg; double* hg; double* o0; double* o1; double* r; double* buf; double* rs; double* step;
        int E, H, m, full, part, phase; double energy; double vr; const double* vg;
        double* k0; double* k1; double* blk; double trace;  // the 3 x 3 blocks of J^T J (null: none)
""" + _HINGE_GRADIENT + r"""
        // a += g g^T as the six numbers xx, yy, zz, xy, xz, yz
        static void add_outer(double* a, const double* g) {
            a[0] += g[0] * g[0]; a[1] += g[1] * g[1]; a[2] += g[2] * g[2];
            a[3] += g[0] * g[1]; a[4] += g[0] * g[2]; a[5] += g[1] * g[2];
        }

        void terms() {
            const double two_pi = 6.28318530717958647692, pi = 3.14159265358979323846;
            const double inv_two_pi = 0.15915494309189533577;
            const double u = 1.0 - t, on = (t > 0.0 && t < 1.0) ? 1.0 : 0.0;
            double* o = part ? o1 : o0;
            if (full) for (long long e = 0; e < 3LL * m; ++e) o[e] = 0.0;
            double* k = full ? (part ? k1 : k0) : nullptr;
            if (k) for (long long e = 0; e < 6LL * m; ++e) k[e] = 0.0;
            double acc = 0.0;
            const int elo = part ? E / 2 : 0, ehi = part ? E : E / 2;
            for (long long i = elo; i < ehi; ++i) {
                const int a = ev[2 * i], b = ev[2 * i + 1];
                const double* xa = x + 3LL * a;
                const double* xb = x + 3LL * b;
                const double d0 = xb[0] - xa[0], d1 = xb[1] - xa[1], d2 = xb[2] - xa[2];
                const double length = sqrt(d0 * d0 + d1 * d1 + d2 * d2);
                const double rest = u * l0[i] + t * l1[i];
                const double s = esw[i];
                const double ri = on > 0.0 ? s * (length - rest) / rest : 0.0;
                acc += ri * ri;
                if (!full) continue;
                const double c = (on > 0.0 && length > 0.0) ? s / (length * rest) : 0.0;
                eg[i] = c;
                const double w0 = ri * c * d0, w1 = ri * c * d1, w2 = ri * c * d2;
                const int ra = vf[a], rb = vf[b];
                if (ra >= 0) { double* w = o + 3LL * ra; w[0] -= w0; w[1] -= w1; w[2] -= w2; }
                if (rb >= 0) { double* w = o + 3LL * rb; w[0] += w0; w[1] += w1; w[2] += w2; }
                if (k) {
                    const double g[3] = {c * d0, c * d1, c * d2};
                    if (ra >= 0) add_outer(k + 6LL * ra, g);
                    if (rb >= 0) add_outer(k + 6LL * rb, g);
                }
            }
            const int hlo = part ? H / 2 : 0, hhi = part ? H : H / 2;
            for (long long j = hlo; j < hhi; ++j) {
                const int* v = hv + 4 * j;
                const double* x0 = x + 3LL * v[0];
                const double* x1 = x + 3LL * v[1];
                const double* x2 = x + 3LL * v[2];
                const double* x3 = x + 3LL * v[3];
                double e[3], a[3], b[3], na[3], nb[3];
                for (int q = 0; q < 3; ++q) { e[q] = x1[q] - x0[q]; a[q] = x2[q] - x0[q]; b[q] = x3[q] - x0[q]; }
                na[0] = e[1] * a[2] - e[2] * a[1]; na[1] = e[2] * a[0] - e[0] * a[2]; na[2] = e[0] * a[1] - e[1] * a[0];
                nb[0] = b[1] * e[2] - b[2] * e[1]; nb[1] = b[2] * e[0] - b[0] * e[2]; nb[2] = b[0] * e[1] - b[1] * e[0];
                const double length = sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
                const double aa = na[0] * na[0] + na[1] * na[1] + na[2] * na[2];
                const double bb = nb[0] * nb[0] + nb[1] * nb[1] + nb[2] * nb[2];
                const double s = on * hsw[j];
                double theta = 0.0;
                if (length > 0.0) {
                    const double c0 = na[1] * nb[2] - na[2] * nb[1], c1 = na[2] * nb[0] - na[0] * nb[2],
                                 c2 = na[0] * nb[1] - na[1] * nb[0];
                    // atan2((c . e) / |e|, nA . nB), the division moved to the other argument
                    const double cosine = na[0] * nb[0] + na[1] * nb[1] + na[2] * nb[2];
                    theta = atan2(c0 * e[0] + c1 * e[1] + c2 * e[2], length * cosine);
                }
                const double diff = theta - (u * th0[j] + t * th1[j]);
                const double rj = s * (diff - two_pi * floor((diff + pi) * inv_two_pi));
                acc += rj * rj;
                if (!full) continue;
                // the gradient as s nA / |nA|^2, s nB / |nB|^2, |e|, c21 / |e|, c31 / |e| (see _HINGE_GRADIENT)
                double* g = hg + 9 * j;
                for (int q = 0; q < 9; ++q) g[q] = 0.0;
                if (length > 0.0 && aa > 0.0 && bb > 0.0) {
                    const double sa = s / aa, sb = s / bb;
                    double c21 = 0.0, c31 = 0.0;
                    for (int q = 0; q < 3; ++q) {
                        g[q] = sa * na[q];
                        g[3 + q] = sb * nb[q];
                        c21 += (x2[q] - x1[q]) * e[q];
                        c31 += (x3[q] - x1[q]) * e[q];
                    }
                    const double inv_length = 1.0 / length;
                    g[6] = length; g[7] = c21 * inv_length; g[8] = c31 * inv_length;
                }
                double gs[4][3];
                hinge_gradient(g, gs);
                for (int slot = 0; slot < 4; ++slot) {
                    const int row = vf[v[slot]];
                    if (row < 0) continue;
                    double* w = o + 3LL * row;
                    w[0] += rj * gs[slot][0]; w[1] += rj * gs[slot][1]; w[2] += rj * gs[slot][2];
                    if (k) add_outer(k + 6LL * row, gs[slot]);
                }
            }
            energy = acc;
        }
        void start() {  // rows of this half: r = -(o0 + o1), into buf in the solver's order; step = 0; blocks
            const int lo = part ? m / 2 : 0, hi = part ? m : m / 2;
            double acc = 0.0;
            if (blk) for (long long i = lo; i < hi; ++i) {
                for (int q = 0; q < 6; ++q) blk[6 * i + q] = k0[6 * i + q] + k1[6 * i + q];
                acc += blk[6 * i] + blk[6 * i + 1] + blk[6 * i + 2];
            }
            trace = acc;
            for (long long i = lo; i < hi; ++i) {
                double* ri = r + 3 * i;
                double* bi = buf + 3LL * rof[i];
                double* si = rs + 3LL * rof[i];
                for (int q = 0; q < 3; ++q) {
                    const double share = o0[3 * i + q] + o1[3 * i + q];
                    ri[q] = vg ? -(share + vr * vg[3 * i + q]) : -share;
                    bi[q] = ri[q];
                    si[q] = ri[q];
                    step[3 * i + q] = 0.0;
                }
            }
        }
        void go() { if (phase == 0) terms(); else start(); }
    };
    if (keep.data[0] == 1) return;
    Task t0{times.data[0], (const double*)x.data, (const int*)edges.data, l0.data, l1.data, edge_sqrt_weight.data,
            (const int*)hinge.data, theta0.data, theta1.data, hinge_sqrt_weight.data, vertex_free.data,
            row_of_free.data, edge_grad_out.data, (double*)hinge_grad_out.data,
            (double*)half0.data, (double*)half1.data, (double*)cg_residual_out.data, (double*)rhs_out.data,
            (double*)solver_residual_out.data, (double*)step_out.data, (int)edges.shape[0], (int)hinge.shape[0],
            (int)cg_residual_out.shape[0], full, 0, 0, 0.0, 0.0, nullptr, nullptr, nullptr, nullptr, 0.0};
    if (volume) { t0.vr = volume_residual.data[0]; t0.vg = (const double*)volume_grad.data; }
    if (blocks) { t0.k0 = block_half0.data; t0.k1 = block_half1.data; t0.blk = block_out.data; }
    Task t1 = t0;
    t1.part = 1;
""" + _TWO_HALVES + r"""
    run(0, threads);
    energy_out.data[0] = t0.energy + t1.energy + (volume ? t0.vr * t0.vr : 0.0);
    if (full) run(1, row_threads);
    if (full && blocks) block_trace_out.data[0] = t0.trace + t1.trace;
#endif
"""


@wp.func_native(_TERMS)
def _terms(
    times: wp.array(dtype=wp.float64),
    x: wp.array(dtype=wp.vec3d),
    edges: wp.array(dtype=wp.vec2i),
    l0: wp.array(dtype=wp.float64),
    l1: wp.array(dtype=wp.float64),
    edge_sqrt_weight: wp.array(dtype=wp.float64),
    hinge: wp.array(dtype=wp.vec4i),
    theta0: wp.array(dtype=wp.float64),
    theta1: wp.array(dtype=wp.float64),
    hinge_sqrt_weight: wp.array(dtype=wp.float64),
    vertex_free: wp.array(dtype=wp.int32),
    row_of_free: wp.array(dtype=wp.int32),
    volume: int,
    volume_residual: wp.array(dtype=wp.float64),
    volume_grad: wp.array(dtype=wp.vec3d),
    keep: wp.array(dtype=wp.int32),
    full: int,
    blocks: int,
    threads: int,
    row_threads: int,
    create: wp.uint64,
    join: wp.uint64,
    worker: wp.uint64,
    block_half0: wp.array(dtype=wp.float64),
    block_half1: wp.array(dtype=wp.float64),
    block_out: wp.array(dtype=wp.float64),
    block_trace_out: wp.array(dtype=wp.float64),
    edge_grad_out: wp.array(dtype=wp.float64),
    hinge_grad_out: wp.array(dtype=wp.vec3d),
    half0: wp.array(dtype=wp.vec3d),
    half1: wp.array(dtype=wp.vec3d),
    energy_out: wp.array(dtype=wp.float64),
    cg_residual_out: wp.array(dtype=wp.vec3d),
    rhs_out: wp.array(dtype=wp.vec3d),
    solver_residual_out: wp.array(dtype=wp.vec3d),
    step_out: wp.array(dtype=wp.vec3d),
): ...


@wp.kernel(enable_backward=False)
def terms_kernel(
    # inputs
    times: wp.array(dtype=wp.float64),  # (1,)
    x: wp.array(dtype=wp.vec3d),  # (n,) positions (normalised)
    edges: wp.array(dtype=wp.vec2i),  # (e,)
    l0: wp.array(dtype=wp.float64),  # (e,)
    l1: wp.array(dtype=wp.float64),  # (e,)
    edge_sqrt_weight: wp.array(dtype=wp.float64),  # (e,)
    hinge: wp.array(dtype=wp.vec4i),  # (h,)
    theta0: wp.array(dtype=wp.float64),  # (h,)
    theta1: wp.array(dtype=wp.float64),  # (h,)
    hinge_sqrt_weight: wp.array(dtype=wp.float64),  # (h,)
    vertex_free: wp.array(dtype=wp.int32),  # (n,) row of each vertex in the CG vectors, -1 fixed
    row_of_free: wp.array(dtype=wp.int32),  # (m,) row of each CG row in the solver's order
    volume: int,  # 1: add the volume term (volume_kernel's outputs at x)
    volume_residual: wp.array(dtype=wp.float64),  # (1,)
    volume_grad: wp.array(dtype=wp.vec3d),  # (m,)
    keep: wp.array(dtype=wp.int32),  # (1,) 1: everything below is that of x already, left alone
    full: int,  # 1: everything below; 0: only the energy
    blocks: int,  # 1 (with full): also the 3 x 3 diagonal blocks of J^T J (the block-Jacobi preconditioner's)
    threads: int,  # 1 or 2, for the passes over the terms
    row_threads: int,  # 1 or 2, for the passes over the rows
    create: wp.uint64,  # address of pthread_create (0: one thread)
    join: wp.uint64,  # address of pthread_join
    worker: wp.uint64,  # the helper thread's control block (warpmorph.solve.worker.address(); 0: a thread made)
    # outputs
    block_half0: wp.array(dtype=wp.float64),  # (6 m,) the blocks of the first half of the terms (scratch)
    block_half1: wp.array(dtype=wp.float64),  # (6 m,) of the second half
    block_out: wp.array(dtype=wp.float64),  # (6 m,) each row's block of J^T J (edges and hinges): xx yy zz xy xz yz
    block_trace_out: wp.array(dtype=wp.float64),  # (1,) the sum of their traces
    edge_grad_out: wp.array(dtype=wp.float64),  # (e,) c: d r_e / d x_b = c (x_b - x_a)
    hinge_grad_out: wp.array(dtype=wp.vec3d),  # (3 h,) the nine numbers of _HINGE_GRADIENT
    half0: wp.array(dtype=wp.vec3d),  # (m,) J^T r of the first half of the terms (scratch)
    half1: wp.array(dtype=wp.vec3d),  # (m,) of the second half
    energy_out: wp.array(dtype=wp.float64),  # (1,) sum r^2
    cg_residual_out: wp.array(dtype=wp.vec3d),  # (m,) -J^T r
    rhs_out: wp.array(dtype=wp.vec3d),  # (m,) the same in the solver's order (the solve's input)
    solver_residual_out: wp.array(dtype=wp.vec3d),  # (m,) and a copy the solve leaves alone
    step_out: wp.array(dtype=wp.vec3d),  # (m,) zeros
):
    """Residuals, gradients, energy and ``-J^T r`` at ``x`` (dim 1, CPU)."""
    _terms(times, x, edges, l0, l1, edge_sqrt_weight, hinge, theta0, theta1, hinge_sqrt_weight, vertex_free,
           row_of_free, volume, volume_residual, volume_grad, keep, full, blocks, threads, row_threads, create, join,
           worker,
           block_half0, block_half1, block_out, block_trace_out, edge_grad_out, hinge_grad_out, half0, half1,
           energy_out, cg_residual_out, rhs_out, solver_residual_out, step_out)


_DIRECTION = r"""
#if !defined(__CUDA_ARCH__)
    struct Task {
        const double* rs; const double* buf; const int* rof; double* p; double beta; int m, first, part, phase;
        double dot;
        const double* r; const double* blk; const double* hd; double mu; double* inv; double s;  // blocks (null: none)
        // z of row i (vertex order): the solve's result, plus s D^-1 r with the blocks
        void z_of(long long i, double* z) const {
            const double* zs = buf + 3LL * rof[i];
            z[0] = zs[0]; z[1] = zs[1]; z[2] = zs[2];
            if (!blk) return;
            const double* a = inv + 6 * i;
            const double* ri = r + 3 * i;
            z[0] += s * (a[0] * ri[0] + a[3] * ri[1] + a[4] * ri[2]);
            z[1] += s * (a[3] * ri[0] + a[1] * ri[1] + a[5] * ri[2]);
            z[2] += s * (a[4] * ri[0] + a[5] * ri[1] + a[2] * ri[2]);
        }
        void invert(int lo, int hi) {  // inv = (blk + mu H_ii I)^-1, symmetric, by cofactors
            for (long long i = lo; i < hi; ++i) {
                const double* b = blk + 6 * i;
                const double d = mu * hd[i];
                const double xx = b[0] + d, yy = b[1] + d, zz = b[2] + d, xy = b[3], xz = b[4], yz = b[5];
                const double cxx = yy * zz - yz * yz, cyy = xx * zz - xz * xz, czz = xx * yy - xy * xy;
                const double cxy = xz * yz - xy * zz, cxz = xy * yz - xz * yy, cyz = xy * xz - xx * yz;
                const double det = xx * cxx + xy * cxy + xz * cxz;
                const double f = det > 0.0 ? 1.0 / det : 0.0;
                double* a = inv + 6 * i;
                a[0] = f * cxx; a[1] = f * cyy; a[2] = f * czz; a[3] = f * cxy; a[4] = f * cxz; a[5] = f * cyz;
            }
        }
        void go() {
            const int lo = part ? m / 2 : 0, hi = part ? m : m / 2;
            if (phase == 0) {
                if (blk && first) invert(lo, hi);
                double acc = 0.0;  // r . z
                if (blk) {
                    for (long long i = lo; i < hi; ++i) {
                        double z[3];
                        z_of(i, z);
                        acc += r[3 * i] * z[0] + r[3 * i + 1] * z[1] + r[3 * i + 2] * z[2];
                    }
                } else {  // both in the solver's order
                    for (long long e = 3 * lo; e < 3 * hi; ++e) acc += rs[e] * buf[e];
                }
                dot = acc;
                return;
            }
            for (long long i = lo; i < hi; ++i) {
                double z[3];
                z_of(i, z);
                double* pi = p + 3 * i;
                if (first) { pi[0] = z[0]; pi[1] = z[1]; pi[2] = z[2]; }
                else { pi[0] = z[0] + beta * pi[0]; pi[1] = z[1] + beta * pi[1]; pi[2] = z[2] + beta * pi[2]; }
            }
        }
    };
    Task t0{(const double*)solver_residual.data, (const double*)rhs.data, row_of_free.data, (double*)p_out.data, 0.0,
            (int)p_out.shape[0], first, 0, 0, 0.0, nullptr, nullptr, nullptr, 0.0, nullptr, 0.0};
    if (jacobi > 0.0) {
        t0.r = (const double*)cg_residual.data; t0.blk = block.data; t0.hd = h_diagonal.data;
        t0.mu = damping.data[0]; t0.inv = block_inverse.data;
        // H^-1 and D^-1 on one scale: c = trace(D) / trace(mu-free H per coordinate), D = blocks + mu H_ii I
        t0.s = h_trace > 0.0 ? jacobi * (block_trace.data[0] + t0.mu * h_trace) / h_trace : 0.0;
    }
    Task t1 = t0;
    t1.part = 1;
""" + _TWO_HALVES + r"""
    run(0, row_threads);
    const double rz_new = t0.dot + t1.dot;
    const double rz_old = rz_out.data[0];
    t0.beta = t1.beta = rz_old > 0.0 ? rz_new / rz_old : 0.0;
    run(1, row_threads);
    rz_out.data[0] = rz_new;
#endif
"""


@wp.func_native(_DIRECTION)
def _direction(
    solver_residual: wp.array(dtype=wp.vec3d),
    rhs: wp.array(dtype=wp.vec3d),
    row_of_free: wp.array(dtype=wp.int32),
    first: int,
    jacobi: wp.float64,
    cg_residual: wp.array(dtype=wp.vec3d),
    block: wp.array(dtype=wp.float64),
    block_trace: wp.array(dtype=wp.float64),
    h_diagonal: wp.array(dtype=wp.float64),
    h_trace: wp.float64,
    damping: wp.array(dtype=wp.float64),
    threads: int,
    row_threads: int,
    create: wp.uint64,
    join: wp.uint64,
    worker: wp.uint64,
    rz_out: wp.array(dtype=wp.float64),
    p_out: wp.array(dtype=wp.vec3d),
    block_inverse: wp.array(dtype=wp.float64),
): ...


@wp.kernel(enable_backward=False)
def direction_kernel(
    # inputs
    solver_residual: wp.array(dtype=wp.vec3d),  # (m,) r in the solver's order
    rhs: wp.array(dtype=wp.vec3d),  # (m,) H^-1 r in the solver's order (the solve's result)
    row_of_free: wp.array(dtype=wp.int32),  # (m,)
    first: int,  # 1: p = z (the first direction); with the blocks, also their inverses
    jacobi: wp.float64,  # > 0: z = H^-1 r + jacobi c D^-1 r (reference.preconditioner); 0: z = H^-1 r
    cg_residual: wp.array(dtype=wp.vec3d),  # (m,) r in vertex order
    block: wp.array(dtype=wp.float64),  # (6 m,) terms_kernel's blocks of J^T J
    block_trace: wp.array(dtype=wp.float64),  # (1,) the sum of their traces
    h_diagonal: wp.array(dtype=wp.float64),  # (m,) H_ii
    h_trace: wp.float64,  # 3 sum H_ii
    damping: wp.array(dtype=wp.float64),  # (1,) mu
    threads: int,
    row_threads: int,
    create: wp.uint64,
    join: wp.uint64,
    worker: wp.uint64,
    # in: r . z of the last direction; out: this one's
    rz_out: wp.array(dtype=wp.float64),  # (1,)
    # outputs
    p_out: wp.array(dtype=wp.vec3d),  # (m,) z + beta p, beta = rz_new / rz
    block_inverse: wp.array(dtype=wp.float64),  # (6 m,) (blocks + mu H_ii I)^-1, written when first is 1
):
    """The next conjugate direction (dim 1, CPU)."""
    _direction(solver_residual, rhs, row_of_free, first, jacobi, cg_residual, block, block_trace, h_diagonal, h_trace,
               damping, threads, row_threads, create, join, worker, rz_out, p_out, block_inverse)


_PRODUCT = r"""
#if !defined(__CUDA_ARCH__)
    struct Task {
        const int* ev; const double* eg; const int* hr; const double* hg; const int* vf; const double* p;
        const int* ho; const int* hc; const double* hval; double mu; const int* rof; const int* fv; const double* x;
        double* o0; double* o1; double* q; double* step; double* r; double* buf; double* rs; double* trial;
        int E, H, m, last, part, phase; double alpha, dot; const double* vg; double vdot, vs;
""" + _HINGE_GRADIENT + r"""

        void scatter() {  // this half's terms: o += g (g . p)
            double* o = part ? o1 : o0;
            for (long long e = 0; e < 3LL * m; ++e) o[e] = 0.0;
            const double zero[3] = {0.0, 0.0, 0.0};
            const int elo = part ? E / 2 : 0, ehi = part ? E : E / 2;
            for (long long i = elo; i < ehi; ++i) {
                const int a = ev[2 * i], b = ev[2 * i + 1];
                const int ra = vf[a], rb = vf[b];
                const double c = eg[i];
                const double* xa = x + 3LL * a;
                const double* xb = x + 3LL * b;
                const double g0 = c * (xb[0] - xa[0]), g1 = c * (xb[1] - xa[1]), g2 = c * (xb[2] - xa[2]);
                const double* pa = ra >= 0 ? p + 3LL * ra : zero;
                const double* pb = rb >= 0 ? p + 3LL * rb : zero;
                const double v = g0 * (pb[0] - pa[0]) + g1 * (pb[1] - pa[1]) + g2 * (pb[2] - pa[2]);
                if (ra >= 0) { double* w = o + 3LL * ra; w[0] -= v * g0; w[1] -= v * g1; w[2] -= v * g2; }
                if (rb >= 0) { double* w = o + 3LL * rb; w[0] += v * g0; w[1] += v * g1; w[2] += v * g2; }
            }
            const int hlo = part ? H / 2 : 0, hhi = part ? H : H / 2;
            for (long long j = hlo; j < hhi; ++j) {
                int rows[4];
                double gs[4][3];
                hinge_gradient(hg + 9 * j, gs);
                double v = 0.0;
                for (int s = 0; s < 4; ++s) {
                    rows[s] = hr[4 * j + s];
                    if (rows[s] < 0) continue;
                    const double* ps = p + 3LL * rows[s];
                    v += gs[s][0] * ps[0] + gs[s][1] * ps[1] + gs[s][2] * ps[2];
                }
                for (int s = 0; s < 4; ++s) {
                    if (rows[s] < 0) continue;
                    double* w = o + 3LL * rows[s];
                    w[0] += v * gs[s][0]; w[1] += v * gs[s][1]; w[2] += v * gs[s][2];
                }
            }
            if (vg) {  // the volume row: its gradient . p over this half's rows
                const int lo = part ? m / 2 : 0, hi = part ? m : m / 2;
                double acc = 0.0;
                for (long long i = lo; i < hi; ++i)
                    acc += vg[3 * i] * p[3 * i] + vg[3 * i + 1] * p[3 * i + 1] + vg[3 * i + 2] * p[3 * i + 2];
                vdot = acc;
            }
        }
        void combine() {  // rows of this half: q = o0 + o1 + mu H p; p . q
            const int lo = part ? m / 2 : 0, hi = part ? m : m / 2;
            double acc = 0.0;
            for (long long i = lo; i < hi; ++i) {
                double h0 = 0.0, h1 = 0.0, h2 = 0.0;
                for (int k = ho[i]; k < ho[i + 1]; ++k) {
                    const double* pc = p + 3LL * hc[k];
                    h0 += hval[k] * pc[0]; h1 += hval[k] * pc[1]; h2 += hval[k] * pc[2];
                }
                double* qi = q + 3 * i;
                qi[0] = o0[3 * i] + o1[3 * i] + mu * h0;
                qi[1] = o0[3 * i + 1] + o1[3 * i + 1] + mu * h1;
                qi[2] = o0[3 * i + 2] + o1[3 * i + 2] + mu * h2;
                if (vg) for (int c = 0; c < 3; ++c) qi[c] += vs * vg[3 * i + c];
                acc += p[3 * i] * qi[0] + p[3 * i + 1] * qi[1] + p[3 * i + 2] * qi[2];
            }
            dot = acc;
        }
        void update() {  // rows of this half: step += alpha p; then r -= alpha q into buf, or the trial
            const int lo = part ? m / 2 : 0, hi = part ? m : m / 2;
            for (long long i = lo; i < hi; ++i) {
                double* si = step + 3 * i;
                for (int c = 0; c < 3; ++c) si[c] += alpha * p[3 * i + c];
                if (last) {
                    const long long v = fv[i];
                    for (int c = 0; c < 3; ++c) trial[3 * v + c] = x[3 * v + c] + si[c];
                } else {
                    double* bi = buf + 3LL * rof[i];
                    double* ri = rs + 3LL * rof[i];
                    for (int c = 0; c < 3; ++c) {
                        r[3 * i + c] -= alpha * q[3 * i + c];
                        bi[c] = r[3 * i + c];
                        ri[c] = r[3 * i + c];
                    }
                }
            }
        }
        void go() { if (phase == 0) scatter(); else if (phase == 1) combine(); else update(); }
    };
    Task t0{(const int*)edges.data, edge_grad.data, (const int*)hinge_rows.data,
            (const double*)hinge_grad.data, vertex_free.data, (const double*)p.data, h_offsets.data, h_columns.data,
            h_values.data, damping.data[0], row_of_free.data, free_vertex.data, (const double*)x.data,
            (double*)half0.data, (double*)half1.data, (double*)q_out.data, (double*)step_out.data,
            (double*)cg_residual_out.data, (double*)rhs_out.data, (double*)solver_residual_out.data,
            (double*)trial_out.data,
            (int)edges.shape[0], (int)hinge_rows.shape[0], (int)p.shape[0], last, 0, 0, 0.0, 0.0,
            volume ? (const double*)volume_grad.data : nullptr, 0.0, 0.0};
    Task t1 = t0;
    t1.part = 1;
""" + _TWO_HALVES + r"""
    run(0, threads);
    t0.vs = t1.vs = t0.vdot + t1.vdot;
    run(1, row_threads);
    const double pq = t0.dot + t1.dot;
    t0.alpha = t1.alpha = pq > 0.0 ? rz.data[0] / pq : 0.0;
    run(2, row_threads);
#endif
"""


@wp.func_native(_PRODUCT)
def _product(
    edges: wp.array(dtype=wp.vec2i),
    edge_grad: wp.array(dtype=wp.float64),
    hinge_rows: wp.array(dtype=wp.vec4i),
    hinge_grad: wp.array(dtype=wp.vec3d),
    vertex_free: wp.array(dtype=wp.int32),
    p: wp.array(dtype=wp.vec3d),
    h_offsets: wp.array(dtype=wp.int32),
    h_columns: wp.array(dtype=wp.int32),
    h_values: wp.array(dtype=wp.float64),
    damping: wp.array(dtype=wp.float64),
    rz: wp.array(dtype=wp.float64),
    row_of_free: wp.array(dtype=wp.int32),
    free_vertex: wp.array(dtype=wp.int32),
    x: wp.array(dtype=wp.vec3d),
    volume: int,
    volume_grad: wp.array(dtype=wp.vec3d),
    last: int,
    threads: int,
    row_threads: int,
    create: wp.uint64,
    join: wp.uint64,
    worker: wp.uint64,
    half0: wp.array(dtype=wp.vec3d),
    half1: wp.array(dtype=wp.vec3d),
    q_out: wp.array(dtype=wp.vec3d),
    step_out: wp.array(dtype=wp.vec3d),
    cg_residual_out: wp.array(dtype=wp.vec3d),
    rhs_out: wp.array(dtype=wp.vec3d),
    solver_residual_out: wp.array(dtype=wp.vec3d),
    trial_out: wp.array(dtype=wp.vec3d),
): ...


@wp.kernel(enable_backward=False)
def product_kernel(
    # inputs
    edges: wp.array(dtype=wp.vec2i),  # (e,)
    edge_grad: wp.array(dtype=wp.float64),  # (e,) as terms_kernel writes them
    hinge_rows: wp.array(dtype=wp.vec4i),  # (h,) the CG row of each hinge slot's vertex (-1: fixed)
    hinge_grad: wp.array(dtype=wp.vec3d),  # (3 h,)
    vertex_free: wp.array(dtype=wp.int32),  # (n,)
    p: wp.array(dtype=wp.vec3d),  # (m,) the direction
    h_offsets: wp.array(dtype=wp.int32),  # (m + 1,) H over the CG rows (CSR)
    h_columns: wp.array(dtype=wp.int32),
    h_values: wp.array(dtype=wp.float64),
    damping: wp.array(dtype=wp.float64),  # (1,) mu
    rz: wp.array(dtype=wp.float64),  # (1,) r . z
    row_of_free: wp.array(dtype=wp.int32),  # (m,)
    free_vertex: wp.array(dtype=wp.int32),  # (m,) the vertex of each CG row
    x: wp.array(dtype=wp.vec3d),  # (n,) the positions of the gradients
    volume: int,  # 1: add the volume row's rank-one term
    volume_grad: wp.array(dtype=wp.vec3d),  # (m,) its gradient
    last: int,  # 1: the last iteration: write the trial, not the next residual
    threads: int,
    row_threads: int,
    create: wp.uint64,
    join: wp.uint64,
    worker: wp.uint64,
    # scratch
    half0: wp.array(dtype=wp.vec3d),  # (m,)
    half1: wp.array(dtype=wp.vec3d),  # (m,)
    # outputs
    q_out: wp.array(dtype=wp.vec3d),  # (m,) (J^T J + mu H) p
    step_out: wp.array(dtype=wp.vec3d),  # (m,) += alpha p
    cg_residual_out: wp.array(dtype=wp.vec3d),  # (m,) -= alpha q (not on the last)
    rhs_out: wp.array(dtype=wp.vec3d),  # (m,) that, in the solver's order (not on the last)
    solver_residual_out: wp.array(dtype=wp.vec3d),  # (m,) and a copy the solve leaves alone (not on the last)
    trial_out: wp.array(dtype=wp.vec3d),  # (n,) x + step at the free vertices (on the last only)
):
    """One conjugate-gradient iteration but the preconditioner (dim 1, CPU)."""
    _product(edges, edge_grad, hinge_rows, hinge_grad, vertex_free, p, h_offsets, h_columns, h_values, damping, rz,
             row_of_free, free_vertex, x, volume, volume_grad, last, threads, row_threads, create, join, worker, half0,
             half1,
             q_out, step_out,
             cg_residual_out, rhs_out, solver_residual_out, trial_out)


_ACCEPT = r"""
#if !defined(__CUDA_ARCH__)
    if (trial_energy.data[0] < energy_out.data[0]) {
        const long long count = 3LL * x_out.shape[0];
        const double* src = (const double*)trial.data;
        double* dst = (double*)x_out.data;
        for (long long e = 0; e < count; ++e) dst[e] = src[e];
        energy_out.data[0] = trial_energy.data[0];
        damping_out.data[0] *= 0.5;
        keep_out.data[0] = 1;
    } else {
        damping_out.data[0] *= 4.0;
        keep_out.data[0] = 0;
    }
#endif
"""


@wp.func_native(_ACCEPT)
def _accept(
    trial_energy: wp.array(dtype=wp.float64),
    trial: wp.array(dtype=wp.vec3d),
    x_out: wp.array(dtype=wp.vec3d),
    energy_out: wp.array(dtype=wp.float64),
    damping_out: wp.array(dtype=wp.float64),
    keep_out: wp.array(dtype=wp.int32),
): ...


@wp.kernel(enable_backward=False)
def accept_kernel(
    # inputs
    trial_energy: wp.array(dtype=wp.float64),  # (1,)
    trial: wp.array(dtype=wp.vec3d),  # (n,)
    # outputs
    x_out: wp.array(dtype=wp.vec3d),  # (n,) the trial where it lowers the energy
    energy_out: wp.array(dtype=wp.float64),  # (1,) at x
    damping_out: wp.array(dtype=wp.float64),  # (1,) halved after a step taken, x4 after one dropped
    keep_out: wp.array(dtype=wp.int32),  # (1,) 1 where the step is taken (the trial's terms are x's)
):
    """accept_points_kernel and update_damping_kernel of ``kernels/shells.py`` for one frame (dim 1, CPU)."""
    _accept(trial_energy, trial, x_out, energy_out, damping_out, keep_out)


_VOLUME = r"""
#if !defined(__CUDA_ARCH__)
    struct Task {
        const double* x; const double* apex; const int* tri; const int* vl; const int* lo; const int* fv;
        double* g0; double* g1; double* out; double scale; int n, L, T, m, part, phase; double volume;

        const double* point(int i) const { return i < n ? x + 3LL * i : apex + 3LL * (i - n); }
        static void cross(const double* a, const double* b, double* out) {
            out[0] = a[1] * b[2] - a[2] * b[1]; out[1] = a[2] * b[0] - a[0] * b[2]; out[2] = a[0] * b[1] - a[1] * b[0];
        }
        void go() {
            if (phase == 0) {  // this half's triangles: the volume and the gradient at every point (times 6)
                double* g = part ? g1 : g0;
                for (long long e = 0; e < 3LL * (n + L); ++e) g[e] = 0.0;
                const int first = part ? T / 2 : 0, end = part ? T : T / 2;
                double acc = 0.0;
                for (long long k = first; k < end; ++k) {
                    const int ia = tri[3 * k], ib = tri[3 * k + 1], ic = tri[3 * k + 2];
                    const double* a = point(ia);
                    const double* b = point(ib);
                    const double* c = point(ic);
                    double bc[3], ca[3], ab[3];
                    cross(b, c, bc);
                    cross(c, a, ca);
                    cross(a, b, ab);
                    acc += a[0] * bc[0] + a[1] * bc[1] + a[2] * bc[2];
                    for (int q = 0; q < 3; ++q) {
                        g[3 * ia + q] += bc[q];
                        g[3 * ib + q] += ca[q];
                        g[3 * ic + q] += ab[q];
                    }
                }
                volume = acc / 6.0;
                return;
            }
            // rows of this half: scale / 6 times the gradient, the apex's shared among its hole's vertices
            const int first = part ? m / 2 : 0, end = part ? m : m / 2;
            for (long long i = first; i < end; ++i) {
                const long long v = fv[i];
                double G[3];
                for (int q = 0; q < 3; ++q) G[q] = g0[3 * v + q] + g1[3 * v + q];
                const int l = vl[v];
                if (l >= 0) {
                    const double share = 1.0 / (lo[l + 1] - lo[l]);
                    for (int q = 0; q < 3; ++q) G[q] += share * (g0[3LL * (n + l) + q] + g1[3LL * (n + l) + q]);
                }
                for (int q = 0; q < 3; ++q) out[3 * i + q] = (scale / 6.0) * G[q];
            }
        }
    };
    if (keep.data[0] == 1) return;
    const int n = x.shape[0], L = apex.shape[0];
    const double* xx = (const double*)x.data;
    double* ap = (double*)apex.data;
    for (int l = 0; l < L; ++l) {  // each hole's apex: the mean of its vertices
        const int first = loop_offsets.data[l], end = loop_offsets.data[l + 1];
        double s0 = 0.0, s1 = 0.0, s2 = 0.0;
        for (int k = first; k < end; ++k) {
            const double* p = xx + 3LL * loop_vertices.data[k];
            s0 += p[0]; s1 += p[1]; s2 += p[2];
        }
        ap[3 * l] = s0 / (end - first); ap[3 * l + 1] = s1 / (end - first); ap[3 * l + 2] = s2 / (end - first);
    }
    const double t = times.data[0];
    const double rest = (1.0 - t) * v0 + t * v1;
    const double scale = (t > 0.0 && t < 1.0) ? volume_scale / rest : 0.0;
    Task t0{xx, ap, (const int*)triangles.data, vertex_loop.data, loop_offsets.data, free_vertex.data,
            (double*)grad0.data, (double*)grad1.data, (double*)gradient_out.data, scale, n, L,
            (int)triangles.shape[0], (int)gradient_out.shape[0], 0, 0, 0.0};
    Task t1 = t0;
    t1.part = 1;
""" + _TWO_HALVES + r"""
    run(0, threads);
    residual_out.data[0] = scale * (t0.volume + t1.volume - rest);
    run(1, row_threads);
#endif
"""


@wp.func_native(_VOLUME)
def _volume(
    times: wp.array(dtype=wp.float64),
    x: wp.array(dtype=wp.vec3d),
    triangles: wp.array(dtype=wp.vec3i),
    loop_offsets: wp.array(dtype=wp.int32),
    loop_vertices: wp.array(dtype=wp.int32),
    vertex_loop: wp.array(dtype=wp.int32),
    free_vertex: wp.array(dtype=wp.int32),
    volume_scale: wp.float64,
    v0: wp.float64,
    v1: wp.float64,
    keep: wp.array(dtype=wp.int32),
    threads: int,
    row_threads: int,
    create: wp.uint64,
    join: wp.uint64,
    worker: wp.uint64,
    apex: wp.array(dtype=wp.vec3d),
    grad0: wp.array(dtype=wp.vec3d),
    grad1: wp.array(dtype=wp.vec3d),
    residual_out: wp.array(dtype=wp.float64),
    gradient_out: wp.array(dtype=wp.vec3d),
): ...


@wp.kernel(enable_backward=False)
def volume_kernel(
    # inputs
    times: wp.array(dtype=wp.float64),  # (1,)
    x: wp.array(dtype=wp.vec3d),  # (n,)
    triangles: wp.array(dtype=wp.vec3i),  # (f + b,) the faces and the caps; index n + l: the apex of hole l
    loop_offsets: wp.array(dtype=wp.int32),  # (L + 1,) CSR of the holes' vertices
    loop_vertices: wp.array(dtype=wp.int32),
    vertex_loop: wp.array(dtype=wp.int32),  # (n,) the hole of each vertex, -1: none
    free_vertex: wp.array(dtype=wp.int32),  # (m,)
    volume_scale: wp.float64,  # sqrt(w_v e)
    v0: wp.float64,  # the poses' capped volumes (normalised)
    v1: wp.float64,
    keep: wp.array(dtype=wp.int32),  # (1,) 1: left alone (as terms_kernel)
    threads: int,
    row_threads: int,
    create: wp.uint64,
    join: wp.uint64,
    worker: wp.uint64,
    # scratch
    apex: wp.array(dtype=wp.vec3d),  # (L,)
    grad0: wp.array(dtype=wp.vec3d),  # (n + L,)
    grad1: wp.array(dtype=wp.vec3d),  # (n + L,)
    # outputs
    residual_out: wp.array(dtype=wp.float64),  # (1,) sqrt(w_v e) (V - V(t)) / V(t)
    gradient_out: wp.array(dtype=wp.vec3d),  # (m,) its gradient at the free vertices
):
    """The volume term's residual and gradient at ``x`` (dim 1, CPU); 0 unless 0 < t < 1."""
    _volume(times, x, triangles, loop_offsets, loop_vertices, vertex_loop, free_vertex, volume_scale, v0, v1, keep,
            threads, row_threads, create, join, worker, apex, grad0, grad1, residual_out, gradient_out)
