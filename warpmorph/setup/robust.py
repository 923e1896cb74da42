"""Which faces' source-to-target maps to trust: folds and extreme stretch.

Real poses are dirty: pressed lips and closed eyes fold triangles over, some
faces shrink to slivers and grow back a thousandfold. Such a face's affine map
``A_j`` is no trustworthy rotation + stretch: its polar rotation is a coin
toss (a folded face comes out as a half turn), and interpolating it swings
the face and its neighbours round. A face is *treated* when it is

- *folded*: the signed bending angle across two or more of its edges
  changes by more than ``FOLD_ANGLE`` (90°) between the poses: the face
  folds over onto its neighbours or through them (:func:`folded_faces`);
- *stretched*: a principal stretch of ``A_j`` beyond ``STRETCH_LIMIT`` or
  below ``1 / STRETCH_LIMIT``.

A treated face takes the linear blend ``(1-t) I + t A_j`` of its affine map
(what linear interpolation does to it) at full weight: every edge stays held.
(Until warpmorph 0.2 folded and thin faces also took a weight of 1e-3 or less,
so that their neighbours decided; a strip of them left edges no term held,
and the lip rim tore open: issue 17.) Thinness alone no longer treats a face:
ordinary lip triangles have frame condition numbers of a few hundred and a
sound rotation. A face too thin for the seed's
affine-map term (frame condition number beyond ``CONDITION_LIMIT``) keeps its
full weight, part of it measured on its edges (``edge_springs``). Both keep
the ends exact: every face's transform is ``I`` at t = 0 and ``A_j`` at t = 1.
The alternatives measured are in ``bench/results/quality-before-and-alternatives.md``.
"""

from typing import NamedTuple

import numpy as np

from .rotation_branches import face_adjacency

__all__ = ["FaceTrust", "bending_angles", "blend_treated", "face_trust", "folded_faces", "frame_condition",
           "rotation_matrices"]


def frames(points, faces):
    """``[p_b - p_a, p_c - p_a, p_e - p_a]`` as columns, (f, 3, 3) float64: the
    seed's frames, ``p_e`` the extra vertex (centroid + mean edge length times
    the unit normal). numpy, for the once-only checks here; the oracle
    (``warpmorph.reference``) keeps its own copy on purpose."""
    a, b, c = (np.asarray(points, dtype=np.float64)[faces[:, i]] for i in range(3))
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    mean_edge = (np.linalg.norm(b - a, axis=1) + np.linalg.norm(c - b, axis=1) + np.linalg.norm(a - c, axis=1)) / 3
    extra = (a + b + c) / 3 + mean_edge[:, None] * normal
    return np.stack([b - a, c - a, extra - a], axis=2)


#: A bending angle that changes by more than this (radians) between the poses folds its edge.
FOLD_ANGLE = 0.5 * np.pi
#: Principal stretches beyond this factor (either way) put a face on the blend.
STRETCH_LIMIT = 12.0


def face_normals(points, faces):
    """Unit normals, (f, 3); zero for a zero-area face."""
    a, b, c = (points[faces[:, i]] for i in range(3))
    n = np.cross(b - a, c - a)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def shared_edges(faces, pairs):
    """The edge each pair of faces shares, as the first face runs it: (start, end) vertex indices, (p,) each."""
    fi, fj = faces[pairs[:, 0]], faces[pairs[:, 1]]
    shared = (fi[:, :, None] == fj[:, None, :]).any(axis=2)  # (p, 3)
    lone = np.argmin(shared, axis=1)  # the corner of face i that is not shared
    rows = np.arange(len(fi))
    return fi[rows, (lone + 1) % 3], fi[rows, (lone + 2) % 3]


def bending_angles(points, faces, pairs, edges=None):
    """Signed bending angle between the two faces of each pair across their shared edge.

    Parameters
    ----------
    points : (n, 3); faces : (f, 3) int; pairs : (p, 2) int, faces sharing an edge
    edges : (start, end) from :func:`shared_edges`, or None to compute them

    Returns
    -------
    (p,) float64, radians in (-pi, pi]: 0 where the faces are coplanar, the
    sign telling which way the surface bends (about the edge as the first
    face runs it), +-pi where they lie folded onto each other.
    """
    start, end = shared_edges(faces, pairs) if edges is None else edges
    n = face_normals(points, faces)
    edge = points[end] - points[start]
    edge /= np.linalg.norm(edge, axis=1, keepdims=True)
    ni, nj = n[pairs[:, 0]], n[pairs[:, 1]]
    return np.arctan2(np.einsum("pk,pk->p", np.cross(ni, nj), edge), np.einsum("pk,pk->p", ni, nj))


