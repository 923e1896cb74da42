"""Robust per-face transforms (``warpmorph.setup.robust``): folded-face detection,
thin and stretched faces, their blend and edge terms in ``ARAPMorph`` (against
``RobustReferenceARAP``, given the same treatment), and slivers (issue 10 item 2)
that either morph with exact ends or are refused. The seed itself
(``robust=False``) against ``ReferenceARAP``: ``test_seed.py``."""

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import warpmorph as wm
from warpmorph import shapes
from warpmorph.mesh_checks import degenerate_faces
from warpmorph.quality import edge_error_stats, edge_length_error
from warpmorph.reference import ReferenceARAP, RobustReferenceARAP, frames
from warpmorph.setup import robust

ROTATION = Rotation.from_rotvec([0.3, -0.5, 0.7]).as_matrix()


def grid(n=6):
    """A flat n x n grid of squares, each split into two triangles, in z = 0."""
    x, y = np.meshgrid(np.arange(n + 1, dtype=float), np.arange(n + 1, dtype=float), indexing="ij")
    points = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return points, faces


def folded_grid():
    """The grid gently bent, then rigidly moved; one triangle folded over its neighbour.

    Face 14 is (a, b, c) = vertices (2,2), (3,2), (3,3) of the 6 x 6 grid. Its
    corner c = (3,3) is pulled across the opposite edge a-b (to (2.5, 1.8)) and
    lifted a little, so the triangle flips over onto the face below a-b, and
    its other two neighbours, which share c, fold against it.

    Returns source, target, faces, the index of the folded face.
    """
    points, faces = grid()
    n = 6
    a, b, c = 2 * (n + 1) + 2, 3 * (n + 1) + 2, 3 * (n + 1) + 3
    folded = int(np.flatnonzero((faces == [a, b, c]).all(axis=1))[0])
    target = points.copy()
    target[:, 2] = 0.02 * (target[:, 0] - 3.0) ** 2  # a gentle bend: every bending angle small
    target[c] = [2.5, 1.8, 0.05]
    return points, target @ ROTATION.T + [1.0, -2.0, 0.5], faces, folded


def test_folded_grid_is_what_it_claims():
    # independent check of the construction: the folded face's normal points against
    # the source normal turned by the rigid motion, all others' with it
    src, tgt, faces, folded = folded_grid()
    n0 = robust.face_normals(src, faces) @ ROTATION.T
    n1 = robust.face_normals(tgt, faces)
    against = np.flatnonzero(np.einsum("fk,fk->f", n0, n1) < 0)
    assert against.tolist() == [folded]


def test_one_fold_is_found_and_nothing_else():
    src, tgt, faces, folded = folded_grid()
    assert robust.folded_faces(src, tgt, faces).tolist() == [folded]


def test_no_fold_without_one():
    src, faces = grid()
    bent = src.copy()
    bent[:, 2] = 0.05 * (bent[:, 0] - 3.0) ** 2
    assert robust.folded_faces(src, bent @ ROTATION.T, faces).size == 0
    # a rigid half turn flips every normal but folds nothing
    half = Rotation.from_rotvec([np.pi, 0, 0]).as_matrix()
    assert robust.folded_faces(src, bent @ half.T, faces).size == 0


def test_fold_detection_ignores_mirroring_and_face_orientation():
    src, tgt, faces, folded = folded_grid()
    mirrored = tgt * [-1.0, 1.0, 1.0]
    assert robust.folded_faces(src, mirrored, faces).tolist() == [folded]
    flipped = faces.copy()
    flipped[::3] = flipped[::3, ::-1]  # turn every third face round
    assert robust.folded_faces(src, tgt, flipped).tolist() == [folded]


def test_bending_angles_closed_form():
    # two triangles across the edge (0,0,0)-(1,0,0), the second tilted by 30 degrees
    angle = np.radians(30.0)
    p = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -np.cos(angle), -np.sin(angle)]])
    faces = np.array([[0, 1, 2], [1, 0, 3]])
    beta = robust.bending_angles(p, faces, np.array([[0, 1]]))
    np.testing.assert_allclose(np.abs(beta), angle, atol=1e-12)
    folded_flat = p.copy()
    folded_flat[3] = [0.5, 1.0, 1e-3]  # folded back onto the first triangle
    assert abs(robust.bending_angles(folded_flat, faces, np.array([[0, 1]]))[0]) > np.radians(179)


