"""The least-squares system ``H u = g(t)`` shared by all frames.

Unknowns are the vertex positions (and, in the full form, one extra vertex
per face); x, y and z separate, so ``H`` is one ``(m, m)`` matrix for the three
coordinate columns. Anchored vertices (one per component) and vertices no face
uses are moved to the right-hand side on their linear paths.
"""

import numpy as np
import scipy.sparse as sp

from .factorization import SparseLDL


def unknown_indices(faces, n_vertices, rows):
    """The unknown of each coefficient row, shape (f, rows).

    Rows 0-2 are the face's corners a, b, c; in the full system (rows = 4)
    row 3 is the face's own extra vertex, numbered ``n_vertices + j``.
    """
    faces = faces.astype(np.int64)
    if rows == 3:
        return faces
    extra = n_vertices + np.arange(faces.shape[0], dtype=np.int64)
    return np.column_stack([faces, extra])


def assemble_matrix(coef, unknowns, size, weight=None):
    """``H = sum_j w_j sum_(k,l) (c_k . c_l) e_k e_l^T``, as CSR.

    Parameters
    ----------
    coef : (f, rows, 3) float64, each face's coefficient rows times its weight, ``w_j c_k``
    unknowns : (f, rows) int, the unknown each row belongs to
    size : int, number of unknowns m
    weight : (f,) float64 or None (all 1), the face weights ``w_j``
    """
    blocks = np.einsum("fkd,fld->fkl", coef, coef)
    if weight is not None:
        blocks /= weight[:, None, None]
    rows = np.broadcast_to(unknowns[:, :, None], blocks.shape).ravel()
    cols = np.broadcast_to(unknowns[:, None, :], blocks.shape).ravel()
    return sp.csr_matrix((blocks.ravel(), (rows, cols)), shape=(size, size))


class AnchoredSystem:
    """``H`` with the fixed unknowns moved to the right-hand side, factorised.

    Parameters
    ----------
    matrix : (m, m) CSR, the assembled H
    fixed : (m,) bool, unknowns that follow their linear path (anchors, unused vertices)
    unknowns : (f, rows) int, the unknown of each coefficient row
    fixed_source, fixed_target : (m, 3) float64; rows of fixed unknowns hold
        their source and target positions (other rows are ignored)
    keep_matrix : bool, keep ``H_ff`` (in the factor's order) after factorising

    Attributes
    ----------
    factor : SparseLDL of the free block ``H_ff``
    slot_offsets, slots : CSR, for each row of the factor the entries
        ``j * rows + k`` of the per-face shares that it sums, in increasing order
    anchor_rhs_source, anchor_rhs_target : (m_free, 3), ``H_fa p`` and ``H_fa q``
        in the factor's row order
    solution_row : (m,) int32, the factor row of each unknown, -1 for fixed ones
    matrix_in_factor_order : (m_free, m_free) CSR, ``H_ff`` with rows and columns
        in the factor's order, or None unless ``keep_matrix`` (for the CG solve)
    """

    def __init__(self, matrix, fixed, unknowns, fixed_source, fixed_target, keep_matrix=False):
        free = np.flatnonzero(~fixed)
        held = np.flatnonzero(fixed)
        self.n_free = free.size
        matrix = sp.csr_matrix(matrix)
        free_rows = matrix[free]
        free_block = free_rows[:, free].tocsc()
        self.factor = SparseLDL(free_block)
        position = self.factor.position
        coupling = free_rows[:, held]
        in_factor_order = np.argsort(position)
        # H_ff in the factor's order, for an iterative solve; kept only when asked for
        self.matrix_in_factor_order = (
            sp.csr_matrix(free_block[in_factor_order][:, in_factor_order]) if keep_matrix else None
        )
        self.anchor_rhs_source = np.asarray(coupling @ fixed_source[held])[in_factor_order]
        self.anchor_rhs_target = np.asarray(coupling @ fixed_target[held])[in_factor_order]

        free_index = np.full(matrix.shape[0], -1, dtype=np.int64)
        free_index[free] = np.arange(self.n_free)
        slot_free = free_index[unknowns.ravel()]
        keep = np.flatnonzero(slot_free >= 0)
        slot_row = position[slot_free[keep]]
        by_row = np.argsort(slot_row, kind="stable")
        self.slots = keep[by_row].astype(np.int32)
        counts = np.bincount(slot_row, minlength=self.n_free)
        self.slot_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)

        self.solution_row = np.full(matrix.shape[0], -1, dtype=np.int32)
        self.solution_row[free] = position
