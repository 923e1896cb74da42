"""Forward and backward substitution with an ``L D L^T`` factor, three
right-hand-side columns (x, y, z) per frame.

``L`` is unit lower triangular; its strictly lower part is given twice, by
rows (CSR: the forward pass ``L y = b`` gathers ``y_i = b_i - sum_j L_ij y_j``)
and by columns (CSC: the backward pass ``L^T x = D^-1 y`` gathers
``x_j = y_j / d_j - sum_i L_ij x_i``), so both passes stream their entries in
order and accumulate in registers.

Two schedules:

- *sequential* (``ldl_sequential_*``): one thread walks the whole factor, the
  fastest order on a CPU core. Plain ``while`` loops over flat ``float64``
  arrays: Warp's dynamic ``range`` loops and ``vec3d`` element access compile
  to slower C++ (measured, bench/NOTES.md).
- *level-scheduled* (``ldl_level_*``): rows of one level of the dependency
  graph are independent. A wide level is one launch with a thread per row; a
  run of thin levels is one launch in which a block walks its rows in order,
  its threads sharing each row's entries and summing them with a tile
  reduction. The GPU path; it runs unchanged on the CPU backend (block width 1).

Right-hand sides are laid out ``(m, k)``: the frames of one unknown sit side
by side.
"""

import warp as wp


@wp.kernel(enable_backward=False)
def ldl_sequential_one_kernel(
    # inputs: strictly lower part of L by rows (CSR) and by columns (CSC), 1 / D
    rowptr: wp.array(dtype=wp.int32),  # (m + 1,)
    cols: wp.array(dtype=wp.int32),  # (nnz,)
    row_vals: wp.array(dtype=wp.float64),  # (nnz,)
    colptr: wp.array(dtype=wp.int32),  # (m + 1,)
    rows: wp.array(dtype=wp.int32),  # (nnz,)
    col_vals: wp.array(dtype=wp.float64),  # (nnz,)
    diag_inv: wp.array(dtype=wp.float64),  # (m,)
    # in: right-hand side (x, y, z of row i at 3 i .. 3 i + 2); out: solution
    b: wp.array(dtype=wp.float64),  # (3 m,)
):
    """One frame, launched with dim 1."""
    m = diag_inv.shape[0]
    i = int(0)
    p = int(0)
    while i < m:
        a0 = b[3 * i]
        a1 = b[3 * i + 1]
        a2 = b[3 * i + 2]
        end = rowptr[i + 1]
        while p < end:
            c = 3 * cols[p]
            v = row_vals[p]
            a0 = a0 - v * b[c]
            a1 = a1 - v * b[c + 1]
            a2 = a2 - v * b[c + 2]
            p += 1
        b[3 * i] = a0
        b[3 * i + 1] = a1
        b[3 * i + 2] = a2
        i += 1
    j = m - 1
    p = colptr[m] - 1
    while j >= 0:
        d = diag_inv[j]
        a0 = b[3 * j] * d
        a1 = b[3 * j + 1] * d
        a2 = b[3 * j + 2] * d
        start = colptr[j]
        while p >= start:
            r = 3 * rows[p]
            v = col_vals[p]
            a0 = a0 - v * b[r]
            a1 = a1 - v * b[r + 1]
            a2 = a2 - v * b[r + 2]
            p -= 1
        b[3 * j] = a0
        b[3 * j + 1] = a1
        b[3 * j + 2] = a2
        j -= 1