def test_morph_exposes_and_treats_the_fold():
    src, tgt, faces, folded = folded_grid()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wm.InvertedFacesWarning)
        m = wm.ARAPMorph(src, tgt, faces)
    assert m.folded_faces.tolist() == [folded]
    assert folded in m.robust_faces
    assert (m.face_weight == 1.0).all()  # treated, not weighted down: its edges stay held
    # a lower weight and a blended transform keep both ends exact
    scale = np.ptp(np.vstack([src, tgt]), axis=0).max()
    np.testing.assert_allclose(m(0.0), src, atol=1e-10 * scale)
    np.testing.assert_allclose(m(1.0), tgt, atol=1e-10 * scale)


def test_warp_agrees_with_the_robust_reference_on_treated_faces():
    # RobustReferenceARAP blends (1-t) I + t A_j on the faces it is given, with its own numpy code
    src, tgt, faces, _ = folded_grid()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wm.InvertedFacesWarning)
        m = wm.ARAPMorph(src, tgt, faces, consistent_rotations=False)
    ref = RobustReferenceARAP(src, tgt, faces, m.robust_faces, m.face_weight)
    plain_ref = ReferenceARAP(src, tgt, faces)
    for t in (0.25, 0.5, 0.75):
        np.testing.assert_allclose(m(t), ref(t), atol=1e-9)
    # and the treatment does change the frame (the test could fail)
    assert np.abs(ref(0.5) - plain_ref(0.5)).max() > 1e-3


def test_the_fold_no_longer_drags_its_neighbours():
    src, tgt, faces, folded = folded_grid()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wm.InvertedFacesWarning)
        robust_frame = wm.ARAPMorph(src, tgt, faces)(0.5)
    plain = ReferenceARAP(src, tgt, faces)(0.5)
    linear = 0.5 * (src + tgt)
    err = {name: edge_error_stats(edge_length_error(fr, src, tgt, faces, 0.5))
           for name, fr in (("robust", robust_frame), ("plain", plain), ("linear", linear))}
    assert err["robust"].mean <= err["linear"].mean
    assert err["robust"].mean < err["plain"].mean


def test_stretched_faces_are_blended_but_keep_their_weight():
    V, F = shapes.bar(6, 2, 2)
    T = V.copy()
    T[:, 1] *= 20.0  # every face with an edge across y stretches 20-fold
    trust = robust.face_trust(V, T, F, np.linalg.svd(frames(T, F) @ np.linalg.inv(frames(V, F)), compute_uv=False))
    assert trust.stretched.size > 0
    assert set(trust.stretched) <= set(trust.treated)
    assert (trust.weight[trust.stretched] == 1.0).all()


def test_thin_face_keeps_its_weight_with_its_seed_share_cut():
    V, T, F = sliver_tetrahedron(1e-6)
    sigma = np.linalg.svd(frames(T, F) @ np.linalg.inv(frames(V, F)), compute_uv=False)
    trust = robust.face_trust(V, T, F, sigma)
    assert trust.treated.size == 0  # moved rigidly: thinness alone treats nothing
    cond = robust.frame_condition(frames(V, F))[4]
    assert cond > robust.CONDITION_LIMIT
    np.testing.assert_allclose(trust.weight[4], (robust.CONDITION_LIMIT / cond) ** 2, rtol=1e-6)
    assert (np.delete(trust.weight, 4) == 1.0).all()


def test_a_thin_face_on_its_edges_agrees_with_the_reference():
    # the sliver's term is mostly measured on its edges (edge_springs): the Warp rows
    # against RobustReferenceARAP's own numpy edge terms, both systems, t in and outside [0, 1]
    src, tgt, faces = sliver_sphere(1e-6)
    for system, area_weighted in (("reduced", False), ("full", False), ("reduced", True)):
        m = wm.ARAPMorph(src, tgt, faces, system=system, consistent_rotations=False, area_weighted=area_weighted)
        assert (m.face_weight < 1e-6).sum() == 1
        ref = RobustReferenceARAP(src, tgt, faces, m.robust_faces, m.face_weight, system=system,
                                  area_weighted=area_weighted)
        for t in (0.3, 0.5, 1.4):
            np.testing.assert_allclose(m(t), ref(t), atol=1e-9)


