"""Batches interpolated in t (``warpmorph/frame/interpolation.py``): the
nodes, weights and bound against closed forms, and ARAPMorph's interpolated
batches against the numpy reference, its solved frames and its own rules
(where it interpolates, the check and its fallback)."""

import math

import numpy as np
import pytest

from warpmorph import ARAPMorph, KeyframeMorph, shapes
from warpmorph.frame import interpolation
from warpmorph.reference import ReferenceARAP


@pytest.fixture(scope="module")
def bar():
    vertices, faces = shapes.bar(8, 2, 2)
    return vertices, shapes.bend(vertices, 2.0), faces


@pytest.fixture(scope="module")
def morph(bar):
    return ARAPMorph(*bar, device="cpu")


def diagonal(*poses):
    points = np.concatenate(poses)
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


# -- the numerics, against closed forms --------------------------------------


def test_nodes_are_chebyshev_points_of_the_second_kind_with_exact_ends():
    nodes = interpolation.chebyshev_nodes(0.2, 0.9, 7)
    assert nodes[0] == 0.9 and nodes[-1] == 0.2
    expected = 0.55 + 0.35 * np.cos(np.arange(7) * np.pi / 6)
    np.testing.assert_allclose(nodes, expected, rtol=0, atol=1e-15)
    assert (np.diff(nodes) < 0).all()


def test_weights_reproduce_polynomials_below_the_node_count():
    rng = np.random.default_rng(3)
    nodes = interpolation.chebyshev_nodes(0.0, 1.0, 12)
    times = np.concatenate([rng.uniform(0, 1, 50), nodes[[0, 5, 11]]])
    weights = interpolation.interpolation_weights(nodes, times)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, rtol=0, atol=1e-14)
    poly = np.polynomial.Polynomial(rng.standard_normal(12))  # degree 11: exact through 12 points
    np.testing.assert_allclose(weights @ poly(nodes), poly(times), rtol=0, atol=1e-11)
    for row, node in zip(weights[-3:], (0, 5, 11)):  # a time at a node takes that node's value alone
        assert row[node] == 1.0 and np.count_nonzero(row) == 1


@pytest.mark.parametrize("theta, length", [(0.3, 1.0), (np.pi, 1.0), (3.5, 1.0), (2 * np.pi, 0.25), (6.0, 1.0)])
def test_node_count_interpolates_a_turning_stretch_within_its_bound(theta, length):
    # a face's share: a vector turned by t theta and stretched linearly in t, each coordinate
    # (1 - t + 2 t) (cos, sin)(t theta): the kind of function the bound is for
    tolerance = 1e-10
    count = interpolation.node_count(theta, length, tolerance=tolerance)
    assert count is not None and count < interpolation.MAX_NODES
    nodes = interpolation.chebyshev_nodes(0.1, 0.1 + length, count)
    times = np.linspace(0.1, 0.1 + length, 997)

    def share(t):
        return np.stack([(1 + t) * np.cos(theta * t), (1 + t) * np.sin(theta * t)], axis=1)

    got = interpolation.interpolation_weights(nodes, times) @ share(nodes)
    err = np.abs(got - share(times)).max() / 2.0  # relative to the share's size (at most 2 here)
    assert err <= tolerance
    fewer = interpolation.chebyshev_nodes(0.1, 0.1 + length, count - 2)
    assert np.abs(interpolation.interpolation_weights(fewer, times) @ share(fewer) - share(times)).max() > 1e-3 * err


def test_node_count_of_no_turn_is_a_line_and_of_huge_turns_none():
    assert interpolation.node_count(0.0, 1.0) == 2
    assert interpolation.node_count(1.0, 0.0) == 2
    assert interpolation.node_count(60.0, 1.0) is None  # beyond MAX_NODES
    counts = [interpolation.node_count(theta, 1.0) for theta in (0.5, 1.0, 2.0, 3.0)]
    assert counts == sorted(counts) and counts[0] < counts[-1]
    theta, k = 2.0, interpolation.node_count(2.0, 1.0)  # the bound, written out, meets the tolerance at k only
    bound = [theta ** (j - 1) * (theta + 2 * j) / (2 ** (2 * j - 2) * math.factorial(j)) for j in (k - 1, k)]
    assert bound[0] > interpolation.SERIES_TOLERANCE >= bound[1]


def test_check_index_is_where_the_node_polynomial_is_largest():
    nodes = interpolation.chebyshev_nodes(0.0, 1.0, 5)
    times = np.array([nodes[2], 0.03, 0.5 + 1e-3, 0.93])
    omega = np.abs(np.prod(times[:, None] - nodes[None, :], axis=1))
    assert interpolation.check_index(nodes, times) == int(np.argmax(omega))
    assert interpolation.check_index(nodes, nodes[[0, 3]]) is None


# -- ARAPMorph.batch ----------------------------------------------------------


