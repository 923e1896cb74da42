"""The dense part of a supernodal ``L D L^T`` substitution: each supernode's
unit lower triangle, solved by one block per (supernode, frame).

A supernode is a range of consecutive factor columns ``[c0, c0 + s)``; its
triangle ``T`` (``T[i, j] = L[c0 + i, c0 + j]``, ``i > j``, explicit zeros
where the supernode was relaxed) is stored as one dense ``s x s`` square,
column-major: the strictly lower half holds ``T`` by columns (the forward
pass reads a column at a time), the strictly upper half holds ``T^T``
(``square[i * s + j] = T[i, j]``: the backward pass reads a row of ``T`` at a
time). Entries outside the triangle (the rest of L) are applied by the
row-gather kernel of ``triangular_solve`` before the forward triangle and
before the backward one.

Both passes go by panels of ``PANEL`` columns. Forward: the first warp solves
the panel's small triangle (each lane owns one row), then every thread of the
block updates the rows below the panel with the panel's columns (a dense
matrix-vector product). Backward mirrors it from the last panel up. The
supernode's right-hand side is staged in shared memory; a block synchronises
three times per panel (the panel's square block is staged in shared
memory first, so the warp's column steps read no global memory), not once
per column.

The same native loops run on Warp's CPU backend with one thread per block
(the lane loops then cover every row), which is how they are tested.
"""

import warp as wp

#: Columns of the largest supernode (its right-hand side, 3 doubles a row, sits in shared memory: 24 KiB,
#: with 8 KiB for a panel's block).
MAX_SUPERNODE = 1024
#: Columns per panel: one warp.
PANEL = 32

