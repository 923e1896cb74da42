"""Faces measured on their own edges: the robust path's least-squares rows.

The seed measures a face's misfit in the space of affine maps,
``||A_j(t) - B_j||_F^2`` with ``B_j = V_j P_j^-1``. On a thin face ``P_j^-1``
is huge across the face, so the term's coefficients grow like the frame's
condition number; the robust path used to tame that with a weight that fell
with its square, and a strip of such faces (or of folded ones, weighted down
so that their neighbours decide) left edges that no term held: the lip rim
tore open.

Here a treated face's misfit is measured on its edges instead,

    ``E_j = sum_(edges ij) |(v_j - v_i) - A_j(t) (p_j - p_i)|^2 / s_j^2``,

``s_j^2`` the mean of the face's three squared edge lengths, so the term is
scale-free, has about the
weight of a well-shaped face's, and its coefficients are bounded whatever the
face's shape: no inverse of ``P_j`` appears, and every edge of the face is
held at full weight. It is the seed's term with ``||X||_F^2`` replaced by
``||X P_j K / s_j||_F^2`` (``K`` maps the frame to edge vectors), so it fits
the same kernels: a face's share of the right-hand side is
``A_j(t) c_k = R_j(t) ((1-t) c_k + t S_j c_k)`` as before, only its ``c_k``
and its block of ``H`` change. The extra vertex does not appear in it, so
eliminating the extra vertex (the reduced system) stays exact.
"""

import numpy as np

from .robust import frames, rotation_matrices

__all__ = ["add_edge_rows", "edge_rows"]

# Frame columns [b-a, c-a, e-a] -> the edges [b-a, c-a, c-b]
_K = np.array([[1.0, 0.0, -1.0], [0.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
# Unknowns a, b, c, e -> frame columns (B = V D P^-1)
_D = np.array([[-1.0, -1.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])


def edge_rows(source_frames, target_frames, rows, weight=None):
    """Least-squares rows of faces measured on their edges (see the module docstring).

    Parameters
    ----------
    source_frames, target_frames : (r, 3, 3) float64, ``[p_b - p_a, p_c - p_a, p_e - p_a]``
        as columns in each pose (``p_e`` the extra vertex)
    rows : 3 (reduced system: extra vertex eliminated) or 4 (full system)
    weight : (r,) float64 or None (all 1), the faces' energy weights

    Returns
    -------
    coef : (r, rows, 3) float64, ``w c_k``: unknown k's share of the right-hand
        side is ``A_j(t)`` times it
    target_coef : (r, rows, 3) float64, ``w A_j c_k``, computed from the
        target frame (``A_j P_j = Q_j``) without inverting ``P_j``
    blocks : (r, rows, rows) float64, the face's block of ``H`` over its unknowns
    """
    P = np.asarray(source_frames, dtype=np.float64)
    Q = np.asarray(target_frames, dtype=np.float64)
    r = P.shape[0]
    w = np.ones(r) if weight is None else np.asarray(weight, dtype=np.float64)
    if rows not in (3, 4):
        raise ValueError(f"rows must be 3 or 4, got {rows}")
    PK, QK = P @ _K, Q @ _K  # (r, 3, 3): the edge vectors
    scale2 = np.einsum("fij,fij->f", PK, PK) / 3.0
    DK = (_D @ _K)[:rows]  # row k: unknown k's coefficients on the three edges (zero for e)
    # c_k = W c'_k with W = P K / s and c'_k = (D K)_k / s
    coef = np.einsum("fdc,kc->fkd", PK, DK) * (w / scale2)[:, None, None]
    target_coef = np.einsum("fdc,kc->fkd", QK, DK) * (w / scale2)[:, None, None]
    blocks = (DK @ DK.T)[None] * (w / scale2)[:, None, None]
    return coef, target_coef, blocks


def add_edge_rows(transforms, source, target, faces, which, weight, blended):
    """Add edge-measured terms of weight ``weight`` to the faces ``which`` in
    ``transforms`` (a ``face_data.FaceTransforms`` with its coefficient rows made).

    Parameters
    ----------
    source, target : (n, 3) float64 (normalised coordinates); faces : (f, 3) int
    which : (r,) int64, the faces
    weight : (r,) float64, the weight of each one's edge term
    blended : (r,) bool, faces on the linear blend ``(1-t) I + t A_j``, whose
        ``stretched_coef`` gains ``A_j c_k``; the others keep
        ``R_j(t) ((1-t) I + t S_j)`` and gain ``S_j c_k = R_j^T A_j c_k``. Both
        come from the target frame (``A_j P_j = Q_j``), without ``P_j^-1``, whose
        rounding grows with the frame's condition number

    Returns
    -------
    (which, blocks): the faces and what their edge terms add to their (r, rows, rows)
    blocks of ``H``, for ``system.assemble_matrix``
    """
    rows = transforms.coef.shape[1]
    P, Q = frames(source, faces[which]), frames(target, faces[which])
    coef, target_coef, blocks = edge_rows(P, Q, rows, weight)
    rotation = rotation_matrices(transforms.axis.numpy()[which], transforms.angle.numpy()[which])
    own = np.einsum("fji,fkj->fki", rotation, target_coef)  # R^T (A c_k)
    target_coef = np.where(np.asarray(blended)[:, None, None], target_coef, own)
    for array, values in ((transforms.coef, coef), (transforms.stretched_coef, target_coef)):
        host = array.numpy()
        host[which] += values
        array.assign(host)
    return which, blocks
