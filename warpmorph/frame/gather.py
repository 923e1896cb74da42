"""The gather plan: which per-face shares each row of the solver sums, and
where each solved row goes, in the solver's own row order."""

from dataclasses import dataclass

import numpy as np
import warp as wp


@dataclass
class GatherPlan:
    """Warp arrays on the kernels' device.

    Attributes
    ----------
    slot_offsets : (m + 1,) int32, CSR over the solver's rows
    slots : (s,) int32, the entries ``j * rows + k`` of the per-face shares
        that each row sums, in increasing order
    slot_row : (f * rows,) int32, the solver row of each per-face share, -1
        for a share of a fixed unknown (``slots`` inverted, for the CPU loop
        that adds each share to its row as it is made)
    anchor_rhs_source, anchor_rhs_target : (m,) vec3d, ``H_fa p`` and ``H_fa q``
        of each row (normalised coordinates)
    anchor_rows : (a,) int32, the rows where either is not zero (the
        neighbours of the anchors), increasing
    anchor_row_source, anchor_row_target : (a,) vec3d, their ``H_fa p``, ``H_fa q``
    solution_row : (n,) int32, the solver row of each vertex, -1 for a vertex
        on its linear path
    split_face : int, the CPU face loop of one frame on two threads: faces
        ``[0, split_face)`` on one, the rest on the other (0: one thread)
    defer_slot : (f * rows - split_face * rows,) int32, for each share of the
        second thread's faces its place in the deferred list, -1 where its row
        gets no share of the first thread's faces (the second adds it straight)
    defer_row : (d,) int32, the row of each deferred share, in slot order:
        added after the join, after the first thread's, as one thread sums them
    """

    slot_offsets: wp.array
    slots: wp.array
    slot_row: wp.array
    anchor_rhs_source: wp.array
    anchor_rhs_target: wp.array
    solution_row: wp.array
    anchor_rows: wp.array
    anchor_row_source: wp.array
    anchor_row_target: wp.array
    split_face: int = 0
    defer_slot: wp.array = None
    defer_row: wp.array = None


def face_split(slot_row, rows):
    """Faces of one frame for two threads, each share summed in the order of
    one thread: faces ``[0, split)`` on the first; of the second's shares, those
    whose row the first also adds to are deferred (kept aside, added after the
    join in slot order), the others added straight (no row is written by both).

    Parameters
    ----------
    slot_row : (f * rows,) int, the solver row of each share, -1 for none
    rows : int, shares a face

    Returns
    -------
    split : int, the first face of the second thread (half the faces)
    defer_slot : (f * rows - split * rows,) int32, the deferred index of each
        of the second thread's shares, -1 if added straight
    defer_row : (d,) int32, the row of each deferred share
    """
    slot_row = np.asarray(slot_row)
    split = slot_row.size // rows // 2
    first, second = slot_row[:split * rows], slot_row[split * rows:]
    touched = np.zeros(max(int(slot_row.max(initial=-1)) + 1, 1), dtype=bool)
    touched[first[first >= 0]] = True
    deferred = (second >= 0) & touched[np.maximum(second, 0)]
    defer_slot = np.full(second.size, -1, dtype=np.int32)
    defer_slot[deferred] = np.arange(int(deferred.sum()), dtype=np.int32)
    return split, defer_slot, second[deferred].astype(np.int32)


def build_gather_plan(system, unknowns, position, n_vertices, device):
    """The plan for ``system`` (an AnchoredSystem) solved in ``position`` order.

    Parameters
    ----------
    system : AnchoredSystem
    unknowns : (f, rows) int, the unknown of each coefficient row
    position : (n_free,) int, solver row of each free unknown
    n_vertices : int
    device : Warp device
    """
    position = np.asarray(position, dtype=np.int64)
    slot_free = system.free_index[unknowns.ravel()]
    keep = np.flatnonzero(slot_free >= 0)
    slot_row = position[slot_free[keep]]
    by_row = np.argsort(slot_row, kind="stable")
    counts = np.bincount(slot_row, minlength=system.n_free)
    in_row_order = np.empty(system.n_free, dtype=np.int64)
    in_row_order[position] = np.arange(system.n_free)
    solution_row = np.full(n_vertices, -1, dtype=np.int32)
    vertex_rows = system.free_index[:n_vertices]
    solution_row[vertex_rows >= 0] = position[vertex_rows[vertex_rows >= 0]]
    row_of_slot = np.full(unknowns.size, -1, dtype=np.int32)
    row_of_slot[keep] = slot_row
    pull_source = system.anchor_rhs_source[in_row_order]
    pull_target = system.anchor_rhs_target[in_row_order]
    pulled = np.flatnonzero((pull_source != 0.0).any(axis=1) | (pull_target != 0.0).any(axis=1))
    split, defer_slot, defer_row = face_split(row_of_slot, unknowns.shape[1])
    return GatherPlan(
        slot_offsets=wp.array(np.concatenate([[0], np.cumsum(counts)]).astype(np.int32), dtype=wp.int32, device=device),
        slots=wp.array(keep[by_row].astype(np.int32), dtype=wp.int32, device=device),
        slot_row=wp.array(row_of_slot, dtype=wp.int32, device=device),
        anchor_rhs_source=wp.array(pull_source, dtype=wp.vec3d, device=device),
        anchor_rhs_target=wp.array(pull_target, dtype=wp.vec3d, device=device),
        solution_row=wp.array(solution_row, dtype=wp.int32, device=device),
        anchor_rows=wp.array(pulled.astype(np.int32), dtype=wp.int32, device=device),
        anchor_row_source=wp.array(np.ascontiguousarray(pull_source[pulled]), dtype=wp.vec3d, device=device),
        anchor_row_target=wp.array(np.ascontiguousarray(pull_target[pulled]), dtype=wp.vec3d, device=device),
        split_face=split,
        defer_slot=wp.array(defer_slot, dtype=wp.int32, device=device),
        defer_row=wp.array(defer_row, dtype=wp.int32, device=device),
    )
