"""The process-wide helper thread of the CPU kernels (warpmorph.solve.worker):
it runs the second half of split loops, every frame stays bitwise the
one-thread frame whether the helper, a thread per phase or no second thread
runs it, and the thread is one per process, stops and restarts cleanly, and
survives exceptions, Python threads, forks and interpreter exit."""

import ctypes
import os
import select
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import warpmorph as wm
from warpmorph import shapes
from warpmorph.solve import worker

pytestmark = pytest.mark.skipif(not worker.supported(), reason="the helper thread needs Linux on x86-64 or aarch64")


@pytest.fixture(scope="module")
def pose():
    src, faces = shapes.bar(12, 3, 3)
    return src, shapes.bend(shapes.twist(src, 0.9), 1.2), faces


def split_morph(pose, threads):
    """A morph whose solve and face loop always take ``threads`` threads, however small."""
    morph = wm.ARAPMorph(*pose, device="cpu")
    morph.solver.threads, morph.solver.adaptive, morph.solver.parallel_work = threads, False, 0
    buffers = morph._buffers(1)
    buffers.split_choice.fixed = threads
    return morph


@pytest.fixture(scope="module")
def one_thread_frames(pose):
    morph = split_morph(pose, 1)
    return {t: morph(t).copy() for t in (0.2, 0.37, 0.9)}


def helper_threads():
    return [t for t in threading.enumerate() if t.name == "warpmorph-helper"]


def handoffs():
    """Split phases handed to the helper so far: each one it ran or its caller took back."""
    return sum(worker.served())


def test_the_helper_runs_the_split_halves_bitwise(pose, one_thread_frames, monkeypatch):
    from warpmorph.frame import stages

    monkeypatch.setattr(stages, "FACE_SPLIT_FACES", 0)
    morph = split_morph(pose, 2)
    assert morph._plan.split_face > 0
    before = handoffs()
    for _ in range(5):
        for t, expected in one_thread_frames.items():
            np.testing.assert_array_equal(morph(t), expected)
    assert worker.running() and len(helper_threads()) == 1
    assert handoffs() - before == 5 * 3 * 3  # each frame: a face loop and two passes of the solve
    # which of them the helper runs depends on the load (a late helper's job is taken back): run
    # frames until it has run some (at once on a quiet machine), checking each
    ran, deadline = worker.served()[0], time.monotonic() + 10.0
    while worker.served()[0] == ran and time.monotonic() < deadline:
        np.testing.assert_array_equal(morph(0.37), one_thread_frames[0.37])
    assert worker.served()[0] > ran


def test_one_helper_for_many_morphs_and_none_left_after_stop(pose, one_thread_frames):
    morphs = [split_morph(pose, 2) for _ in range(4)]
    for morph in morphs:
        np.testing.assert_array_equal(morph(0.37), one_thread_frames[0.37])
    del morphs
    assert len(helper_threads()) == 1
    worker.stop()
    assert not helper_threads() and not worker.running()
    morph = split_morph(pose, 2)  # launches recorded now start it again
    np.testing.assert_array_equal(morph(0.9), one_thread_frames[0.9])
    assert len(helper_threads()) == 1


def test_a_job_posted_as_the_helper_stops_is_run_by_the_next():
    """A caller that posted its half just as the helper stopped holds the
    control block: a restart must leave its claim, and the new helper runs the
    job (here posted by hand, a ctypes function) or the caller takes it back."""
    worker.address()
    worker.stop()
    ran = []
    job = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_void_p)(lambda arg: ran.append(arg))
    control = worker._control
    words = control[:4].view(np.int32)
    words[worker._OWNER] = 1  # as a caller's try-lock
    control[worker._JOB], control[worker._ARG] = ctypes.cast(job, ctypes.c_void_p).value, 7
    words[worker._STATE] = 1  # posted
    try:
        worker.address()
        deadline = time.monotonic() + 10.0
        while words[worker._STATE] != 3 and time.monotonic() < deadline:
            time.sleep(1e-3)
        assert words[worker._STATE] == 3 and ran == [7] and worker.running()
    finally:  # released as its caller would
        words[worker._STATE] = 0
        words[worker._OWNER] = 0


