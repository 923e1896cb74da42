"""Forward and backward substitution with the ``L D L^T`` factor in postorder
on the CPU, both passes split over two threads by subtree.

The elimination tree (in postorder: every subtree a contiguous range of
columns) is split at set-up into disjoint subtrees for two threads and the
*top* above them (``warpmorph.solve.subtrees.split_subtrees``). Forward by
rows (CSR): a row of a subtree only reads columns of its own subtree, so the
two threads never write one row; the top rows, which read everything, run
after the join. Backward by columns (CSC): the top first, then the subtrees,
which only read rows above them. Each pass streams its entries in order and
accumulates in registers. With one thread (no ranges, no top) the kernel
walks the whole factor in order: 0.2's sequential solve.

The passes are native C++ inside the Warp kernel: Warp's generated array
access wraps negative indices and multiplies by runtime strides on every
load, which made the same loops 2.7x slower (46.5 ms against 13.9 ms on the
99k-vertex bar, bench/NOTES.md).

The second thread is a POSIX thread made inside the kernel: ``pthread_create``
and ``pthread_join`` are passed in as addresses (a kernel's source cannot
include system headers). CPU only: the native body is empty when compiled
for CUDA.

Right-hand sides are ``(m, width)`` float64, row-major: column ``c`` of row
``i`` at ``i * width + c`` (3 k columns for k frames).
"""

import warp as wp

from .native_threads import ON_TWO_THREADS

_SPLIT_SOLVE = r"""
#if !defined(__CUDA_ARCH__)
    struct Pass {
        const int* rp; const int* ci; const double* rv; const int* cp; const int* ri; const double* cv;
        const double* dinv; double* x; int w; const int* ranges; int first; int last; int m;

        __attribute__((always_inline)) inline void row(int i, const int W) const {
            double* out = x + (long long)i * W;
            const int end = rp[i + 1];
            if (W == 3) {
                double a0 = out[0], a1 = out[1], a2 = out[2];
                for (int p = rp[i]; p < end; ++p) {
                    const double* s = x + 3LL * ci[p];
                    const double v = rv[p];
                    a0 -= v * s[0]; a1 -= v * s[1]; a2 -= v * s[2];
                }
                out[0] = a0; out[1] = a1; out[2] = a2;
            } else {
                for (int p = rp[i]; p < end; ++p) {
                    const double* s = x + (long long)ci[p] * W;
                    const double v = rv[p];
                    for (int c = 0; c < W; ++c) out[c] -= v * s[c];
                }
            }
        }
        __attribute__((always_inline)) inline void column(int j, const int W) const {
            double* out = x + (long long)j * W;
            const double d = dinv[j];
            const int start = cp[j];
            if (W == 3) {
                double a0 = out[0] * d, a1 = out[1] * d, a2 = out[2] * d;
                for (int p = cp[j + 1] - 1; p >= start; --p) {
                    const double* s = x + 3LL * ri[p];
                    const double v = cv[p];
                    a0 -= v * s[0]; a1 -= v * s[1]; a2 -= v * s[2];
                }
                out[0] = a0; out[1] = a1; out[2] = a2;
            } else {
                for (int c = 0; c < W; ++c) out[c] *= d;
                for (int p = cp[j + 1] - 1; p >= start; --p) {
                    const double* s = x + (long long)ri[p] * W;
                    const double v = cv[p];
                    for (int c = 0; c < W; ++c) out[c] -= v * s[c];
                }
            }
        }
        void forward_rows(int lo, int hi) const {
            if (w == 3) { for (int i = lo; i < hi; ++i) row(i, 3); }
            else { for (int i = lo; i < hi; ++i) row(i, w); }
        }
        void backward_columns(int lo, int hi) const {
            if (w == 3) { for (int j = hi - 1; j >= lo; --j) column(j, 3); }
            else { for (int j = hi - 1; j >= lo; --j) column(j, w); }
        }
        void forward_list(const int* nodes, int n) const {
            if (w == 3) { for (int q = 0; q < n; ++q) row(nodes[q], 3); }
            else { for (int q = 0; q < n; ++q) row(nodes[q], w); }
        }
        void backward_list(const int* nodes, int n) const {
            if (w == 3) { for (int q = n - 1; q >= 0; --q) column(nodes[q], 3); }
            else { for (int q = n - 1; q >= 0; --q) column(nodes[q], w); }
        }
        void forward_ranges() const { for (int q = first; q < last; ++q) forward_rows(ranges[2 * q], ranges[2 * q + 1]); }
        void backward_ranges() const {
            for (int q = first; q < last; ++q) backward_columns(ranges[2 * q], ranges[2 * q + 1]);
        }
    };
""" + ON_TWO_THREADS + r"""
    const int m = diag_inv.shape[0];
    Pass one{rowptr.data, cols.data, row_vals.data, colptr.data, rows.data, col_vals.data, diag_inv.data,
             b.data, width, ranges.data, 0, 0, m};
    if (width_b > 0) {  // two right-hand sides: each on a thread of its own, whole (the one-thread order)
        Pass other = one;
        other.x = b_b.data; other.w = width_b;
        auto run_all = [](void* p) -> void* {
            const Pass* pass = (const Pass*)p; pass->forward_rows(0, pass->m); pass->backward_columns(0, pass->m);
            return nullptr;
        };
        if (threads >= 2) {
            on_two_threads(run_all, &other, [&] { run_all(&one); });
        } else {
            run_all(&one);
            run_all(&other);
        }
    } else if (threads < 2 || create == 0) {
        one.forward_rows(0, m);
        one.backward_columns(0, m);
    } else {
        Pass two = one;
        one.first = 0; one.last = split;
        two.first = split; two.last = ranges.shape[0] / 2;
        auto run_forward = [](void* p) -> void* { ((const Pass*)p)->forward_ranges(); return nullptr; };
        auto run_backward = [](void* p) -> void* { ((const Pass*)p)->backward_ranges(); return nullptr; };
        on_two_threads(run_forward, &two, [&] { one.forward_ranges(); });
        one.forward_list(top.data, top.shape[0]);
        one.backward_list(top.data, top.shape[0]);
        on_two_threads(run_backward, &two, [&] { one.backward_ranges(); });
    }
#endif
"""


