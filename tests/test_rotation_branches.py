"""Consistent rotation branches: ``warpmorph.setup.rotation_branches`` and
``ARAPMorph(consistent_rotations=...)``."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import warpmorph as wm
from warpmorph import shapes
from warpmorph.io import datasets
from warpmorph.quality import edge_error_stats, edge_length_error
from warpmorph.reference import ReferenceARAP
from warpmorph.setup.rotation_branches import (
    branch_distance,
    consistent_rotations,
    face_adjacency,
)

TWO_PI = 2 * np.pi


def _branch_offsets(axis, angle, expected):
    """For each face, which of the branches k = -1, 0, 1 (angle + 2 pi k about
    axis) is nearest the expected rotation vector: 0 means the chosen one."""
    dist = np.stack([np.linalg.norm(axis * (angle + TWO_PI * k)[:, None] - expected, axis=1) for k in (-1, 0, 1)])
    return dist.argmin(axis=0) - 1


def _rotvec(axis, angle):
    return axis * angle[:, None]


def _random_rotations(f, rng, max_angle=np.pi):
    axis = rng.normal(size=(f, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return axis, rng.uniform(0, max_angle, f)


# -- the face graph ------------------------------------------------------


def test_face_adjacency_of_a_tetrahedron_joins_every_pair():
    faces = np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [2, 3, 0]])
    pairs = face_adjacency(faces)
    assert sorted(map(tuple, pairs.tolist())) == [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]


def test_face_adjacency_ignores_faces_that_share_only_a_vertex():
    faces = np.array([[0, 1, 2], [0, 3, 4], [1, 5, 2]])
    assert face_adjacency(faces).tolist() == [[0, 2]]


def test_face_adjacency_of_a_closed_bar_has_three_halves_per_face():
    V, F = shapes.bar(4, 2, 2)
    pairs = face_adjacency(F)
    assert pairs.shape == (3 * len(F) // 2, 2)
    assert np.bincount(pairs.ravel(), minlength=len(F)).tolist() == [3] * len(F)


def test_branch_distance_takes_the_nearest_branch():
    axis = np.array([[0, 0, 1.0], [0, 0, -1.0], [0, 0, 1.0]])
    angle = np.radians([175.0, 175.0, 10.0])
    d = branch_distance(axis, angle, np.array([[0, 1], [0, 2]]))
    # 175 about z vs 175 about -z (= 185 about z): 10 degrees apart on the long branch
    np.testing.assert_allclose(d, np.radians([10.0, 165.0]), atol=1e-12)


# -- the branch choice on its own ----------------------------------------


def test_the_rotation_of_every_face_is_kept():
    V, F = shapes.icosphere(2)
    rng = np.random.default_rng(1)
    axis, angle = _random_rotations(len(F), rng)
    new_axis, new_angle = consistent_rotations(F, axis, angle)
    assert (new_angle >= 0).all()
    np.testing.assert_allclose(np.linalg.norm(new_axis, axis=1), 1.0, atol=1e-12)
    before = Rotation.from_rotvec(_rotvec(axis, angle)).as_matrix()
    after = Rotation.from_rotvec(_rotvec(new_axis, new_angle)).as_matrix()
    np.testing.assert_allclose(after, before, atol=1e-9)
    # only whole turns are added: the angle about the original axis moves by 2 pi k
    signed = np.where(np.einsum("fk,fk->f", new_axis, axis) > 0, new_angle, -new_angle)
    turns = (signed - angle) / TWO_PI
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-9)


def test_a_rigid_turn_keeps_the_short_arc():
    # every face turns by the same 190 degrees: the short arc (170 about -z)
    # is consistent everywhere and the smallest turn, so nothing changes
    V, F = shapes.bar(6, 2, 2)
    f = len(F)
    axis = np.tile([0.0, 0.0, -1.0], (f, 1))
    angle = np.full(f, np.radians(170.0))
    new_axis, new_angle = consistent_rotations(F, axis, angle)
    np.testing.assert_allclose(new_angle, angle)
    np.testing.assert_allclose(new_axis, axis)


def test_faces_either_side_of_pi_are_put_on_one_branch():
    # a strip whose faces turn from 140 to 210 degrees about +z: the short arcs
    # flip to the other axis past 180; the choice must undo that
    V, F = shapes.bar(30, 1, 1)
    x = V[F].mean(axis=1)[:, 0] / V[:, 0].max()
    true_angle = np.radians(140 + 70 * x)
    short = np.remainder(true_angle + np.pi, TWO_PI) - np.pi
    axis = np.where((short < 0)[:, None], [0, 0, -1.0], [0, 0, 1.0])
    assert (short < 0).sum() > 0.3 * len(F)
    new_axis, new_angle = consistent_rotations(F, axis, np.abs(short))
    np.testing.assert_allclose(_rotvec(new_axis, new_angle), true_angle[:, None] * [0, 0, 1.0], atol=1e-12)


def test_any_input_branch_gives_the_same_choice():
    V, T, F = _twisted_bar()
    m = wm.ARAPMorph(V, T, F, consistent_rotations=False)
    axis, angle = m.rotation_axes, m.rotation_angles
    reference = consistent_rotations(F, axis, angle)
    rng = np.random.default_rng(2)
    shifted = angle + TWO_PI * rng.integers(-2, 3, len(F))
    for a, b in zip(consistent_rotations(F, axis, shifted), reference):
        np.testing.assert_allclose(a, b, atol=1e-9)


def test_each_component_is_unwrapped_from_its_own_least_turning_face():
    # two separate strips: one turning 1..270 degrees about x, one 200..250 about y
    V, F = shapes.bar(24, 1, 1)
    F2 = F + len(V)
    faces = np.concatenate([F, F2])
    x = V[F].mean(axis=1)[:, 0] / V[:, 0].max()
    true = np.concatenate([np.radians(1 + 269 * x)[:, None] * [1.0, 0, 0], np.radians(200 + 50 * x)[:, None] * [0, 1.0, 0]])
    angle = np.linalg.norm(true, axis=1)
    axis = true / angle[:, None]
    wrapped = np.remainder(angle + np.pi, TWO_PI) - np.pi
    axis = np.where((wrapped < 0)[:, None], -axis, axis)
    new_axis, new_angle = consistent_rotations(faces, axis, np.abs(wrapped))
    got = _rotvec(new_axis, new_angle)
    np.testing.assert_allclose(got[: len(F)], true[: len(F)], atol=1e-9)
    # the second strip never passes near the identity: its least-turning face
    # (250 degrees, short arc 110 about -y) keeps its short arc, and so do the
    # rest (200 degrees: 160 about -y), the smallest consistent turn
    expected = np.radians(200 + 50 * x - 360)[:, None] * [0, 1.0, 0]
    np.testing.assert_allclose(got[len(F) :], expected, atol=1e-9)


def test_pieces_touching_at_a_vertex_are_unwrapped_together():
    # a fan of triangles around vertex 0, each touching the next only at vertex 0
    k = 12
    faces = np.array([[0, 1 + 2 * i, 2 + 2 * i] for i in range(k)])
    true = np.radians(np.linspace(90, 260, k))
    short = np.remainder(true + np.pi, TWO_PI) - np.pi
    axis = np.where((short < 0)[:, None], [0, 0, -1.0], [0, 0, 1.0])
    new_axis, new_angle = consistent_rotations(faces, axis, np.abs(short))
    np.testing.assert_allclose(_rotvec(new_axis, new_angle), true[:, None] * [0, 0, 1.0], atol=1e-12)


def test_bad_arguments():
    V, F = shapes.bar(2, 1, 1)
    axis, angle = _random_rotations(len(F), np.random.default_rng(0))
    with pytest.raises(ValueError, match="method"):
        consistent_rotations(F, axis, angle, method="dfs")
    with pytest.raises(ValueError, match="one axis and one angle per face"):
        consistent_rotations(F, axis[:-1], angle)


# -- in the morph --------------------------------------------------------


def _twisted_bar(degrees=270.0):
    V, F = shapes.bar(16, 2, 2)
    return V, shapes.twist(V, np.radians(degrees)), F


def _bent_bar(degrees=200.0):
    V, F = shapes.bar(16, 2, 2)
    return V, shapes.bend(V, np.radians(degrees)), F


@pytest.mark.parametrize(
    "case, axis, degrees", [(_twisted_bar, [1.0, 0, 0], 270.0), (_bent_bar, [0, 0, 1.0], 200.0)]
)
def test_branches_follow_the_known_deformation(case, axis, degrees):
    # each face of a bar twisted (bent) by D degrees turns by about D x / L about x (z)
    V, T, F = case()
    x = V[F].mean(axis=1)[:, 0] / V[:, 0].max()
    expected = np.radians(degrees * x)[:, None] * np.array(axis)
    plain = wm.ARAPMorph(V, T, F, consistent_rotations=False)
    assert (_branch_offsets(plain.rotation_axes, plain.rotation_angles, expected) != 0).sum() > 0.1 * len(F)
    m = wm.ARAPMorph(V, T, F)
    assert m.consistent_rotations
    assert (_branch_offsets(m.rotation_axes, m.rotation_angles, expected) == 0).all()
    assert m.rotation_angles.max() > np.radians(degrees - 10)


def test_a_twist_past_180_degrees_morphs_through_the_twist():
    V, T, F = _twisted_bar()
    plain = wm.ARAPMorph(V, T, F, consistent_rotations=False)
    m = wm.ARAPMorph(V, T, F)
    length = V[:, 0].max()
    for t in (0.25, 0.5, 0.75):
        truth = shapes.twist(V, np.radians(270.0 * t))
        err_plain = edge_error_stats(edge_length_error(plain(t), V, T, F, t))
        err = edge_error_stats(edge_length_error(m(t), V, T, F, t))
        assert err.p99 < 0.5 * err_plain.p99 and err.max < 0.5 * err_plain.max
        # close to the exact twist by 270 t, far closer than the short arcs
        assert np.abs(m(t) - truth).max() < 0.015 * length
        assert np.abs(plain(t) - truth).max() > 0.06 * length
    # the ends are the poses whatever the branches
    np.testing.assert_allclose(m(1.0), T, atol=1e-9)
    np.testing.assert_allclose(m(0.0), V, atol=1e-9)


def test_plain_form_reproduces_the_reference():
    V, T, F = _twisted_bar()
    m = wm.ARAPMorph(V, T, F, consistent_rotations=False)
    ref = ReferenceARAP(V, T, F)
    for t in (0.3, 0.5):
        np.testing.assert_allclose(m(t), ref(t), atol=1e-9)


def test_small_rotations_are_left_alone():
    V, F = shapes.bar(16, 2, 2)
    T = shapes.twist(shapes.bend(V, np.radians(70)), np.radians(60))
    m = wm.ARAPMorph(V, T, F)
    plain = wm.ARAPMorph(V, T, F, consistent_rotations=False)
    np.testing.assert_allclose(m.rotation_angles, plain.rotation_angles, atol=1e-12)
    np.testing.assert_allclose(m(0.5), plain(0.5), atol=1e-12)


def test_horse_poses_tear_less():
    # horse-poses-1 -> 3: faces turn past 170 degrees (about 25 are put past 180);
    # gallop 1 -> 12 turns gently and must not change
    S, T, F = datasets.horse_pair("poses-1", "poses-3")
    plain = edge_error_stats(edge_length_error(wm.ARAPMorph(S, T, F, consistent_rotations=False)(0.5), S, T, F, 0.5))
    m = wm.ARAPMorph(S, T, F)
    fixed = edge_error_stats(edge_length_error(m(0.5), S, T, F, 0.5))
    assert (m.rotation_angles > np.pi).sum() >= 10
    assert fixed.p99 < 0.9 * plain.p99
    assert fixed.max < 0.95 * plain.max
    assert fixed.mean <= plain.mean


# -- no runaway: mirrored targets, winding fields, treated faces ------------------


@pytest.mark.parametrize("case", ["sphere", "bent bar"])
def test_mirrored_target_never_turns_past_half_a_turn(case):
    # mirroring turns each face by twice its normal's angle to the mirror plane: the
    # field winds, and unwrapped it ran to 350 degrees (sphere) and 270 (bar) here
    if case == "sphere":
        V, F = shapes.icosphere(3)
        T = V * [-1.0, 1.0, 1.0]
    else:
        V, F = shapes.bar(20, 3, 3)
        T = shapes.bend(V, np.radians(90)) * [-1.0, 1.0, 1.0]
    m = wm.ARAPMorph(V, T, F)
    plain = wm.ARAPMorph(V, T, F, consistent_rotations=False)
    assert m.rotation_angles.max() <= np.pi + 1e-9
    for t in (0.25, 0.5, 0.75):
        err = edge_error_stats(edge_length_error(m(t), V, T, F, t))
        err_plain = edge_error_stats(edge_length_error(plain(t), V, T, F, t))
        assert err.mean <= err_plain.mean * (1 + 1e-9) and err.p99 <= err_plain.p99 * (1 + 1e-9)


def _winding_field():
    """Icosphere faces turned by twice the azimuth of their normal about z: along the
    equator the rotation winds by 720 degrees, which no branch choice can make consistent."""
    V, F = shapes.icosphere(3)
    centre = V[F].mean(axis=1)
    phi = np.arctan2(centre[:, 1], centre[:, 0])
    theta = np.remainder(2 * phi, TWO_PI)
    axis = np.tile([0.0, 0.0, 1.0], (len(F), 1))
    short = np.remainder(theta + np.pi, TWO_PI) - np.pi
    return F, np.where((short < 0)[:, None], -axis, axis), np.abs(short)


def test_unguarded_unwrapping_runs_away_on_a_winding_field():
    F, axis, angle = _winding_field()
    _, unguarded = consistent_rotations(F, axis, angle, guarded=False)
    assert unguarded.max() > 3 * np.pi  # the runaway the guard is there for
    _, guarded = consistent_rotations(F, axis, angle)
    assert guarded.max() <= 2 * np.pi  # never more than one turn
    # and ARAPMorph's frame check then picks the short arcs for a mirrored sphere
    # (test_mirrored_target_never_turns_past_half_a_turn)


def test_guard_keeps_a_supported_long_turn():
    V, F = shapes.bar(40, 4, 4)
    T = shapes.twist(V, np.radians(270))
    plain = wm.ARAPMorph(V, T, F, consistent_rotations=False)
    _, angle = consistent_rotations(F, plain.rotation_axes, plain.rotation_angles, guarded=True)
    assert angle.max() > np.radians(250)


def test_treated_faces_keep_their_short_arc_and_block_propagation():
    V, F = shapes.bar(40, 4, 4)
    T = shapes.twist(V, np.radians(270))
    plain = wm.ARAPMorph(V, T, F, consistent_rotations=False)
    axis, angle = plain.rotation_axes, plain.rotation_angles
    centre = V[F].mean(axis=1)
    # a ring of faces across the bar where the twist is past 180° (x = 8: 216°), told
    # untrusted: nothing passes it
    ring = np.flatnonzero(np.abs(centre[:, 0] - 8.0) < 0.3)
    new_axis, new_angle = consistent_rotations(F, axis, angle, treated=ring)
    np.testing.assert_allclose(new_angle[ring], angle[ring], atol=1e-12)
    np.testing.assert_allclose(new_axis[ring], axis[ring], atol=1e-12)
    far = centre[:, 0] > 8.5
    # without the ring the far end gets the long branch from the near end ...
    assert consistent_rotations(F, axis, angle)[1][far].min() > np.pi
    # ... with it the far end is a tree of its own, rooted at its least-turning face
    # (the end, 270° = 90° the other way): every face there on its short arc
    assert new_angle[far].max() <= np.pi + 1e-12


def test_keep_branches_compares_the_two_frames():
    from warpmorph.setup.rotation_branches import keep_branches

    V, F = shapes.bar(6, 2, 2)
    every = np.ones(len(F), dtype=bool)  # every face off its short arc: one region
    exact = V.copy()
    stretched = V * [1.02, 1.0, 1.0]  # every edge along x 2 % long
    spike = V.copy()
    spike[0] += [0.3, 0.0, 0.0]  # a few edges far off, the rest exact
    assert keep_branches(V, V, F, stretched, exact, every).all()
    assert not keep_branches(V, V, F, exact, stretched, every).any()
    # within 1 % on mean and p99 but a larger max: not kept
    slightly = V * [1.0 + 1.005 * 0.02, 1.0, 1.0]
    assert not keep_branches(V, V, F, stretched, np.where(np.arange(len(V))[:, None] == 0, spike, slightly),
                             every).any()
    # faces on their short arc keep it whatever the frames
    assert keep_branches(V, V, F, exact, stretched, np.zeros(len(F), dtype=bool)).all()


def test_keep_branches_decides_region_by_region():
    from warpmorph.setup.rotation_branches import branch_regions, keep_branches

    # one bar, two regions off the short arc, one at each end
    V, F = shapes.bar(30, 2, 2)
    x = V[F].mean(axis=1)[:, 0]
    near, far = x < 0.2 * x.max(), x > 0.8 * x.max()
    label, count = branch_regions(F, near | far)
    assert count == 2 and len(set(label[near])) == 1 and len(set(label[far])) == 1
    # short arcs bad at the far end, chosen branches bad at the near end: keep only the far region's
    bad_near = np.where((V[:, 0] < 0.15 * x.max())[:, None], V * [1.05, 1.0, 1.0], V)
    bad_far = np.where((V[:, 0] > 0.85 * x.max())[:, None], V * [1.05, 1.0, 1.0], V)
    keep = keep_branches(V, V, F, frame_short=bad_far, frame_chosen=bad_near, off=near | far)
    assert not keep[near].any() and keep[far].all()


def _split_edge(src, tgt, faces, fraction):
    """The surface unchanged, one edge split at ``fraction`` of its length from one end: a needle."""
    pairs = face_adjacency(faces)
    fi, fj = faces[pairs[0, 0]], faces[pairs[0, 1]]
    i, j = [v for v in fi if v in fj]
    m = len(src)
    new = [src, tgt]
    for k, pts in enumerate(new):
        new[k] = np.vstack([pts, pts[i] + fraction * (pts[j] - pts[i])])
    out = []
    for face in faces:
        if i in face and j in face:  # (.., i, j, ..) in either order: two faces, the same way round
            for old in (i, j):
                out.append(np.where(face == old, m, face))
        else:
            out.append(face)
    return new[0], new[1], np.array(out)


def test_the_branch_check_ignores_needles_and_scale():
    # the bent bar keeps its long branches; neither a needle nor extreme coordinates change that
    V, F = shapes.bar(40, 4, 4)
    T = shapes.bend(V, np.radians(200))
    keeps = wm.ARAPMorph(V, T, F).rotation_angles.max()
    assert keeps > np.pi
    src, tgt, faces = _split_edge(V, T, F, 1e-7)
    assert len(faces) == len(F) + 2
    assert wm.ARAPMorph(src, tgt, faces).rotation_angles.max() == pytest.approx(keeps, abs=1e-6)
    for scale in (1e158, 1e-161):
        m = wm.ARAPMorph(V * scale, T * scale, F)
        assert m.rotation_angles.max() == pytest.approx(keeps, abs=1e-9)


def test_two_pieces_get_their_own_branch_check():
    # a twisted bar (needs the long branches) and, beside it, a mirrored sphere (must stay on
    # short arcs): each piece is decided alone
    V, F = shapes.bar(20, 3, 3)
    T = shapes.twist(V, np.radians(270))
    S, G = shapes.icosphere(3)
    src = np.vstack([V, S + [30.0, 0, 0]])
    tgt = np.vstack([T, S * [-1.0, 1.0, 1.0] + [30.0, 0, 0]])
    faces = np.vstack([F, G + len(V)])
    m = wm.ARAPMorph(src, tgt, faces)
    angles = m.rotation_angles
    assert angles[: len(F)].max() > np.radians(250)
    assert angles[len(F):].max() <= np.pi + 1e-9
