"""The least-squares system ``H u = g(t)`` shared by all frames.

Unknowns are the vertex positions (and, in the full form, one extra vertex
per face); x, y and z separate, so ``H`` is one ``(m, m)`` matrix for the three
coordinate columns. Anchored vertices (one per component) and vertices no face
uses are moved to the right-hand side on their linear paths.
"""

import numpy as np
import scipy.sparse as sp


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


def assemble_matrix(coef, unknowns, size, weight=None, added=None):
    """``H = sum_j w_j sum_(k,l) (c_k . c_l) e_k e_l^T``, as CSR.

    Parameters
    ----------
    coef : (f, rows, 3) float64, each face's coefficient rows times its weight, ``w_j c_k``
    unknowns : (f, rows) int, the unknown each row belongs to
    size : int, number of unknowns m
    weight : (f,) float64 or None (all 1), the face weights ``w_j``
    added : (faces, blocks) or None: faces (r,) whose block of ``H`` gains
        ``blocks`` ((r, rows, rows), their edge terms: ``edge_springs.add_edge_rows``)
    """
    blocks = np.einsum("fkd,fld->fkl", coef, coef)
    if weight is not None:
        blocks /= weight[:, None, None]
    if added is not None:
        blocks[added[0]] += added[1]
    rows = np.broadcast_to(unknowns[:, :, None], blocks.shape).ravel()
    cols = np.broadcast_to(unknowns[:, None, :], blocks.shape).ravel()
    return sp.csr_matrix((blocks.ravel(), (rows, cols)), shape=(size, size))


class AnchoredSystem:
    """``H`` with the fixed unknowns moved to the right-hand side.

    Parameters
    ----------
    matrix : (m, m) CSR, the assembled H
    fixed : (m,) bool, unknowns that follow their linear path (anchors, unused vertices)
    fixed_source, fixed_target : (m, 3) float64; rows of fixed unknowns hold
        their source and target positions (other rows are ignored)

    Attributes
    ----------
    n_free : int, number of free unknowns
    free : (n_free,) int64, the unknown of each free row
    free_index : (m,) int64, the free row of each unknown, -1 for fixed ones
    free_block : (n_free, n_free) CSR, ``H_ff``, exact zeros dropped (axis-aligned
        faces put many there; dropping them cuts the factor's fill by about a
        third on the bars of bench/, measured)
    anchor_rhs_source, anchor_rhs_target : (n_free, 3), ``H_fa p`` and ``H_fa q``
    """

    def __init__(self, matrix, fixed, fixed_source, fixed_target):
        self.free = np.flatnonzero(~fixed)
        held = np.flatnonzero(fixed)
        self.n_free = self.free.size
        matrix = sp.csr_matrix(matrix)
        free_rows = matrix[self.free]
        self.free_block = sp.csr_matrix(free_rows[:, self.free])
        self.free_block.eliminate_zeros()
        coupling = free_rows[:, held]
        self.anchor_rhs_source = np.asarray(coupling @ fixed_source[held])
        self.anchor_rhs_target = np.asarray(coupling @ fixed_target[held])
        self.free_index = np.full(matrix.shape[0], -1, dtype=np.int64)
        self.free_index[self.free] = np.arange(self.n_free)