def folded_faces(source, target, faces, pairs=None):
    """Faces that fold over between the two poses.

    An edge folds when the signed bending angle between its two faces (see
    :func:`bending_angles`) changes by more than ``FOLD_ANGLE`` between
    source and target, taken the short way round (so that the answer does
    not depend on which way each face is oriented: turning a face round adds
    pi to both angles). A face is folded when two or more of its edges fold: a
    face folded over its neighbours has two or three, while a crease that
    sharpens is one edge, shared by two faces. Rigid motions keep every
    bending angle; a mirror image turns the sign of every one, so when most
    clearly bent edges change sign the target is taken for a mirror image
    and its angles are compared with their signs turned back.

    Parameters
    ----------
    source, target : (n, 3) float64
    faces : (f, 3) int
    pairs : (p, 2) int or None, ``face_adjacency(faces)`` if given already

    Returns
    -------
    (d,) int64, indices of the folded faces, increasing
    """
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if pairs is None:
        pairs = face_adjacency(faces)
    if len(pairs) == 0:
        return np.empty(0, dtype=np.int64)
    edges = shared_edges(faces, pairs)
    b0 = bending_angles(source, faces, pairs, edges)
    b1 = bending_angles(target, faces, pairs, edges)
    if _orientation_reversed(b0, b1):
        b1 = -b1  # a mirror image: every bend changes sign, none folds
    change = np.remainder(b1 - b0 + np.pi, 2.0 * np.pi) - np.pi  # the short way round
    folds = np.abs(change) > FOLD_ANGLE
    count = np.bincount(pairs[folds].ravel(), minlength=faces.shape[0])
    return np.flatnonzero(count >= 2)


def _orientation_reversed(b0, b1):
    """Whether most clearly bent edges bend the other way in the target (a mirror image)."""
    clear = (np.abs(b0) > 0.2) & (np.abs(b1) > 0.2)
    if not clear.any():
        return False
    return np.count_nonzero(np.sign(b0[clear]) != np.sign(b1[clear])) > 0.5 * np.count_nonzero(clear)


def frame_condition(frames):
    """Frobenius-norm condition number ``|P|_F |P^-1|_F`` of each 3x3 frame, (f,).

    Between the 2-norm condition number and three times it; the inverse is
    taken from cofactors (cross products of the columns over the
    determinant), so it costs a few vector operations per face and stays
    meaningful for frames far too thin to invert. inf where singular.

    Parameters
    ----------
    frames : (f, 3, 3) float64, columns ``[p_b - p_a, p_c - p_a, p_e - p_a]``
    """
    frames = np.asarray(frames, dtype=np.float64)
    c0, c1, c2 = frames[:, :, 0], frames[:, :, 1], frames[:, :, 2]
    cofactors = np.stack([np.cross(c1, c2), np.cross(c2, c0), np.cross(c0, c1)], axis=1)  # rows of det * P^-1
    det = np.abs(np.einsum("fk,fk->f", c0, cofactors[:, 0]))
    norm = np.sqrt(np.einsum("fij,fij->f", frames, frames))
    inverse_norm = np.sqrt(np.einsum("fij,fij->f", cofactors, cofactors))
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = norm * inverse_norm / det
    return np.where(det > 0.0, cond, np.inf)


class FaceTrust(NamedTuple):
    """Which faces the robust path treats, and how (see :func:`face_trust`).

    weight : (f,) float64 in (0, 1], the share of each face's term measured in
        the seed's affine-map metric; the rest, ``1 - weight``, is measured on
        its edges (``edge_springs``); below 1 only where the frame's condition
        number exceeds ``CONDITION_LIMIT``
    treated : (r,) int64, faces whose transform is the linear blend
        ``(1-t) I + t A_j``, increasing
    folded : (d,) int64, folded faces (:func:`folded_faces`)
    stretched : (s,) int64, faces with a principal stretch beyond ``STRETCH_LIMIT`` either way
    """

    weight: np.ndarray
    treated: np.ndarray
    folded: np.ndarray
    stretched: np.ndarray


