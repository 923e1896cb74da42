"""``KeyframeMorph``: piecewise ARAP through K >= 2 poses."""

import numpy as np
import pytest

import warpmorph as wm
from warpmorph import shapes

TIMES = [0.0, 1.0, 2.5, 3.0]


@pytest.fixture(scope="module")
def poses():
    V, F = shapes.bar(12, 2, 2)
    bent = shapes.bend(V, np.radians(60))
    return [V, bent, shapes.twist(bent, np.radians(90)), shapes.bend(V, np.radians(-40))], F


@pytest.fixture(scope="module", params=["linear", "ease"])
def morph(request, poses):
    P, F = poses
    return wm.KeyframeMorph(P, F, times=TIMES, timing=request.param)


def _one_sided_velocities(m, t, h=1e-4):
    """Second-order one-sided differences from the left and from the right of ``t``."""
    left = m.batch([t - 2 * h, t - h, t])
    right = m.batch([t, t + h, t + 2 * h])
    v_left = (left[0] - 4 * left[1] + 3 * left[2]) / (2 * h)
    v_right = (-3 * right[0] + 4 * right[1] - right[2]) / (2 * h)
    return v_left, v_right


def test_passes_exactly_through_every_key(morph, poses):
    P, _ = poses
    for t, pose in zip(TIMES, P):
        np.testing.assert_allclose(morph(t), pose, atol=1e-9, rtol=0)
    np.testing.assert_allclose(morph.batch(TIMES), np.stack(P), atol=1e-9, rtol=0)


def test_linear_timing_is_each_segment_s_arap_morph(poses):
    P, F = poses
    m = wm.KeyframeMorph(P, F, times=TIMES)
    for i in range(3):
        seg = wm.ARAPMorph(P[i], P[i + 1], F)
        for s in (0.2, 0.7):
            t = TIMES[i] + s * (TIMES[i + 1] - TIMES[i])
            np.testing.assert_allclose(m(t), seg(s), atol=1e-9)


def test_default_times_are_0_to_k_minus_1(poses):
    P, F = poses
    m = wm.KeyframeMorph(P, F)
    np.testing.assert_array_equal(m.times, [0.0, 1.0, 2.0, 3.0])
    assert m.n_keys == 4 and len(m.segments) == 3
    np.testing.assert_allclose(m(2.5), wm.ARAPMorph(P[2], P[3], F)(0.5), atol=1e-9)


def test_batch_matches_single_frames_and_holds_outside_the_keys(morph, poses):
    P, _ = poses
    ts = np.array([3.0, -1.0, 0.4, 2.9, 1.7, 1.0, 7.0, 0.4])
    frames = morph.batch(ts)
    for t, frame in zip(ts, frames):
        np.testing.assert_allclose(frame, morph(t), atol=1e-12)
    np.testing.assert_array_equal(frames[1], P[0])
    np.testing.assert_array_equal(frames[6], P[-1])
    assert morph.batch([]).shape == (0,) + P[0].shape


def test_linear_timing_jumps_in_velocity_at_the_keys(poses):
    P, F = poses
    m = wm.KeyframeMorph(P, F, times=TIMES)
    v_left, v_right = _one_sided_velocities(m, 1.0)
    assert np.abs(v_left - v_right).max() > 0.3 * np.abs(v_right).max()


def test_ease_timing_stops_smoothly_at_every_key(poses):
    P, F = poses
    m = wm.KeyframeMorph(P, F, times=TIMES, timing="ease")
    scale = np.abs(P[1] - P[0]).max()
    for t in TIMES[1:-1]:
        v_left, v_right = _one_sided_velocities(m, t)
        assert np.abs(v_left).max() < 1e-5 * scale and np.abs(v_right).max() < 1e-5 * scale
    # and in between it moves along the plain piecewise ARAP path
    seg = wm.ARAPMorph(P[1], P[2], F)
    np.testing.assert_allclose(m(1.75), seg(0.5), atol=1e-9)


def test_ease_timing_is_a_c2_time_warp_of_the_linear_one(poses):
    P, F = poses
    ease = wm.KeyframeMorph(P, F, times=TIMES, timing="ease")
    linear = wm.KeyframeMorph(P, F, times=TIMES)
    for u in (0.1, 0.5, 0.8):
        s = 6 * u**5 - 15 * u**4 + 10 * u**3
        np.testing.assert_allclose(ease(1.0 + 1.5 * u), linear(1.0 + 1.5 * s), atol=1e-9)
    # the acceleration goes to zero at the keys from both sides: second
    # differences over h and h/10 shrink about tenfold (linearly in h)
    for t in TIMES[1:-1]:
        acc = []
        for h in (1e-3, 1e-4):
            f = ease.batch([t - 2 * h, t - h, t, t + h, t + 2 * h])
            acc.append([np.abs(f[0] - 2 * f[1] + f[2]).max() / h**2, np.abs(f[2] - 2 * f[3] + f[4]).max() / h**2])
        assert np.all(np.array(acc[1]) < 0.2 * np.array(acc[0]))


