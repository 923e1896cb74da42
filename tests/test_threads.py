"""One morph shared by several Python threads (issue 10, item 1): every
frame computed concurrently is bitwise the frame the same call gives when
the calls run one after another."""

import importlib.util
import os
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from warpmorph import ARAPMorph, KeyframeMorph, shapes
from warpmorph.frame import stages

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
    """Call i of the mix: a single frame, a batch (of 2 to 4 frames, the
    frame of t_i among them, or now and then more than one chunk), a frame
    into the caller's array, or a frame kept on the device."""
    t = TIMES[i]
    kind = i % 4
    if kind == 0:
        return morph(t)
    if kind == 1:
        count = morph.BATCH_CHUNK + 3 if i % 16 == 1 else i % 3 + 1
        others = TIMES[(i * 7 + np.arange(count)) % TIMES.size]
        return morph.batch(np.concatenate([[t], others]))
    if kind == 2:
        out = np.full((morph.n_vertices, 3), np.nan)
        result = morph(t, out=out)
        assert result is out
        return out
    return morph.frame_on_device(t).numpy()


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


def test_arap_morph_with_a_two_thread_solve_shared_by_threads():
    source, target, _, faces = sphere_poses()
    morph = ARAPMorph(source, target, faces, device="cpu")
    morph.solver.threads, morph.solver.parallel_work = min(2, len(os.sched_getaffinity(0))), 0  # every solve split
    morph.solver.adaptive = False
    expected = [arap_job(morph, i) for i in range(TIMES.size)]
    assert_bitwise(expected, run_concurrently(arap_job, morph, 4, rounds=1))


def test_arap_morph_with_timed_thread_choices_shared_by_threads(monkeypatch):
    # the default: each frame's solve and face loop take one or two threads by their measured time; every
    # solve and face loop here may split, so the choices move while the threads run: the bits must not
    monkeypatch.setattr(stages, "FACE_SPLIT_FACES", 0)
    source, target, _, faces = sphere_poses()
    morph = ARAPMorph(source, target, faces, device="cpu")
    morph.solver.threads, morph.solver.parallel_work = min(2, len(os.sched_getaffinity(0))), 0
    assert morph.solver.adaptive
    expected = [arap_job(morph, i) for i in range(TIMES.size)]
    inside = np.linspace(0.0, 1.0, 40)  # batches of times in [0, 1] run as two sets of frames, one a thread
    solved = morph.batch(inside, interpolate=False)
    assert all(np.array_equal(morph(t), frame) for t, frame in zip(inside, solved))
    assert morph._interpolation_nodes(inside) is not None
    interpolated = morph.batch(inside)  # from a few solved frames (frame/interpolation.py)
    assert_bitwise(expected, run_concurrently(arap_job, morph, 4, rounds=3))
    with ThreadPoolExecutor(4) as pool:
        for got, want in pool.map(lambda i: (morph.batch(inside, interpolate=i % 2 == 0), i), range(4)):
            assert np.array_equal(got, interpolated if want % 2 == 0 else solved)


@pytest.mark.skipif(importlib.util.find_spec("cholespy") is None, reason="cholespy is not installed")
def test_cholmod_morph_shared_by_threads():
    source, target, _, faces = sphere_poses()
    morph = ARAPMorph(source, target, faces, device="cpu", solver="cholmod")
    expected = [arap_job(morph, i) for i in range(TIMES.size)]
    assert_bitwise(expected, run_concurrently(arap_job, morph, 4, rounds=1))


# The level-scheduled solve crashes the process when threads share it on the
# CPU (so the check runs in a child process): Warp's CPU tile kernels keep
# their "shared memory" pointer in one static variable on x86-64
# (warp/native/tile.h, "Ideally this would be thread_local"), and ctypes lets
# go of the GIL during a launch, so two tiled launches at once corrupt it.
# Crashed within 15 rounds in each of 6 runs, measured on this 2-core CPU.
LEVELS_CHILD = """
import sys
from concurrent.futures import ThreadPoolExecutor
import numpy as np
from warpmorph import ARAPMorph, shapes
vertices, faces = shapes.icosphere(3)
morphs = [ARAPMorph(vertices, shapes.twisted_sphere(vertices), faces, device="cpu", solver="levels"),
          ARAPMorph(vertices, shapes.graded_sphere(vertices), faces, device="cpu", solver="levels")]
times = np.linspace(-0.6, 1.6, 64)
expected = [[m(t) for t in times] for m in morphs]
jobs = [(j % 2, i) for j in range(2) for i in range(times.size)]
for _ in range(60):
    with ThreadPoolExecutor(max_workers=8) as pool:
        frames = list(pool.map(lambda job: morphs[job[0]](times[job[1]]), jobs))
    wrong = sum(not np.array_equal(f, expected[m][i]) for f, (m, i) in zip(frames, jobs))
    if wrong:
        sys.exit(f"{wrong} wrong frames")
print("ok")
"""


@pytest.mark.slow
def test_levels_solver_shared_by_threads_in_a_child_process():
    child = subprocess.run([sys.executable, "-c", LEVELS_CHILD], capture_output=True, text=True, timeout=300,
                           env=dict(os.environ))
    assert child.returncode == 0 and child.stdout.strip().endswith("ok"), (child.returncode, child.stderr[-2000:])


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
