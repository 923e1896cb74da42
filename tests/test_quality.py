"""Quality numbers against closed forms: edge-length error and enclosed volume."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import warpmorph as wm
from warpmorph import quality, shapes


def _rigid(points, seed=0):
    rot = Rotation.random(random_state=seed).as_matrix()
    shift = np.array([0.3, -2.0, 5.0])
    return points @ rot.T + shift


@pytest.fixture(scope="module")
def bar():
    v, f = shapes.bar(6, 2, 2)
    return v, f


# -- edges ----------------------------------------------------------------


def test_unique_edges_of_one_triangle():
    edges = quality.unique_edges([[2, 0, 1]])
    assert edges.tolist() == [[0, 1], [0, 2], [1, 2]]


def test_closed_mesh_has_three_halves_edges_per_face(bar):
    _, f = bar
    # every edge of a closed triangle mesh borders exactly two faces: E = 3F / 2
    assert quality.unique_edges(f).shape == (3 * f.shape[0] // 2, 2)


def test_edge_lengths_of_a_right_triangle():
    p = np.array([[0.0, 0, 0], [3, 0, 0], [0, 4, 0]])
    lengths = quality.edge_lengths(p, [[0, 1], [0, 2], [1, 2]])
    assert np.allclose(lengths, [3, 4, 5])
    stacked = quality.edge_lengths(np.stack([p, 2 * p]), [[1, 2]])
    assert stacked.shape == (2, 1) and np.allclose(stacked[:, 0], [5, 10])


def test_rigid_motion_has_zero_edge_error(bar):
    v, f = bar
    moved = _rigid(v, seed=3)
    for t in (0.0, 0.3, 1.0):
        err = quality.edge_length_error(moved, v, v, f, t)
        assert err.max() < 1e-12
    # any rigid copy of the source is "between" a source and its rigid copy
    err = quality.edge_length_error(_rigid(v, seed=5), v, moved, f, 0.7)
    assert err.max() < 1e-12


def test_uniform_scale_has_zero_error_against_blended_lengths(bar):
    v, f = bar
    s = 2.5
    morph = wm.LinearMorph(v, s * v, f)
    for t in (0.25, 0.5, 0.9):
        # every edge is (1 - t + t s) l0, which is exactly the blend (1 - t) l0 + t (s l0)
        assert quality.edge_length_error(morph(t), v, s * v, f, t).max() < 1e-12


def test_a_scaled_frame_errs_by_the_scale(bar):
    v, f = bar
    err = quality.edge_length_error(1.1 * v, v, v, f, 0.5)
    assert np.allclose(err, 0.1)


def test_linear_blend_of_a_quarter_turn_shrinks_edges_by_cos_45():
    # a flat triangle turned by 90 degrees about z: the linear midpoint is the map (I + R) / 2,
    # which scales every in-plane vector by cos(45 deg)
    p = np.array([[0.0, 0, 0], [1, 0, 0], [0.2, 0.7, 0]])
    rot = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    q = p @ rot.T
    f = [[0, 1, 2]]
    mid = wm.LinearMorph(p, q, f)(0.5)
    err = quality.edge_length_error(mid, p, q, f, 0.5)
    assert np.allclose(err, 1 - np.cos(np.pi / 4))


def test_arap_keeps_a_rigid_motion_rigid(bar):
    v, f = bar
    target = _rigid(v, seed=1)
    morph = wm.ARAPMorph(v, target, f, device="cpu")
    err = quality.edge_length_error(morph(0.5), v, target, f, 0.5)
    assert err.max() < 1e-6


def test_edge_error_stats_of_0_to_100():
    stats = quality.edge_error_stats(np.arange(101.0))
    assert stats.mean == pytest.approx(50.0)
    assert stats.p99 == pytest.approx(99.0)
    assert stats.max == 100.0


def test_edge_error_rejects_mismatched_shapes(bar):
    v, f = bar
    with pytest.raises(ValueError, match="same shape"):
        quality.edge_length_error(v[:-1], v, v, f, 0.5)
    with pytest.raises(ValueError, match="finite"):
        quality.edge_length_error(v, v, v, f, float("nan"))


# -- volume ---------------------------------------------------------------


def test_unit_cube_volume_is_one():
    v, f = shapes.bar(1, 1, 1, length=1.0, width=1.0)
    assert quality.is_closed(f)
    assert quality.enclosed_volume(v, f) == pytest.approx(1.0, abs=1e-12)


def test_box_volume_anywhere_and_reversed():
    v, f = shapes.bar(4, 3, 2, length=10.0, width=1.0)
    assert quality.enclosed_volume(v, f) == pytest.approx(10.0, rel=1e-12)
    assert quality.enclosed_volume(_rigid(v) + 1e3, f) == pytest.approx(10.0, rel=1e-9)
    assert quality.enclosed_volume(2 * v, f) == pytest.approx(80.0, rel=1e-12)
    assert quality.enclosed_volume(v, f[:, ::-1]) == pytest.approx(-10.0, rel=1e-12)


def test_icosphere_volume_approaches_the_ball():
    ball = 4.0 / 3.0 * np.pi
    gaps = []
    for sub in range(1, 5):
        v, f = shapes.icosphere(sub)
        vol = quality.enclosed_volume(v, f)
        assert vol < ball  # inscribed polyhedron
        gaps.append(ball - vol)
    assert all(a > b for a, b in zip(gaps, gaps[1:]))
    assert gaps[-1] / ball < 0.005
    # halving the edge length quarters the gap (second order)
    assert gaps[-1] / gaps[-2] == pytest.approx(0.25, abs=0.03)


def test_open_and_misoriented_meshes_are_not_closed():
    v, f = shapes.icosphere(1)
    assert quality.is_closed(f)
    assert not quality.is_closed(f[1:])
    flipped = f.copy()
    flipped[0] = flipped[0, ::-1]
    assert not quality.is_closed(flipped)
    with pytest.raises(ValueError, match="not closed"):
        quality.enclosed_volume(v, f[1:])


def test_capped_holes():
    v, f = shapes.icosphere(2)
    full = quality.enclosed_volume(v, f)
    # one triangle missing: its cap fan lies in the triangle's plane, so the volume is unchanged
    assert quality.hole_count(f[1:]) == 1
    assert quality.boundary_edges(f[1:]).shape == (3, 2)
    assert quality.enclosed_volume(v, f[1:], cap_holes=True) == pytest.approx(full, rel=1e-12)
    # two far-apart triangles missing: two holes
    far = int(np.argmax(np.linalg.norm(v[f].mean(axis=1) - v[f[0]].mean(axis=0), axis=1)))
    keep = np.setdiff1d(np.arange(len(f)), [0, far])
    assert quality.hole_count(f[keep]) == 2
    assert quality.enclosed_volume(v, f[keep], cap_holes=True) == pytest.approx(full, rel=1e-12)
    # a box with its whole x = 0 end missing: a planar square hole, the box's volume again
    b, bf = shapes.bar(4, 3, 2, length=10.0, width=1.0)
    open_end = bf[~np.all(b[bf][:, :, 0] == 0.0, axis=1)]
    assert quality.hole_count(open_end) == 1 and quality.hole_count(bf) == 0
    assert quality.enclosed_volume(b, open_end, cap_holes=True) == pytest.approx(10.0, rel=1e-12)


def test_frame_quality(bar):
    v, f = bar
    closed = quality.frame_quality(v, v, v, f, 0.5)
    assert closed["edge_error"].max == 0.0
    assert closed["volume"] == pytest.approx(10.0)
    flipped = f.copy()
    flipped[0] = flipped[0, ::-1]  # inconsistent orientation: no volume at all
    assert quality.frame_quality(v, v, v, flipped, 0.5)["volume"] is None