# -- slivers (issue 10, item 2) ------------------------------------------------------


def sliver_tetrahedron(h):
    """The issue's case: a unit tetrahedron and one sliver face of relative area h, moved rigidly."""
    P = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0.5, h, 0]], dtype=float)
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3], [0, 1, 4]])
    return P, P @ ROTATION.T + [0.2, 0.1, -0.3], F


def sliver_sphere(h):
    """A twisted icosphere (642 vertices) with one extra sliver face of relative area h
    (doubled area over longest edge squared) on one of its edges."""
    V, F = shapes.icosphere(3)
    T = shapes.twisted_sphere(V)
    a, b, c = F[10]

    def with_sliver(X):
        e = X[b] - X[a]
        length = np.linalg.norm(e)
        d = X[c] - 0.5 * (X[a] + X[b])
        d -= (d @ e) / length**2 * e
        d /= np.linalg.norm(d)
        return np.vstack([X, 0.5 * (X[a] + X[b]) + h * length * d])

    return with_sliver(V), with_sliver(T), np.vstack([F, [[b, a, len(V)]]])


@pytest.mark.parametrize("make", [sliver_tetrahedron, sliver_sphere])
@pytest.mark.parametrize("h", [1e-6, 1e-8, 3e-10, 1e-10, 1e-12])
def test_slivers_morph_with_exact_ends_or_are_refused(make, h):
    src, tgt, faces = make(h)
    diagonal = np.linalg.norm(np.ptp(np.vstack([src, tgt]), axis=0))
    try:
        m = wm.ARAPMorph(src, tgt, faces)
    except wm.MeshError as exc:
        assert str(len(faces) - 1) in str(exc)  # names the sliver
        assert degenerate_faces(src, faces).tolist() == [len(faces) - 1]
        return
    assert np.abs(m(0.0) - src).max() <= 1e-8 * diagonal
    assert np.abs(m(1.0) - tgt).max() <= 1e-8 * diagonal
    assert np.isfinite(m(0.5)).all()
    assert m.face_weight[len(faces) - 1] < 1.0  # measured on its edges


def test_the_issues_sliver_morphs():
    # relative area 3e-10: arap(0) used to land 0.99 away from the source
    src, tgt, faces = sliver_tetrahedron(3e-10)
    m = wm.ARAPMorph(src, tgt, faces)
    np.testing.assert_allclose(m(0.0), src, atol=1e-9)
    np.testing.assert_allclose(m(1.0), tgt, atol=1e-9)
    # in between the tetrahedron moves rigidly: its edges keep their length
    frame = m(0.5)
    np.testing.assert_allclose(np.linalg.norm(frame[1:4] - frame[0], axis=1), 1.0, atol=1e-6)


def test_frame_condition_decides_degeneracy():
    src, _, faces = sliver_tetrahedron(1e-13)
    assert degenerate_faces(src, faces).tolist() == [4]
    src, _, faces = sliver_tetrahedron(1e-10)
    assert degenerate_faces(src, faces).size == 0
    with pytest.raises(wm.MeshError, match="face 4"):
        wm.ARAPMorph(*sliver_tetrahedron(1e-13))


def test_extrapolation_past_one_is_continuous_with_treated_faces():
    src, tgt, faces, folded = folded_grid()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wm.InvertedFacesWarning)
        m = wm.ARAPMorph(src, tgt, faces)
    assert m.robust_faces.size
    scale = np.ptp(np.vstack([src, tgt]), axis=0).max()
    assert np.abs(m(1.0 + 1e-9) - m(1.0)).max() < 1e-6 * scale
    ref = RobustReferenceARAP(src, tgt, faces, m.robust_faces, m.face_weight)
    np.testing.assert_allclose(m.transforms(1.0)[folded], ref.transforms(1.0)[folded], atol=1e-9)
