"""Forward and backward substitution with the ``L D L^T`` factor in postorder
on the CPU, both passes split over two threads by subtree.

The elimination tree (in postorder: every subtree a contiguous range of
columns) is split at set-up into disjoint subtrees for two threads and the
*top* above them (``warpmorph.solve.subtrees.split_subtrees``). Both passes
read one copy of L, by columns (CSC), so the second pass finds much of it in
cache (a copy by rows as well doubled what a frame reads: the horse's solve
is bound by it). Forward column by column: a finished value is subtracted
from the rows below it (its ancestors), in increasing order, so every row
takes its columns in increasing order, the sum of a pass by rows; a subtree's
columns only reach rows of their own subtree or of the top, so each thread
writes only its subtree's rows, and the top's rows, which read everything,
gather their whole rows (a CSR copy of the top rows only) after the join.
Backward by columns: the top first, then the subtrees, which only read rows
above them, accumulating in registers. Either way every entry of the
solution is summed in one order, with one thread or two. With one thread (no
ranges, no top) the kernel walks the whole factor in order: 0.2's
sequential solve.

The passes are native C++ inside the Warp kernel: Warp's generated array
access wraps negative indices and multiplies by runtime strides on every
load, which made the same loops 2.7x slower (46.5 ms against 13.9 ms on the
99k-vertex bar, bench/NOTES.md).

The second thread is the process's helper thread (``warpmorph.solve.worker``),
or a POSIX thread made inside the kernel (``pthread_create`` and
``pthread_join`` passed in as addresses: a kernel's source cannot include
system headers): ``kernels/native_threads.py``. CPU only: the native body is
empty when compiled for CUDA.

Right-hand sides are ``(m, width)`` float64, row-major: column ``c`` of row
``i`` at ``i * width + c`` (3 k columns for k frames).
"""

import warp as wp

from .native_threads import ON_TWO_THREADS_WORKER