@wp.func_native(_SPLIT_SOLVE)
def _split_solve(
    rowptr: wp.array(dtype=wp.int32),
    cols: wp.array(dtype=wp.int32),
    row_vals: wp.array(dtype=wp.float64),
    colptr: wp.array(dtype=wp.int32),
    rows: wp.array(dtype=wp.int32),
    col_vals: wp.array(dtype=wp.float64),
    diag_inv: wp.array(dtype=wp.float64),
    ranges: wp.array(dtype=wp.int32),
    split: int,
    top: wp.array(dtype=wp.int32),
    threads: int,
    create: wp.uint64,
    join: wp.uint64,
    width: int,
    b: wp.array(dtype=wp.float64),
    width_b: int,
    b_b: wp.array(dtype=wp.float64),
): ...


@wp.kernel(enable_backward=False)
def split_solve_kernel(
    # inputs: strictly lower part of the postordered L by rows (CSR) and by columns (CSC), 1 / D
    rowptr: wp.array(dtype=wp.int32),  # (m + 1,)
    cols: wp.array(dtype=wp.int32),  # (nnz,)
    row_vals: wp.array(dtype=wp.float64),  # (nnz,)
    colptr: wp.array(dtype=wp.int32),  # (m + 1,)
    rows: wp.array(dtype=wp.int32),  # (nnz,)
    col_vals: wp.array(dtype=wp.float64),  # (nnz,)
    diag_inv: wp.array(dtype=wp.float64),  # (m,)
    # the split between two threads
    ranges: wp.array(dtype=wp.int32),  # (2 q,) column ranges [lo, hi) of disjoint subtrees
    split: int,  # ranges [0, split) are the first thread's, [split, q) the second's
    top: wp.array(dtype=wp.int32),  # (t,) the other columns, increasing
    threads: int,  # 1: every column on this thread, in order; 2: the split
    create: wp.uint64,  # address of pthread_create (0: one thread)
    join: wp.uint64,  # address of pthread_join
    width: int,  # 3 k
    # in: right-hand sides, contiguous (m * width,); out: solutions
    b: wp.array(dtype=wp.float64),
    width_b: int,  # > 0: a second right-hand side b_b of 3 kb columns, solved whole on the second thread
    b_b: wp.array(dtype=wp.float64),  # (m * width_b,), in and out as b
):
    """Both passes for k frames with the simplicial factor, split over two
    threads by subtree, or two right-hand sides each on a thread of its own.
    Launched with dim 1 on the CPU."""
    _split_solve(rowptr, cols, row_vals, colptr, rows, col_vals, diag_inv, ranges, split, top, threads, create,
                 join, width, b, width_b, b_b)