def test_options_reach_every_segment(poses):
    P, F = poses
    m = wm.KeyframeMorph(P, F, area_weighted=True, consistent_rotations=False, anchor=5)
    assert all(not s.consistent_rotations and s.anchor == 5 for s in m.segments)
    np.testing.assert_allclose(m(0.5), wm.ARAPMorph(P[0], P[1], F, area_weighted=True, consistent_rotations=False,
                                                    anchor=5)(0.5), atol=1e-9)


def test_a_twist_past_180_degrees_in_two_keys():
    # the middle key twists by 150, the last by 300: each segment turns by 150
    V, F = shapes.bar(16, 2, 2)
    P = [V, shapes.twist(V, np.radians(150)), shapes.twist(V, np.radians(300))]
    m = wm.KeyframeMorph(P, F)
    length = V[:, 0].max()
    for t in (0.5, 1.5):
        assert np.abs(m(t) - shapes.twist(V, np.radians(150 * t))).max() < 0.02 * length


def test_accepts_a_stacked_array(poses):
    P, F = poses
    m = wm.KeyframeMorph(np.stack(P[:2]), F)
    np.testing.assert_allclose(m(1.0), P[1], atol=1e-9)


@pytest.mark.parametrize(
    "make, error, match",
    [
        (lambda P, F: wm.KeyframeMorph(P[:1], F), ValueError, "at least 2 poses"),
        (lambda P, F: wm.KeyframeMorph([], F), ValueError, "at least 2 poses"),
        (lambda P, F: wm.KeyframeMorph(P, F, times=[0, 1, 1, 2]), ValueError, "increase strictly: key 2"),
        (lambda P, F: wm.KeyframeMorph(P, F, times=[0, 2, 1, 3]), ValueError, "increase strictly"),
        (lambda P, F: wm.KeyframeMorph(P, F, times=[0, 1, 2]), ValueError, "one time per pose"),
        (lambda P, F: wm.KeyframeMorph(P, F, times=[0, 1, np.nan, 3]), ValueError, "finite"),
        (lambda P, F: wm.KeyframeMorph([P[0], P[1][:-1]], F), wm.MeshError, "key 1 has .* do not conform"),
        (lambda P, F: wm.KeyframeMorph([P[0], P[1][:, :2]], F), wm.MeshError, "key 1"),
        (lambda P, F: wm.KeyframeMorph(P, F, timing="smooth"), ValueError, "timing"),
        (lambda P, F: wm.KeyframeMorph(P[0], F), ValueError, "list of"),
    ],
)
def test_bad_input_is_refused(poses, make, error, match):
    P, F = poses
    with pytest.raises(error, match=match):
        make(P, F)


def test_bad_times_are_refused(morph):
    with pytest.raises(ValueError):
        morph(np.inf)
    with pytest.raises(ValueError):
        morph.batch([0.0, np.nan])


@pytest.mark.parametrize("timing", ["linear", "ease"])
def test_linear_method_blends_neighbouring_keys(poses, timing):
    P, F = poses
    m = wm.KeyframeMorph(P, F, times=TIMES, timing=timing, method="linear")
    assert m.method == "linear" and m.n_vertices == P[0].shape[0]
    np.testing.assert_array_equal(m.faces, F)
    for i in range(3):
        for u in (0.0, 0.3, 0.9):
            s = 6 * u**5 - 15 * u**4 + 10 * u**3 if timing == "ease" else u
            t = TIMES[i] + u * (TIMES[i + 1] - TIMES[i])
            np.testing.assert_allclose(m(t), (1 - s) * P[i] + s * P[i + 1], atol=1e-12)
    np.testing.assert_array_equal(m.batch([-5.0, 9.0]), np.stack([P[0], P[-1]]))  # held outside the keys
    np.testing.assert_array_equal(m.batch(TIMES), np.stack(P))


def test_arap_keyframes_report_their_size(poses):
    P, F = poses
    m = wm.KeyframeMorph(P[:2], F)
    assert m.method == "arap" and m.n_vertices == P[0].shape[0] and m.faces.shape == F.shape


@pytest.mark.parametrize(
    "kwargs, match",
    [({"method": "spline"}, "method must be one of"), ({"method": "linear", "anchor": 3}, "anchor.*method='linear'")],
)
def test_bad_method_options_are_refused(poses, kwargs, match):
    P, F = poses
    with pytest.raises(ValueError, match=match):
        wm.KeyframeMorph(P, F, **kwargs)