#: Frame condition numbers up to this keep the seed's term at full weight. Its
#: coefficients grow like the condition number k and its share of ``H`` like k^2;
#: beyond the limit the share is cut to ``(CONDITION_LIMIT / k)^2`` and the rest
#: of the face's weight measured on its edges, which holds every edge whatever the
#: shape. A numerical bound (k^2 = 1e6 of a double's 1e16), not a shape judgement.
CONDITION_LIMIT = 1e3


def rotation_matrices(axis, angle):
    """Rotations by ``angle`` (f,) about unit ``axis`` (f, 3) (Rodrigues), (f, 3, 3)."""
    u = np.asarray(axis, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)
    cross = np.zeros((u.shape[0], 3, 3))
    cross[:, 0, 1], cross[:, 0, 2], cross[:, 1, 2] = -u[:, 2], u[:, 1], -u[:, 0]
    cross -= cross.transpose(0, 2, 1)
    return np.eye(3) + np.sin(angle)[:, None, None] * cross + (1.0 - np.cos(angle))[:, None, None] * (cross @ cross)


def face_trust(source, target, faces, stretch_values, pairs=None):
    """Classify the faces whose source-to-target map is no trustworthy rotation + stretch.

    Folded and strongly stretched faces take the linear blend ``(1-t) I + t A_j`` of
    their affine map instead of ``R_j(t) ((1-t) I + t S_j)``: their polar
    rotation is a coin toss (a folded face comes out as a half turn) and
    interpolating it drags the face round. Every face keeps its full weight;
    a face too thin for the seed's term (frame condition number ``k`` beyond
    ``CONDITION_LIMIT``) has that term's share cut to ``(CONDITION_LIMIT/k)^2``
    and the rest measured on its edges. Both ends stay exact: ``(1-t) I + t A_j``
    is ``I`` at 0 and ``A_j`` at 1.

    Parameters
    ----------
    source, target : (n, 3) float64
    faces : (f, 3) int
    stretch_values : (f, 3) float64, principal stretches of each face's ``A_j``
        (signed; negative on an inverted face)
    pairs : (p, 2) int or None, ``face_adjacency(faces)`` if given already

    Returns
    -------
    FaceTrust
    """
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if pairs is None:
        pairs = face_adjacency(faces)
    folded = folded_faces(source, target, faces, pairs)
    cond = np.maximum(frame_condition(frames(source, faces)), frame_condition(frames(target, faces)))
    sigma = np.abs(np.asarray(stretch_values, dtype=np.float64))
    with np.errstate(divide="ignore"):
        log_stretch = np.abs(np.log(sigma)).max(axis=1)
    stretched = ~(log_stretch <= np.log(STRETCH_LIMIT))
    with np.errstate(divide="ignore", invalid="ignore"):
        weight = np.minimum(1.0, (CONDITION_LIMIT / cond) ** 2)
    treated = stretched.copy()
    treated[folded] = True
    return FaceTrust(weight, np.flatnonzero(treated), folded, np.flatnonzero(stretched))


def blend_treated(angle, stretch, affine, treated):
    """Per-face data with the treated faces on the linear blend of their affine map.

    The frame kernel computes ``R_j(t) ((1-t) c_k + t S_j c_k)`` for t in
    [0, 1]; with ``angle_j = 0`` and ``S_j`` replaced by ``A_j`` that is
    ``((1-t) I + t A_j) c_k``.

    Parameters
    ----------
    angle : (f,) float64, rotation angles; stretch : (f, 3, 3) S_j; affine : (f, 3, 3) A_j
    treated : (r,) int, the faces to blend

    Returns
    -------
    angle : (f,) float64, zero on the treated faces
    stretch : (f, 3, 3) float64, ``A_j`` on the treated faces (the stretched coefficient rows use it)
    """
    angle = np.array(angle, dtype=np.float64)
    stretch = np.array(stretch, dtype=np.float64)
    angle[treated] = 0.0
    stretch[treated] = np.asarray(affine)[treated]
    return angle, stretch