_SPLIT_SOLVE = r"""
#if !defined(__CUDA_ARCH__)
    struct Pass {
        const int* tp; const int* tc; const double* tv; const int* cp; const int* ri; const double* cv;
        const double* dinv; double* x; int w; const int* ranges; int first; int last; int m; const int* top; int nt;

        // forward, column j (its value final): subtract L_ij x_j from the rows i < limit below it,
        // in increasing i (every row then takes its columns in increasing order: the row-by-row sum)
        __attribute__((always_inline)) inline void push(int j, int limit, const int W) const {
            const int end = cp[j + 1];
            if (W == 3) {
                const double s0 = x[3LL * j], s1 = x[3LL * j + 1], s2 = x[3LL * j + 2];
                for (int p = cp[j]; p < end; ++p) {
                    const int i = ri[p];
                    if (i >= limit) break;
                    double* out = x + 3LL * i;
                    const double v = cv[p];
                    out[0] -= v * s0; out[1] -= v * s1; out[2] -= v * s2;
                }
            } else {
                const double* s = x + (long long)j * W;
                for (int p = cp[j]; p < end; ++p) {
                    const int i = ri[p];
                    if (i >= limit) break;
                    double* out = x + (long long)i * W;
                    const double v = cv[p];
                    for (int c = 0; c < W; ++c) out[c] -= v * s[c];
                }
            }
        }
        // forward, top row q (row top[q]): its whole row of L (CSR of the top rows), in increasing columns
        __attribute__((always_inline)) inline void row(int q, const int W) const {
            double* out = x + (long long)top[q] * W;
            const int end = tp[q + 1];
            if (W == 3) {
                double a0 = out[0], a1 = out[1], a2 = out[2];
                for (int p = tp[q]; p < end; ++p) {
                    const double* s = x + 3LL * tc[p];
                    const double v = tv[p];
                    a0 -= v * s[0]; a1 -= v * s[1]; a2 -= v * s[2];
                }
                out[0] = a0; out[1] = a1; out[2] = a2;
            } else {
                for (int p = tp[q]; p < end; ++p) {
                    const double* s = x + (long long)tc[p] * W;
                    const double v = tv[p];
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
        // widths known when compiled: one frame (3) and a batch's chunk of 16 frames (48), whose rows
        // then stay in vector registers (each entry still takes the same operations in the same order)
        void forward_columns(int lo, int hi, int limit) const {
            if (w == 3) { for (int j = lo; j < hi; ++j) push(j, limit, 3); }
            else if (w == 48) { for (int j = lo; j < hi; ++j) push(j, limit, 48); }
            else { for (int j = lo; j < hi; ++j) push(j, limit, w); }
        }
        void backward_columns(int lo, int hi) const {
            if (w == 3) { for (int j = hi - 1; j >= lo; --j) column(j, 3); }
            else if (w == 48) { for (int j = hi - 1; j >= lo; --j) column(j, 48); }
            else { for (int j = hi - 1; j >= lo; --j) column(j, w); }
        }
        void forward_top() const {
            if (w == 3) { for (int q = 0; q < nt; ++q) row(q, 3); }
            else { for (int q = 0; q < nt; ++q) row(q, w); }
        }
        void backward_top() const {
            if (w == 3) { for (int q = nt - 1; q >= 0; --q) column(top[q], 3); }
            else { for (int q = nt - 1; q >= 0; --q) column(top[q], w); }
        }
        // a subtree's columns push only into its own rows (the rows of L below a column are its
        // ancestors: in the subtree, or in the top, above hi), the top rows gather after the join
        void forward_ranges() const {
            for (int q = first; q < last; ++q) forward_columns(ranges[2 * q], ranges[2 * q + 1], ranges[2 * q + 1]);
        }
        void backward_ranges() const {
            for (int q = first; q < last; ++q) backward_columns(ranges[2 * q], ranges[2 * q + 1]);
        }
    };
""" + ON_TWO_THREADS_WORKER + r"""
    const int m = diag_inv.shape[0];
    Pass one{top_rowptr.data, top_cols.data, top_vals.data, colptr.data, rows.data, col_vals.data, diag_inv.data,
             b.data, width, ranges.data, 0, 0, m, top.data, top.shape[0]};
    if (width_b > 0) {  // two right-hand sides: each on a thread of its own, whole (the one-thread order)
        Pass other = one;
        other.x = b_b.data; other.w = width_b;
        auto run_all = [](void* p) -> void* {
            const Pass* pass = (const Pass*)p; pass->forward_columns(0, pass->m, pass->m);
            pass->backward_columns(0, pass->m);
            return nullptr;
        };
        if (threads >= 2) {
            on_two_threads(run_all, &other, [&] { run_all(&one); });
        } else {
            run_all(&one);
            run_all(&other);
        }
    } else if (threads < 2 || (create == 0 && worker == 0)) {
        one.forward_columns(0, m, m);
        one.backward_columns(0, m);
    } else {
        Pass two = one;
        one.first = 0; one.last = split;
        two.first = split; two.last = ranges.shape[0] / 2;
        auto run_forward = [](void* p) -> void* { ((const Pass*)p)->forward_ranges(); return nullptr; };
        auto run_backward = [](void* p) -> void* { ((const Pass*)p)->backward_ranges(); return nullptr; };
        on_two_threads(run_forward, &two, [&] { one.forward_ranges(); });
        one.forward_top();
        one.backward_top();
        on_two_threads(run_backward, &two, [&] { one.backward_ranges(); });
    }
#endif
"""


@wp.func_native(_SPLIT_SOLVE)
def _split_solve(
    top_rowptr: wp.array(dtype=wp.int32),
    top_cols: wp.array(dtype=wp.int32),
    top_vals: wp.array(dtype=wp.float64),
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
    worker: wp.uint64,
    width: int,
    b: wp.array(dtype=wp.float64),
    width_b: int,
    b_b: wp.array(dtype=wp.float64),
): ...


@wp.kernel(enable_backward=False)
def split_solve_kernel(
    # inputs: the rows of the top (``top``, in that order) of the strictly lower part of the
    # postordered L (CSR), all of it by columns (CSC, sorted rows), 1 / D
    top_rowptr: wp.array(dtype=wp.int32),  # (t + 1,)
    top_cols: wp.array(dtype=wp.int32),  # (nnz of the top rows,)
    top_vals: wp.array(dtype=wp.float64),  # (nnz of the top rows,)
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
    worker: wp.uint64,  # the helper thread's control block (warpmorph.solve.worker.address(); 0: none)
    width: int,  # 3 k
    # in: right-hand sides, contiguous (m * width,); out: solutions
    b: wp.array(dtype=wp.float64),
    width_b: int,  # > 0: a second right-hand side b_b of 3 kb columns, solved whole on the second thread
    b_b: wp.array(dtype=wp.float64),  # (m * width_b,), in and out as b
):
    """Both passes for k frames with the simplicial factor, split over two
    threads by subtree, or two right-hand sides each on a thread of its own.
    Launched with dim 1 on the CPU."""
    _split_solve(top_rowptr, top_cols, top_vals, colptr, rows, col_vals, diag_inv, ranges, split, top, threads, create,
                 join, worker, width, b, width_b, b_b)