def test_frames_are_right_while_the_helper_is_stopped(pose, one_thread_frames):
    """Launches recorded with the helper's address fall back to a thread per phase while it is stopped."""
    morph = split_morph(pose, 2)
    morph(0.2)
    worker.stop()
    for t, expected in one_thread_frames.items():
        np.testing.assert_array_equal(morph(t), expected)
    worker.address()
    np.testing.assert_array_equal(morph(0.2), one_thread_frames[0.2])


def test_where_no_thread_can_start_frames_take_a_thread_per_phase(pose, one_thread_frames, monkeypatch):
    """At interpreter shutdown or at a thread limit, starting the helper fails: address() is then 0."""
    worker.stop()

    def refuse(thread):
        raise RuntimeError("can't create new thread at interpreter shutdown")

    monkeypatch.setattr(threading.Thread, "start", refuse)
    assert worker.address() == 0
    morph = split_morph(pose, 2)
    np.testing.assert_array_equal(morph(0.9), one_thread_frames[0.9])
    assert not worker.running()


def test_a_failed_call_leaves_the_helper_usable(pose, one_thread_frames):
    morph = split_morph(pose, 2)
    with pytest.raises(ValueError):
        morph(float("nan"))
    with pytest.raises(ValueError):
        morph.batch([0.1, 0.2], out=np.empty((3, morph.n_vertices, 3)))
    np.testing.assert_array_equal(morph(0.37), one_thread_frames[0.37])
    assert worker.running()


def test_several_python_threads_share_the_helper(pose, one_thread_frames):
    """Callers that find the helper taken start a thread of their own: every frame stays right."""
    morph = split_morph(pose, 2)
    errors = []

    def run():
        try:
            for _ in range(20):
                for t, expected in one_thread_frames.items():
                    np.testing.assert_array_equal(morph(t), expected)
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=run, daemon=True) for _ in range(4)]  # a hang fails, not blocks the run
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=60)
    assert not errors and not any(thread.is_alive() for thread in threads)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork")
def test_a_forked_child_computes_frames_without_the_helper(pose, one_thread_frames):
    morph = split_morph(pose, 2)
    morph(0.37)
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: no helper thread here; frames must still be right, and not hang
        ok = bool(np.array_equal(morph(0.37), one_thread_frames[0.37])) and not worker.running()
        os.write(write, b"1" if ok else b"0")
        os._exit(0)
    os.close(write)
    assert child_answer(pid, read) == b"1"  # a hung child fails the test, not the run
    np.testing.assert_array_equal(morph(0.37), one_thread_frames[0.37])


def child_answer(pid, read, seconds=60.0):
    """The one byte a forked child writes to ``read``, or b"hung" (the child is then killed)."""
    ready, _, _ = select.select([read], [], [], seconds)
    answer = os.read(read, 1) if ready else b"hung"
    if not ready:
        os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
    os.close(read)
    return answer


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork")
def test_a_child_forked_while_the_helper_starts_or_stops_can_start_its_own(pose, one_thread_frames):
    """The parent's start/stop lock, held by another of its threads at the
    fork, must not be held in the child: there the first frame starts a helper."""
    worker.stop()
    read, write = os.pipe()
    with worker._lock:  # as a thread of the parent in stop() or in a start
        pid = os.fork()
        if pid == 0:
            morph = split_morph(pose, 2)
            ok = bool(np.array_equal(morph(0.37), one_thread_frames[0.37])) and worker.running()
            os.write(write, b"1" if ok else b"0")
            os._exit(0)
    os.close(write)
    assert child_answer(pid, read) == b"1"


def test_the_interpreter_exits_with_the_helper_running():
    code = ("import numpy as np, warpmorph as wm; from warpmorph import shapes; from warpmorph.solve import worker\n"
            "s, f = shapes.bar(8, 2, 2); m = wm.ARAPMorph(s, shapes.twist(s, 0.5), f, device='cpu')\n"
            "m.solver.threads, m.solver.adaptive, m.solver.parallel_work = 2, False, 0\n"
            "m(0.5); assert worker.running(); print('ok')\n")
    env = dict(os.environ)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 0 and done.stdout.strip().endswith("ok"), done.stderr[-2000:]