_TRIANGLES = r"""
#if defined(__CUDA_ARCH__)
    __shared__ double sx[3 * MAX_SN];
    __shared__ double tp[PANEL_W * PANEL_W];
    #define SN_SYNC() __syncthreads()
    #define SN_WARP_SYNC() __syncwarp()
#else
    double sx[3 * MAX_SN];
    double tp[PANEL_W * PANEL_W];
    #define SN_SYNC()
    #define SN_WARP_SYNC()
#endif
    const int nt = threads;
    const int lane = tid % nt;
    const int block = tid / nt;
    const int k = x.shape[1];
    const int frame = block % k;
    const int sn = first + block / k;
    const int c0 = sn_col0.data[sn];
    const int s = sn_size.data[sn];
    const double* __restrict__ sq = squares.data + sq_start.data[sn];
    double* xs = reinterpret_cast<double*>(x.data);  // row r, frame f at 3 * (r * k + f)
    const int wl = nt < PANEL_W ? nt : PANEL_W;  // lanes of the panel warp (1 on the CPU)
    for (int i = lane; i < s; i += nt) {
        const double* src = xs + 3 * ((long long)(c0 + i) * k + frame);
        sx[3 * i] = src[0]; sx[3 * i + 1] = src[1]; sx[3 * i + 2] = src[2];
    }
    SN_SYNC();
    if (backward == 0) {
        for (int j0 = 0; j0 < s; j0 += PANEL_W) {
            const int pw = (s - j0) < PANEL_W ? (s - j0) : PANEL_W;
            for (int e = lane; e < pw * pw; e += nt)  // the panel's square block, staged by every thread
                tp[e] = sq[(long long)(j0 + e / pw) * s + j0 + e % pw];
            SN_SYNC();
            if (lane < wl) {
                for (int jj = 0; jj < pw; ++jj) {
                    const int j = j0 + jj;
                    const double y0 = sx[3 * j], y1 = sx[3 * j + 1], y2 = sx[3 * j + 2];
                    for (int r = jj + 1 + lane; r < pw; r += wl) {
                        const int i = j0 + r;
                        const double v = tp[jj * pw + r];
                        sx[3 * i] -= v * y0; sx[3 * i + 1] -= v * y1; sx[3 * i + 2] -= v * y2;
                    }
                    SN_WARP_SYNC();
                }
            }
            SN_SYNC();
            for (int i = j0 + pw + lane; i < s; i += nt) {
                double a0 = 0.0, a1 = 0.0, a2 = 0.0;
                for (int jj = 0; jj < pw; ++jj) {
                    const int j = j0 + jj;
                    const double v = sq[(long long)j * s + i];
                    a0 += v * sx[3 * j]; a1 += v * sx[3 * j + 1]; a2 += v * sx[3 * j + 2];
                }
                sx[3 * i] -= a0; sx[3 * i + 1] -= a1; sx[3 * i + 2] -= a2;
            }
            SN_SYNC();
        }
    } else {
        const int panels = (s + PANEL_W - 1) / PANEL_W;
        for (int p = panels - 1; p >= 0; --p) {
            const int j0 = p * PANEL_W;
            const int pw = (s - j0) < PANEL_W ? (s - j0) : PANEL_W;
            for (int e = lane; e < pw * pw; e += nt)
                tp[e] = sq[(long long)(j0 + e / pw) * s + j0 + e % pw];
            SN_SYNC();
            if (lane < wl) {
                for (int ii = pw - 1; ii >= 0; --ii) {
                    const int i = j0 + ii;
                    const double y0 = sx[3 * i], y1 = sx[3 * i + 1], y2 = sx[3 * i + 2];
                    for (int r = lane; r < ii; r += wl) {
                        const int j = j0 + r;
                        const double v = tp[ii * pw + r];
                        sx[3 * j] -= v * y0; sx[3 * j + 1] -= v * y1; sx[3 * j + 2] -= v * y2;
                    }
                    SN_WARP_SYNC();
                }
            }
            SN_SYNC();
            for (int j = lane; j < j0; j += nt) {
                double a0 = 0.0, a1 = 0.0, a2 = 0.0;
                for (int ii = 0; ii < pw; ++ii) {
                    const int i = j0 + ii;
                    const double v = sq[(long long)i * s + j];
                    a0 += v * sx[3 * i]; a1 += v * sx[3 * i + 1]; a2 += v * sx[3 * i + 2];
                }
                sx[3 * j] -= a0; sx[3 * j + 1] -= a1; sx[3 * j + 2] -= a2;
            }
            SN_SYNC();
        }
    }
    for (int i = lane; i < s; i += nt) {
        double* dst = xs + 3 * ((long long)(c0 + i) * k + frame);
        dst[0] = sx[3 * i]; dst[1] = sx[3 * i + 1]; dst[2] = sx[3 * i + 2];
    }
    #undef SN_SYNC
    #undef SN_WARP_SYNC
""".replace("MAX_SN", str(MAX_SUPERNODE)).replace("PANEL_W", str(PANEL))


@wp.func_native(_TRIANGLES)
def _triangles(
    sn_col0: wp.array(dtype=wp.int32),
    sn_size: wp.array(dtype=wp.int32),
    sq_start: wp.array(dtype=wp.int64),
    squares: wp.array(dtype=wp.float64),
    backward: int,
    first: int,
    threads: int,
    tid: int,
    x: wp.array2d(dtype=wp.vec3d),
): ...


@wp.kernel(enable_backward=False)
def supernode_triangles_kernel(
    # inputs
    sn_col0: wp.array(dtype=wp.int32),  # (S,) first factor column of each supernode (supernodes by level)
    sn_size: wp.array(dtype=wp.int32),  # (S,) its columns, s <= MAX_SUPERNODE
    sq_start: wp.array(dtype=wp.int64),  # (S,) where each supernode's s x s square starts in squares
    squares: wp.array(dtype=wp.float64),  # (sum s^2,) T by columns below the diagonal, T^T above it
    backward: int,  # 0: forward, T y = b; 1: backward, T^T x = b
    first: int,  # this launch runs supernodes first, first + 1, ...
    threads: int,  # threads per block (the launch's block_dim; 1 on the CPU)
    # in: right-hand sides, the rows outside the triangles already applied; out: the supernodes' rows solved
    x: wp.array2d(dtype=wp.vec3d),  # (m, k)
):
    """One block per (supernode, frame); launched over supernodes * k * threads
    with ``block_dim=threads``. Supernodes of one launch are independent."""
    tid = wp.tid()
    _triangles(sn_col0, sn_size, sq_start, squares, backward, first, threads, tid, x)
