"""Frames as combinations of solved frames, ``out[i] = nodes[0] + sum_{j >= 1}
weights[i, j] (nodes[j] - nodes[0])`` (``warpmorph/frame/interpolation.py``),
on the CPU in native C++ on two threads. The differences keep the sums as
exact as the frames' motion, wherever the mesh lies: far from the origin the
coordinates' own digits would swamp a plain ``sum_j weights[i, j] nodes[j]``
(a bar of diagonal 10 at 1e7). Row ``bare`` gets the sum without ``nodes[0]``
added, so that its caller can compare it with a solved frame's difference.

Each thread takes half of the columns (a frame's 3 n coordinates) and walks
them in blocks of ``B`` columns: a block of every solved frame (K x B
doubles, 32 KB at K = 16) stays in cache while each output frame's block is
summed over j in increasing order, so every entry is the same sum with one
thread or two. numpy's matmul gave the same sums at this cost, but its BLAS
threads spin after each call and then took the cores from the next batch's
solves (a face-scan batch(64): 89 against 52 ms, ``bench/NOTES.md``, sixth
session). CPU only: the native body is empty when compiled for CUDA.
"""

import warp as wp

from .native_threads import ON_TWO_THREADS_WORKER

_COMBINE = r"""
#if !defined(__CUDA_ARCH__)
""" + ON_TWO_THREADS_WORKER + r"""
    struct Part { const double* w; const double* nodes; double* out; long long k, count, width, lo, hi, bare; };
    // two output frames at a time, eight columns at a time, their sums in registers: each solved
    // frame's eight entries are loaded once for both (the sums of a plain loop went through memory)
    auto run = [](const Part* p) {
        const long long B = 256;
        for (long long c0 = p->lo; c0 < p->hi; c0 += B) {
            const long long c1 = c0 + B < p->hi ? c0 + B : p->hi;
            for (long long i = 0; i < p->k; i += 2) {
                const bool pair = i + 1 < p->k;
                const double* __restrict__ wa = p->w + i * p->count;
                const double* __restrict__ wb = pair ? wa + p->count : wa;
                double* __restrict__ oa = p->out + i * p->width;
                double* __restrict__ ob = pair ? oa + p->width : oa;
                const bool bare_a = i == p->bare, bare_b = i + 1 == p->bare;
                long long c = c0;
                for (; c + 8 <= c1; c += 8) {
                    double sa[8], sb[8], base[8];
                    const double* __restrict__ n0 = p->nodes + c;
                    for (int u = 0; u < 8; ++u) { base[u] = n0[u]; sa[u] = 0.0; sb[u] = 0.0; }
                    for (long long j = 1; j < p->count; ++j) {
                        const double* __restrict__ nj = p->nodes + j * p->width + c;
                        const double a = wa[j], b = wb[j];
                        for (int u = 0; u < 8; ++u) {
                            const double d = nj[u] - base[u];
                            sa[u] += a * d;
                            sb[u] += b * d;
                        }
                    }
                    for (int u = 0; u < 8; ++u) __builtin_nontemporal_store(bare_a ? sa[u] : base[u] + sa[u], oa + c + u);
                    if (pair) for (int u = 0; u < 8; ++u) __builtin_nontemporal_store(bare_b ? sb[u] : base[u] + sb[u], ob + c + u);
                }
                for (; c < c1; ++c) {  // the last few columns, the same sums one at a time
                    const double base = p->nodes[c];
                    double sa = 0.0, sb = 0.0;
                    for (long long j = 1; j < p->count; ++j) {
                        const double d = p->nodes[j * p->width + c] - base;
                        sa += wa[j] * d;
                        sb += wb[j] * d;
                    }
                    oa[c] = bare_a ? sa : base + sa;
                    if (pair) ob[c] = bare_b ? sb : base + sb;
                }
            }
        }
        // non-temporal stores are weakly ordered: drain them before the join (and the caller) reads the frames
        __atomic_thread_fence(__ATOMIC_SEQ_CST);
    };
    const long long k = out.shape[0], width = out.shape[1], count = nodes.shape[0];
    Part all{weights.data, nodes.data, out.data, k, count, width, 0, width, bare};
    if (threads == 2 && width >= 2 * 256 && k > 0 && count > 0) {
        const long long half = (width / 2 + 255) / 256 * 256;  // a block boundary, so each block is one thread's
        Part first = all, second = all;
        first.hi = half;
        second.lo = half;
        struct Job { decltype(run)* fn; Part part; };
        Job other{&run, second};
        auto run_job = [](void* p) -> void* { const Job* j = (const Job*)p; (*j->fn)(&j->part); return nullptr; };
        on_two_threads(run_job, &other, [&] { run(&first); });
    } else if (k > 0 && count > 0) {
        run(&all);
    }
#endif
"""


@wp.func_native(_COMBINE)
def _combine(
    weights: wp.array2d(dtype=wp.float64),
    nodes: wp.array2d(dtype=wp.float64),
    threads: int,
    create: wp.uint64,
    join: wp.uint64,
    worker: wp.uint64,
    bare: int,
    out: wp.array2d(dtype=wp.float64),
): ...


@wp.kernel(enable_backward=False)
def cpu_combine_frames_kernel(
    # inputs, each contiguous
    weights: wp.array2d(dtype=wp.float64),  # (k, K) the weight of solved frame j in frame i
    nodes: wp.array2d(dtype=wp.float64),  # (K, 3 n) the solved frames, flat
    threads: int,  # 2: half the columns on a second thread; 1: all on this one
    create: wp.uint64,  # address of pthread_create (0: none)
    join: wp.uint64,  # address of pthread_join
    worker: wp.uint64,  # the helper thread's control block (warpmorph.solve.worker.address(); 0: none)
    bare: int,  # the row written without nodes[0] added (-1: none)
    # outputs
    out: wp.array2d(dtype=wp.float64),  # (k, 3 n) the frames, flat
):
    """``out[i] = nodes[0] + sum_{j >= 1} weights[i, j] (nodes[j] - nodes[0])``
    (row ``bare`` without ``nodes[0] +``), each entry summed over j in
    increasing order whatever the threads; ``weights[:, 0]`` is not read.
    Launched with dim 1 on the CPU."""
    _combine(weights, nodes, threads, create, join, worker, bare, out)