def test_a_frame_takes_one_or_two_threads_for_all_its_stages(pose, monkeypatch):
    """The default (adaptive) morph chooses the threads of a whole frame: two
    threads hand the face loop and both passes to the helper, one thread hands
    nothing, both give the same bits, and both sides get measured."""
    from warpmorph.frame import stages

    monkeypatch.setattr(stages, "FACE_SPLIT_FACES", 0)
    morph = wm.ARAPMorph(*pose, device="cpu")
    morph.solver.threads, morph.solver.parallel_work = 2, 0
    assert morph.solver.adaptive
    choice = morph._buffers(1).frame_choice
    frames = {}
    for threads in (2, 1):
        choice.fixed = threads
        morph(0.37)
        before = handoffs()
        frames[threads] = morph(0.37).copy()
        assert handoffs() - before == (3 if threads == 2 else 0)
    np.testing.assert_array_equal(frames[1], frames[2])
    choice.fixed = None
    for _ in range(6):
        np.testing.assert_array_equal(morph(0.37), frames[1])
    assert choice.seconds[1] is not None and choice.seconds[2] is not None


def _seen_on(cpu):
    """Once the helper sleeps, mark it last seen on ``cpu`` (as its loop notes it when the scheduler ran it
    there): the next caller on ``cpu`` finds it there."""
    words = worker._control.view(np.int32)
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        # a helper still owed a wake by the last frame (not yet scheduled since) looks asleep, then wakes,
        # spins and notes its own CPU: mark it only once it stays asleep with the mark for 20 ms
        while words[worker._SLEEPING] != 1 and time.monotonic() < deadline:
            time.sleep(0.001)
        words[worker._HELPER_CPU] = cpu
        time.sleep(0.02)
        if words[worker._SLEEPING] == 1 and words[worker._HELPER_CPU] == cpu:
            return
    raise AssertionError("the helper did not settle asleep within 5 s")


two_cpus = pytest.mark.skipif(not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2,
                              reason="needs two CPUs to move the helper between")


@pytest.fixture
def caller_on_one_cpu(pose, one_thread_frames):
    """A running helper that may use every CPU of the process, and this thread on the first of them: yields
    (frame, the helper's thread id, the CPUs, this thread's CPU); ``frame()`` checks a split frame bitwise."""
    morph = split_morph(pose, 2)

    def frame():
        np.testing.assert_array_equal(morph(0.37), one_thread_frames[0.37])

    frame()  # the helper runs
    helper = next(t for t in threading.enumerate() if t.name == "warpmorph-helper").native_id
    allowed = os.sched_getaffinity(0)
    here = min(allowed)
    try:
        os.sched_setaffinity(helper, allowed)  # wherever earlier frames moved it
        os.sched_setaffinity(0, {here})  # this thread only (Linux: pid 0 is the calling thread)
        yield frame, helper, allowed, here
    finally:
        os.sched_setaffinity(0, allowed)
        os.sched_setaffinity(helper, allowed)


@two_cpus
def test_a_caller_moves_the_helper_off_its_own_cpu(caller_on_one_cpu):
    frame, helper, allowed, here = caller_on_one_cpu
    _seen_on(here)
    before = worker.moves()
    frame()
    assert worker.moves() == before + 1
    assert os.sched_getaffinity(helper) == allowed - {here}


@two_cpus
def test_a_move_keeps_the_helper_on_the_cpus_others_left_it(caller_on_one_cpu):
    frame, helper, allowed, here = caller_on_one_cpu
    os.sched_setaffinity(helper, {here})  # as `taskset -a -p` would: the helper may use no other CPU now
    _seen_on(here)
    before = worker.moves()
    frame()
    assert worker.moves() == before and os.sched_getaffinity(helper) == {here}
    os.sched_setaffinity(helper, allowed)  # given all back: moved again
    _seen_on(here)
    frame()
    assert worker.moves() == before + 1 and os.sched_getaffinity(helper) == allowed - {here}


def test_yielding_spin_follows_how_far_apart_frames_start():
    # frames 16 ms apart (a 60 fps caller) turn the helper's yielding spin off, back-to-back frames on again
    saved = worker._gap_score, worker._last_frame, worker.yield_spin()
    try:
        now = 1000.0
        for _ in range(7):  # from any score down to its floor, -3
            now += 0.016
            worker.note_frame(now)
        assert worker.yield_spin() == 0
        for _ in range(2):  # two quick frames are not yet enough
            now += 0.0004
            worker.note_frame(now)
        assert worker.yield_spin() == 0
        now += 0.0004
        worker.note_frame(now)
        assert worker.yield_spin() == worker.YIELD_SPIN
    finally:
        worker._gap_score, worker._last_frame = saved[0], saved[1]
        worker._control.view(np.int32)[worker._YIELD_SPIN] = saved[2]
