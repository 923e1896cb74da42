"""Forward and backward substitution with an ``L D L^T`` factor, three
right-hand-side columns (x, y, z) per frame, by chains of the elimination
tree (the GPU path).

``L`` is unit lower triangular; its strictly lower part is given twice, by
rows (CSR: the forward pass ``L y = b`` gathers ``y_i = b_i - sum_j L_ij y_j``)
and by columns (CSC: the backward pass ``L^T x = D^-1 y`` gathers
``x_j = y_j / d_j - sum_i L_ij x_i``), so both passes stream their entries in
order and accumulate in registers.

The tree is cut into chains (paths whose nodes have one child each: a
separator of the nested-dissection order is one chain); chains of one level
of the contracted tree are independent, one launch runs them all, a block per
chain. It runs unchanged on the CPU backend (block width 1). The CPU's own
loops (one thread walking the whole factor, or two splitting it by subtree)
are in ``subtree_solve.py``.

Right-hand sides are laid out ``(m, k)``: the frames of one unknown sit side
by side.
"""

import warp as wp


@wp.kernel(enable_backward=False)
def ldl_chains_kernel(
    # inputs
    indptr: wp.array(dtype=wp.int32),  # (m + 1,) CSR (forward) or CSC (backward) of L's strict part
    indices: wp.array(dtype=wp.int32),  # (nnz,)
    vals: wp.array(dtype=wp.float64),  # (nnz,)
    scale: wp.array(dtype=wp.float64),  # (m,) 1 / D (backward) or unused (forward)
    use_scale: int,  # 1: backward pass, x_r = b_r / d_r - sum; 0: forward, x_r = b_r - sum
    chain_rows: wp.array(dtype=wp.int32),  # (m,) the rows of every chain, each chain in its pass's order
    chain_start: wp.array(dtype=wp.int32),  # (c + 1,) where each chain's rows start in chain_rows
    first_chain: int,  # this launch runs chains first_chain, first_chain + 1, ...
    # in: right-hand sides; out: the launch's rows solved
    x: wp.array2d(dtype=wp.vec3d),  # (m, k)
):
    """One block per (chain, frame) walks the chain's rows in order.

    A chain is a path of the elimination tree: each of its rows needs only
    the rows before it in the chain and rows of chains finished by earlier
    launches. The block's threads split each row's entries and sum them with a
    tile reduction. Every thread writes the row's result itself, so later
    rows of the chain read values that the reading thread wrote: no barrier
    is needed beyond the one inside the reduction. Launched tiled over
    (chains, k).
    """
    block, frame, lane = wp.tid()
    step = wp.block_dim()
    c = first_chain + block
    q = chain_start[c]
    last = chain_start[c + 1]
    while q < last:
        r = chain_rows[q]
        own = x[r, frame]  # read before the reduction's barrier, written after it
        acc = wp.vec3d()
        p = indptr[r] + lane
        end = indptr[r + 1]
        while p < end:
            acc = acc + vals[p] * x[indices[p], frame]
            p += step
        total = wp.tile_sum(wp.tile(acc, preserve_type=True))[0]
        if use_scale == 1:
            own = own * scale[r]
        x[r, frame] = own - total
        q += 1