def test_interpolated_batch_matches_the_numpy_reference(bar):
    source, target, faces = bar
    morph = ARAPMorph(source, target, faces, device="cpu", robust=False, consistent_rotations=False)
    times = np.random.default_rng(0).permutation(np.linspace(0.0, 1.0, 64))  # any order
    assert morph._interpolation_nodes(times) is not None
    reference = ReferenceARAP(source, target, faces, system="reduced")
    frames = morph.batch(times)
    box = diagonal(source, target)
    for t, frame in zip(times, frames):
        assert np.abs(frame - reference(t)).max() <= 1e-9 * box


def test_interpolated_batch_is_the_solved_batch_to_round_off(morph, bar):
    times = np.concatenate([np.linspace(0.0, 1.0, 50), [0.37, 0.37]])  # a repeated time too
    nodes = morph._interpolation_nodes(times)
    assert nodes is not None and nodes.size < times.size / 2
    interpolated = morph.batch(times)
    solved = morph.batch(times, interpolate=False)
    assert np.abs(interpolated - solved).max() <= 1e-11 * diagonal(*bar[:2])
    assert not np.array_equal(interpolated, solved)  # interpolated indeed
    np.testing.assert_array_equal(interpolated[0], morph(0.0))  # the ends are nodes: the solved frames
    np.testing.assert_array_equal(interpolated[49], morph(1.0))
    np.testing.assert_array_equal(interpolated[-1], interpolated[-2])
    check = interpolation.check_index(nodes, times)
    np.testing.assert_array_equal(interpolated[check], morph(times[check]))  # the check time's solved frame


def test_interpolated_batch_into_out_and_deterministic(morph):
    times = np.linspace(0.1, 0.8, 40)
    expected = morph.batch(times)
    out = np.full_like(expected, np.nan)
    assert morph.batch(times, out=out) is out
    np.testing.assert_array_equal(out, expected)
    shorter = np.linspace(0.4, 0.5, 40)  # a shorter interval needs fewer nodes
    assert morph._interpolation_nodes(shorter).size < morph._interpolation_nodes(times).size


def test_a_failed_check_solves_every_frame(morph, monkeypatch):
    times = np.linspace(0.0, 1.0, 48)
    solved = morph.batch(times, interpolate=False)
    monkeypatch.setattr(interpolation, "CHECK_TOLERANCE", -1.0)  # no interpolated frame passes
    np.testing.assert_array_equal(morph.batch(times), solved)


@pytest.mark.parametrize("times", [np.linspace(-0.2, 1.0, 64), np.linspace(0.0, 1.0, 8), np.linspace(0, 1, 2)])
def test_batches_outside_the_unit_interval_or_short_are_solved(morph, times):
    assert morph._interpolation_nodes(times) is None
    np.testing.assert_array_equal(morph.batch(times), morph.batch(times, interpolate=False))


def test_refined_batches_are_solved(bar):
    morph = ARAPMorph(*bar, device="cpu", refine="shells")
    times = np.linspace(0.0, 1.0, 40)
    assert morph._interpolation_nodes(times) is None


def test_nodes_follow_set_rotations(bar):
    morph = ARAPMorph(*bar, device="cpu")
    times = np.linspace(0.0, 1.0, 64)
    before = morph._interpolation_nodes(times).size
    axes, angles = morph.rotation_axes, morph.rotation_angles
    morph.set_rotations(axes, angles + 2.0 * np.pi)  # the long way round: more turning to follow
    after = morph._interpolation_nodes(times)
    assert after.size > before
    frames = morph.batch(times)
    np.testing.assert_allclose(frames[7], morph(times[7]), rtol=0, atol=1e-11 * diagonal(*bar[:2]))


def test_keyframe_batches_are_interpolated_per_segment(bar):
    source, target, faces = bar
    middle = shapes.bend(source, 1.0)
    keys = KeyframeMorph([source, middle, target], faces, device="cpu")
    times = np.linspace(0.0, 1.0, 161)
    frames = keys.batch(times)
    for i in (0, 13, 80, 117, 160):
        np.testing.assert_allclose(frames[i], keys(times[i]), rtol=0, atol=1e-11 * diagonal(source, target))


def test_keyframes_pass_interpolate_on(bar):
    source, target, faces = bar
    keys = KeyframeMorph([source, shapes.bend(source, 1.0), target], faces, device="cpu")
    times = np.linspace(0.0, 2.0, 161)
    solved = keys.batch(times, interpolate=False)
    for i in (0, 13, 80, 117, 160):
        np.testing.assert_array_equal(solved[i], keys(times[i]))
    assert not np.array_equal(keys.batch(times), solved)


@pytest.mark.parametrize("value", ["yes", 1, None])
def test_interpolate_must_be_a_bool(morph, bar, value):
    with pytest.raises(ValueError, match="interpolate must be True or False"):
        morph.batch([0.5], interpolate=value)
    keys = KeyframeMorph([bar[0], bar[1]], bar[2], device="cpu")
    with pytest.raises(ValueError, match="interpolate must be True or False"):
        keys.batch([0.5], interpolate=value)