@wp.kernel(enable_backward=False)
def ldl_sequential_many_kernel(
    # inputs: as ldl_sequential_one_kernel
    rowptr: wp.array(dtype=wp.int32),  # (m + 1,)
    cols: wp.array(dtype=wp.int32),  # (nnz,)
    row_vals: wp.array(dtype=wp.float64),  # (nnz,)
    colptr: wp.array(dtype=wp.int32),  # (m + 1,)
    rows: wp.array(dtype=wp.int32),  # (nnz,)
    col_vals: wp.array(dtype=wp.float64),  # (nnz,)
    diag_inv: wp.array(dtype=wp.float64),  # (m,)
    width: int,  # 3 k: columns of the right-hand side (k frames)
    # in: right-hand sides (column c of row i at i * width + c); out: solutions
    b: wp.array(dtype=wp.float64),  # (m * width,)
):
    """k frames in one pass over the factor, launched with dim 1: each entry
    of L is read once and applied to all 3 k columns."""
    m = diag_inv.shape[0]
    i = int(0)
    p = int(0)
    while i < m:
        out = i * width
        end = rowptr[i + 1]
        while p < end:
            src = cols[p] * width
            v = row_vals[p]
            c = int(0)
            while c < width:
                b[out + c] = b[out + c] - v * b[src + c]
                c += 1
            p += 1
        i += 1
    j = m - 1
    p = colptr[m] - 1
    while j >= 0:
        out = j * width
        d = diag_inv[j]
        c = int(0)
        while c < width:
            b[out + c] = b[out + c] * d
            c += 1
        start = colptr[j]
        while p >= start:
            src = rows[p] * width
            v = col_vals[p]
            c = int(0)
            while c < width:
                b[out + c] = b[out + c] - v * b[src + c]
                c += 1
            p -= 1
        j -= 1


@wp.kernel(enable_backward=False)
def ldl_level_rows_kernel(
    # inputs
    indptr: wp.array(dtype=wp.int32),  # (m + 1,) CSR (forward) or CSC (backward) of L's strict part
    indices: wp.array(dtype=wp.int32),  # (nnz,)
    vals: wp.array(dtype=wp.float64),  # (nnz,)
    scale: wp.array(dtype=wp.float64),  # (m,) 1 / D (backward) or unused (forward)
    use_scale: int,  # 1: backward pass, x_r = b_r / d_r - sum; 0: forward, x_r = b_r - sum
    schedule: wp.array(dtype=wp.int32),  # (m,) rows grouped by level
    first: int,  # where this launch's rows start in schedule
    # in: right-hand sides; out: the rows of this level solved
    x: wp.array2d(dtype=wp.vec3d),  # (m, k)
):
    """One wide level: a thread per (row, frame), launched over (rows, k)."""
    q, frame = wp.tid()
    r = schedule[first + q]
    acc = x[r, frame]
    if use_scale == 1:
        acc = acc * scale[r]
    p = indptr[r]
    end = indptr[r + 1]
    while p < end:
        acc = acc - vals[p] * x[indices[p], frame]
        p += 1
    x[r, frame] = acc


@wp.kernel(enable_backward=False)
def ldl_level_chain_kernel(
    # inputs: as ldl_level_rows_kernel
    indptr: wp.array(dtype=wp.int32),  # (m + 1,)
    indices: wp.array(dtype=wp.int32),  # (nnz,)
    vals: wp.array(dtype=wp.float64),  # (nnz,)
    scale: wp.array(dtype=wp.float64),  # (m,)
    use_scale: int,
    schedule: wp.array(dtype=wp.int32),  # (m,)
    first: int,  # the run's rows are schedule[first:last], in dependency order
    last: int,
    # in: right-hand sides; out: the run's rows solved
    x: wp.array2d(dtype=wp.vec3d),  # (m, k)
):
    """A run of thin levels: one block per frame walks the rows in order.

    The block's threads split each row's entries and sum them with a tile
    reduction. Every thread writes the row's result itself, so later rows of
    the run read values that the reading thread wrote: no barrier is needed
    beyond the one inside the reduction. Launched tiled over (k,).
    """
    frame, lane = wp.tid()
    step = wp.block_dim()
    q = first
    while q < last:
        r = schedule[q]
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


@wp.kernel(enable_backward=False)
def dependency_levels_kernel(
    # inputs
    indptr: wp.array(dtype=wp.int32),  # (m + 1,) CSR (forward) or CSC (backward) of L's strict part
    indices: wp.array(dtype=wp.int32),  # (nnz,)
    backward: int,  # 0: row i needs the rows before it; 1: row j needs the rows after it
    # outputs
    level_out: wp.array(dtype=wp.int32),  # (m,) 0 for rows that need nothing
):
    """The level of each row in its pass's dependency graph, one thread
    walking the rows in dependency order (launched with dim 1)."""
    m = level_out.shape[0]
    q = int(0)
    while q < m:
        r = q
        if backward == 1:
            r = m - 1 - q
        level = int(0)
        p = indptr[r]
        end = indptr[r + 1]
        while p < end:
            level = wp.max(level, level_out[indices[p]] + 1)
            p += 1
        level_out[r] = level
        q += 1
