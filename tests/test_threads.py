"""One morph shared by several Python threads (issue 10, item 1): every
frame computed concurrently is bitwise the frame the same call gives when
the calls run one after another."""

import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from warpmorph import ARAPMorph, KeyframeMorph, shapes

TIMES = np.linspace(-0.6, 1.6, 64)  # 64 values of t, inside and outside [0, 1]


def sphere_poses():
    vertices, faces = shapes.icosphere(3)
    return vertices, shapes.twisted_sphere(vertices), shapes.graded_sphere(vertices), faces


@pytest.fixture(scope="module")
def arap_morph():
    source, target, _, faces = sphere_poses()
    return ARAPMorph(source, target, faces, device="cpu")


@pytest.fixture(scope="module")
def keyframe_morph():
    a, b, c, faces = sphere_poses()
    return KeyframeMorph([a, b, c], faces, device="cpu")


def arap_job(morph, i):
    """Call i of the mix: a single frame, a batch (of 1 to 3 frames, the
    frame of t_i among them) or a frame into the caller's array."""
    t = TIMES[i]
    kind = i % 3
    if kind == 0:
        return morph(t)
    if kind == 1:
        others = TIMES[(i * 7 + np.arange(i % 3 + 1)) % TIMES.size]
        return morph.batch(np.concatenate([[t], others]))
    out = np.full((morph.n_vertices, 3), np.nan)
    result = morph(t, out=out)
    assert result is out
    return out


def keyframe_job(morph, i):
    t = TIMES[i] * 2.0  # the keys sit at 0, 1, 2
    if i % 2 == 0:
        return morph(t)
    return morph.batch([t, 2.0 - t, 0.5 * t])


def run_concurrently(job, morph, threads, rounds=2):
    """Every job on ``threads`` threads, released together; ``rounds`` times."""
    results = []
    for _ in range(rounds):
        start = threading.Barrier(threads)

        def task(i):
            if i < threads:
                start.wait()
            return job(morph, i)

        with ThreadPoolExecutor(max_workers=threads) as pool:
            results.append(list(pool.map(task, range(TIMES.size))))
    return results


def assert_bitwise(expected, results):
    for frames in results:
        wrong = [i for i, (a, b) in enumerate(zip(expected, frames)) if not np.array_equal(a, b)]
        assert not wrong, f"{len(wrong)} of {len(expected)} concurrent frames differ, first at t index {wrong[0]}"


@pytest.mark.parametrize("threads", [4, 8])
def test_arap_morph_shared_by_threads(arap_morph, threads):
    expected = [arap_job(arap_morph, i) for i in range(TIMES.size)]
    assert all(np.isfinite(frame).all() for frame in expected)
    assert_bitwise(expected, run_concurrently(arap_job, arap_morph, threads))
    # and the calls made afterwards on the main thread are unchanged
    assert_bitwise(expected, [[arap_job(arap_morph, i) for i in range(TIMES.size)]])


@pytest.mark.parametrize("threads", [4, 8])
def test_keyframe_morph_shared_by_threads(keyframe_morph, threads):
    expected = [keyframe_job(keyframe_morph, i) for i in range(TIMES.size)]
    assert_bitwise(expected, run_concurrently(keyframe_job, keyframe_morph, threads))


def test_frames_of_one_time_agree_across_threads(arap_morph):
    # the same t from 8 threads at once: one frame, bitwise
    t = 0.37
    expected = arap_morph(t)
    start = threading.Barrier(8)

    def task(_):
        start.wait()
        return [arap_morph(t) for _ in range(4)]

    with ThreadPoolExecutor(max_workers=8) as pool:
        frames = [frame for group in pool.map(task, range(8)) for frame in group]
    assert all(np.array_equal(frame, expected) for frame in frames)