# -- the native combination, against numpy -----------------------------------


@pytest.mark.parametrize("width", [3, 8, 515, 1031, 2055, 5001])  # from 512 columns on, two threads split them
@pytest.mark.parametrize("k, count", [(1, 2), (2, 7), (5, 16), (8, 3)])
def test_combine_is_the_weighted_sum_on_one_thread_two_and_numpy(width, k, count):
    rng = np.random.default_rng(width + k)
    nodes = interpolation.chebyshev_nodes(0.0, 1.0, count)
    weights = interpolation.interpolation_weights(nodes, rng.uniform(0.0, 1.0, k))
    solved = rng.standard_normal((count, width, 1)) + 100.0
    expected = (weights @ solved.reshape(count, -1)).reshape(k, width, 1)  # the plain sum, numpy's
    bare = k // 2
    got = {}
    for threads in (1, 2, None):
        out = np.full((k, width, 1), np.nan)
        interpolation.combine(weights, solved, out, threads, bare=bare)
        assert np.isfinite(out).all()
        sums = weights[bare, 1:] @ (solved[1:, :, 0] - solved[0, :, 0])
        np.testing.assert_allclose(out[bare, :, 0], sums, rtol=0, atol=1e-12)  # the bare row: the sum alone
        out[bare] += solved[0]
        np.testing.assert_allclose(out, expected, rtol=0, atol=1e-12)
        got[threads] = out
    np.testing.assert_array_equal(got[1], got[2])  # the same sums, whatever the threads


def test_combine_reproduces_a_constant_frame_exactly_far_from_the_origin():
    nodes = interpolation.chebyshev_nodes(0.0, 1.0, 9)
    weights = interpolation.interpolation_weights(nodes, np.linspace(0.01, 0.99, 7))
    solved = np.broadcast_to(np.array([1e7 + 0.1, -3e7, 12345.678]), (9, 600, 3)).copy()
    for threads in (1, 2, None):
        out = np.empty((7, 600, 3))
        interpolation.combine(weights, solved, out, threads)
        np.testing.assert_array_equal(out, solved[:7])  # a plain weighted sum would round at 1e7


# -- what ARAPMorph.batch solves -----------------------------------------------


def _solves(morph, monkeypatch):
    """The number of times of each ``_solved`` call of ``morph``."""
    sizes = []
    solved = morph._solved

    def spy(times, out):
        sizes.append(times.size)
        return solved(times, out)

    monkeypatch.setattr(morph, "_solved", spy)
    return sizes


def test_an_interpolated_batch_solves_the_nodes_of_the_bound_and_one_check(morph, monkeypatch):
    times = np.linspace(0.2, 0.9, 64)
    count = interpolation.node_count(morph._largest_angle, 0.7)
    assert count == interpolation.node_count(float(np.abs(morph.rotation_angles).max()), 0.7)
    sizes = _solves(morph, monkeypatch)
    morph.batch(times)
    assert sizes == [count + 1]  # K nodes and the check, no fallback


def test_a_mesh_far_from_the_origin_is_interpolated_too(bar, monkeypatch):
    source, target, faces = bar
    offset = np.array([1e7, -2e7, 3e6])
    far = ARAPMorph(source + offset, target + offset, faces, device="cpu")
    times = np.linspace(0.0, 1.0, 64)
    sizes = _solves(far, monkeypatch)
    frames = far.batch(times)
    assert len(sizes) == 1  # the check passed: no frame solved twice
    solved = far.batch(times, interpolate=False)
    ulp = np.spacing(np.abs(solved).max()) / diagonal(source, target)  # the coordinates' last digit, 2.9e-10 of the box
    assert max(float(far._normal.end_misses(a, b).max()) for a, b in zip(frames, solved)) <= 4 * ulp


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_a_time_a_hair_from_a_node_is_that_node(morph, monkeypatch):
    times = np.linspace(0.0, 1.0, 64)
    times[1] = 1e-320  # subnormal: 1 / (t - 0) would overflow
    sizes = _solves(morph, monkeypatch)
    frames = morph.batch(times)
    assert sizes == [morph._interpolation_nodes(times).size + 1]  # interpolated: no fallback hid a bad row
    assert np.isfinite(frames).all()
    np.testing.assert_array_equal(frames[1], frames[0])
    np.testing.assert_allclose(frames[1], morph(1e-320), rtol=0, atol=1e-12 * diagonal(*morph_poses(morph)))


def morph_poses(morph):
    return morph.source, morph.target


@pytest.mark.parametrize("times", [np.full(64, 0.4), np.tile([0.1, 0.5, 0.9], 30)])
def test_batches_of_few_distinct_times_are_solved(morph, times):
    assert morph._interpolation_nodes(times) is None
    np.testing.assert_array_equal(morph.batch(times), morph.batch(times, interpolate=False))
