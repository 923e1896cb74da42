"""The CPU's native frame loops (the ``cpu_*`` kernels of kernels/frame.py)
against the per-thread Warp kernels that CUDA runs, and against independent
expectations: numpy's Rodrigues rotation, and whole frames of the numpy
reference ReferenceARAP. All on Warp's CPU backend."""

import numpy as np
import pytest
import warp as wp
from warpmorph.kernels import frame as frame_kernels

import warpmorph as wm
from warpmorph import shapes
from warpmorph.frame import stages as frame_stages
from warpmorph.frame.gather import face_split
from warpmorph.reference import ReferenceARAP
from warpmorph.solve import worker
from warpmorph.solve.subtrees import pthread_addresses

IN_RANGE = [[0.37], [0.0, 0.2, 0.5, 0.9, 1.0]]
OUT_OF_RANGE = [[-0.4], [1.6], [0.3, 1.4, -0.2]]


@pytest.fixture(scope="module")
def bent_bar():
    src, faces = shapes.bar(10, 2, 2)  # 90 vertices, 176 faces
    tgt = shapes.bend(shapes.twist(src, 0.8), 1.5)
    return src, tgt, faces


@pytest.fixture(scope="module", params=["reduced", "full"])
def morph(request, bent_bar):
    src, tgt, faces = bent_bar
    # the anchor (vertex 7) is a fixed unknown: its slots have no solver row
    return wm.ARAPMorph(src, tgt, faces, anchor=7, system=request.param, device="cpu")


def relative_error(actual, expected):
    return float(np.abs(actual - expected).max() / np.abs(expected).max())


def per_thread_rhs(morph, times):
    """g(t) by the per-thread kernels face_rhs_kernel and gather_rhs_kernel (CUDA's)."""
    faces, plan = morph._faces, morph._plan
    k = len(times)
    contrib = wp.empty((faces.coef.shape[0] * faces.coef.shape[1], k), dtype=wp.vec3d, device="cpu")
    rhs = wp.empty((plan.anchor_rhs_source.shape[0], k), dtype=wp.vec3d, device="cpu")
    t = wp.array(np.asarray(times, dtype=np.float64), dtype=wp.float64, device="cpu")
    wp.launch(frame_kernels.face_rhs_kernel, dim=(faces.coef.shape[0], k),
              inputs=[t, faces.axis, faces.angle, faces.coef, faces.stretched_coef, faces.stretch_basis,
                      faces.stretch_values, faces.linear_blend], outputs=[contrib], device="cpu")
    wp.launch(frame_kernels.gather_rhs_kernel, dim=(rhs.shape[0], k),
              inputs=[t, contrib, plan.slot_offsets, plan.slots, plan.anchor_rhs_source, plan.anchor_rhs_target],
              outputs=[rhs], device="cpu")
    return rhs.numpy()


def cpu_stage_rhs(morph, times, second_times=None):
    """g(t) by the stages ARAPMorph runs on the CPU (native loops); with
    ``second_times``, a second set of frames made on a second thread too."""
    def buffers_for(ts):
        buffers = frame_stages.FrameBuffers(len(ts), morph.faces.shape[0], morph._rows, morph._n_free,
                                            morph.n_vertices, morph.device)
        buffers.times_host.numpy()[:] = ts
        return buffers
    buffers = buffers_for(times)
    second = None if second_times is None else buffers_for(second_times)
    frame_stages.face_rhs(morph._faces, morph._plan, buffers, morph.device, second=second)
    frame_stages.gather(morph._plan, buffers, morph.device)
    return buffers if second is None else (buffers, second)


@pytest.mark.parametrize("times", IN_RANGE + OUT_OF_RANGE)
def test_native_rhs_matches_the_per_thread_kernels(morph, times):
    buffers = cpu_stage_rhs(morph, times)
    in_range = all(0.0 <= t <= 1.0 for t in times)
    # in [0, 1] the shares are summed as they are made: no share buffer at all
    assert (buffers.contrib is None) == in_range
    assert relative_error(buffers.rhs.numpy(), per_thread_rhs(morph, times)) <= 1e-14


def sliver_strip(height):
    """Two grids of unit squares joined by a row of faces ``height`` thin (frames
    of condition number about 1 / height), bent and twisted."""
    xs, ys = np.arange(8.0), [-2.0, -1.0, 0.0, height, 1.0 + height, 2.0 + height]
    src = np.array([[x + (0.3 if y == height else 0.0), y, 0.05 * np.sin(x + y)] for y in ys for x in xs])
    quads = [(r * 8 + i, r * 8 + i + 1, (r + 1) * 8 + i, (r + 1) * 8 + i + 1) for r in range(5) for i in range(7)]
    faces = np.array([f for a, b, c, d in quads for f in ((a, b, d), (a, d, c))])
    return src, shapes.bend(shapes.twist(src, 0.7), 0.8), faces


@pytest.mark.parametrize("robust", [True, False])
@pytest.mark.parametrize("system", ["reduced", "full"])
def test_a_faces_rows_sum_to_zero_so_its_first_share_is_minus_the_others(robust, system):
    """The native loop reads a face's rows 1.. and makes row 0's share as minus
    their sum: right only while every face's rows (seed and edge-measured terms,
    slivers, the extra vertex eliminated or not) sum to zero to round-off."""
    morph = wm.ARAPMorph(*sliver_strip(1e-6), device="cpu", robust=robust, system=system)
    assert robust == bool((morph.face_weight < 1.0).any())  # robust: the slivers partly on their edges
    for rows in (morph._faces.coef.numpy(), morph._faces.stretched_coef.numpy()):
        largest = np.abs(rows).max(axis=(1, 2))
        assert (np.abs(rows.sum(axis=1)).max(axis=1) <= 4e-15 * largest).all()
    times = IN_RANGE[1]
    assert relative_error(cpu_stage_rhs(morph, times).rhs.numpy(), per_thread_rhs(morph, times)) <= 1e-14


@pytest.mark.parametrize("times", IN_RANGE)
def test_a_second_set_of_frames_on_a_second_thread(morph, times):
    """face_rhs with a second set: each set's g is the one it gets alone, bitwise."""
    second_times = [0.9, 0.05, 0.5][:max(1, len(times) - 1)]
    first, second = cpu_stage_rhs(morph, times, second_times)
    np.testing.assert_array_equal(first.rhs.numpy(), cpu_stage_rhs(morph, times).rhs.numpy())
    np.testing.assert_array_equal(second.rhs.numpy(), cpu_stage_rhs(morph, second_times).rhs.numpy())
    assert relative_error(second.rhs.numpy(), per_thread_rhs(morph, second_times)) <= 1e-14


@pytest.mark.parametrize("t", [0.37, 1.0])
def test_one_frame_split_over_two_threads_sums_each_row_in_the_one_thread_order(morph, t, monkeypatch):
    """The faces of one frame on two threads, the second's shares of rows the
    first also adds to deferred to after the join: g bitwise the one-thread g."""
    monkeypatch.setattr(frame_stages, "cpu_threads", lambda: 1)
    alone = cpu_stage_rhs(morph, [t]).rhs.numpy()
    monkeypatch.setattr(frame_stages, "FACE_SPLIT_FACES", 0)
    monkeypatch.setattr(frame_stages, "cpu_threads", lambda: 2)
    plan = morph._plan
    assert 0 < plan.split_face < morph.faces.shape[0] and plan.defer_row.shape[0] > 0
    buffers = cpu_stage_rhs(morph, [t])
    assert buffers.deferred is not None  # it was split
    np.testing.assert_array_equal(buffers.rhs.numpy(), alone)
    assert relative_error(buffers.rhs.numpy(), per_thread_rhs(morph, [t])) <= 1e-14


def test_the_split_defers_exactly_the_shares_of_rows_both_halves_add_to():
    """face_split against a direct count: the second half's share is deferred
    if and only if some share of the first half has its row."""
    rng = np.random.default_rng(2)
    slot_row = rng.integers(-1, 40, size=3 * 51)
    split, defer_slot, defer_row = face_split(slot_row, 3)
    assert split == 25
    first = set(slot_row[:3 * split][slot_row[:3 * split] >= 0].tolist())
    later = slot_row[3 * split:]
    expected = [q for q, row in enumerate(later) if row >= 0 and row in first]
    assert np.flatnonzero(defer_slot >= 0).tolist() == expected
    assert defer_slot[expected].tolist() == list(range(len(expected)))
    assert defer_row.tolist() == later[expected].tolist()


@pytest.mark.parametrize("times", IN_RANGE + OUT_OF_RANGE)
def test_native_scatter_matches_the_per_thread_kernel(morph, times):
    def per_thread(buffers, k):
        args = [buffers.times, buffers.rhs, plan.solution_row, morph._source_dev, morph._target_dev,
                wp.float64(morph._scale), wp.vec3d(*morph._offset)]
        expected = wp.empty((k, n), dtype=wp.vec3d, device="cpu")
        wp.launch(frame_kernels.scatter_solution_kernel, dim=(n, k), inputs=args, outputs=[expected], device="cpu")
        return expected.numpy()

    buffers = cpu_stage_rhs(morph, times)
    plan, k, n = morph._plan, len(times), morph.n_vertices
    actual = wp.empty((k, n), dtype=wp.vec3d, device="cpu")
    frame_stages.scatter(plan, buffers, morph._source_dev, morph._target_dev, morph._scale, morph._offset,
                         actual, morph.device)
    np.testing.assert_array_equal(actual.numpy(), per_thread(buffers, k))
    # a second set of frames on a second thread, into its own output
    second = cpu_stage_rhs(morph, [0.6, 0.2])
    actual, actual_b = wp.empty((k, n), dtype=wp.vec3d, device="cpu"), wp.empty((2, n), dtype=wp.vec3d, device="cpu")
    frame_stages.scatter(plan, buffers, morph._source_dev, morph._target_dev, morph._scale, morph._offset,
                         actual, morph.device, second=second, points_b=actual_b)
    np.testing.assert_array_equal(actual.numpy(), per_thread(buffers, k))
    np.testing.assert_array_equal(actual_b.numpy(), per_thread(second, 2))


def rodrigues(axis, angle):
    """(f, 3, 3) rotations by numpy, independent of the kernels."""
    x, y, z = axis.T
    s, c = np.sin(angle), np.cos(angle)
    C = 1.0 - c
    return np.stack([
        np.stack([c + x * x * C, x * y * C - z * s, x * z * C + y * s], -1),
        np.stack([y * x * C + z * s, c + y * y * C, y * z * C - x * s], -1),
        np.stack([z * x * C - y * s, z * y * C + x * s, c + z * z * C], -1),
    ], 1)


@pytest.mark.parametrize("threads, helper_thread", [(1, False), (2, False), (2, True)])
def test_native_face_loop_rotates_like_numpy_at_any_angle(threads, helper_thread):
    """Each share a row of its own, no anchors: rhs is R(t angle) ((1-t) c + t S c)
    itself, checked for angles over many turns, both signs, quadrant
    boundaries and angles large enough to go to libm."""
    rng = np.random.default_rng(3)
    quarter = np.pi / 2 * np.arange(-12, 13)
    angle = np.concatenate([rng.uniform(-60.0, 60.0, 300), quarter, np.nextafter(quarter, 0.0),
                            [1e-300, 0.0, 3e6, -7e7, 1e12]])
    f, rows = angle.size, 3
    axis = rng.standard_normal((f, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    coef = rng.standard_normal((f, rows, 3))
    stretched = rng.standard_normal((f, rows, 3))
    for c in (coef, stretched):  # a face's rows sum to zero; the kernel reads all but the first
        c[:, 0] = -c[:, 1:].sum(axis=1)
    create, join = pthread_addresses() if threads == 2 else (0, 0)  # two: the second set on a second thread
    helper = worker.address() if helper_thread else 0
    no_rows = wp.zeros(0, dtype=wp.int32, device="cpu")  # no anchor pulls on any row
    no_pull = wp.zeros(0, dtype=wp.vec3d, device="cpu")
    for times, times_b in (([1.0], [0.5]), ([0.0, 0.25, 0.8, 1.0], [0.1, 0.3, 0.5]), ([0.1, 0.3, 0.5], [0.9])):
        sets = [(times, wp.empty((f * rows, len(times)), dtype=wp.vec3d, device="cpu")),
                (times_b, wp.full((f * rows, len(times_b)), wp.vec3d(7.0, 7.0, 7.0), dtype=wp.vec3d, device="cpu"))]
        wp.launch(frame_kernels.cpu_rhs_in_range_kernel, dim=1,
                  inputs=[wp.array(np.asarray(times), dtype=wp.float64, device="cpu"),
                          wp.array(axis, dtype=wp.vec3d, device="cpu"), wp.array(angle, dtype=wp.float64, device="cpu"),
                          wp.array(coef[:, 1:].copy(), dtype=wp.vec3d, device="cpu"),
                          wp.array(stretched[:, 1:].copy(), dtype=wp.vec3d, device="cpu"),
                          wp.array(np.arange(f * rows, dtype=np.int32), dtype=wp.int32, device="cpu"),
                          no_rows, no_pull, no_pull, threads, wp.uint64(create), wp.uint64(join), wp.uint64(helper),
                          wp.array(np.asarray(times_b), dtype=wp.float64, device="cpu"), 0, no_rows, no_rows],
                  outputs=[sets[0][1], sets[1][1], no_pull], device="cpu")
        if threads == 1:  # the second set is not touched
            assert (sets[1][1].numpy() == 7.0).all()
            sets = sets[:1]
        for ts, rhs in sets:
            got = rhs.numpy().reshape(f, rows, len(ts), 3)
            for i, t in enumerate(ts):
                expected = np.einsum("fab,frb->fra", rodrigues(axis, t * angle), (1 - t) * coef + t * stretched)
                assert relative_error(got[:, :, i], expected) <= 1e-14


def test_a_slot_of_a_fixed_unknown_is_skipped():
    """slot_row -1: the share goes nowhere (the anchors' shares are not in g)."""
    times = wp.array([0.5], dtype=wp.float64, device="cpu")
    axis = wp.array([[0.0, 0.0, 1.0]], dtype=wp.vec3d, device="cpu")
    angle = wp.array([0.3], dtype=wp.float64, device="cpu")
    coef = wp.array(np.ones((1, 2, 3)), dtype=wp.vec3d, device="cpu")  # rows 1, 2; row 0 is -(1 + 1)
    rows = wp.array([1, -1, 0], dtype=wp.int32, device="cpu")
    pulled = wp.array([1], dtype=wp.int32, device="cpu")  # the anchors pull on row 1 only
    source = wp.array([[1.0, 2.0, 3.0]], dtype=wp.vec3d, device="cpu")
    target = wp.array([[-2.0, 0.5, 4.0]], dtype=wp.vec3d, device="cpu")
    rhs = wp.empty((2, 1), dtype=wp.vec3d, device="cpu")
    wp.launch(frame_kernels.cpu_rhs_in_range_kernel, dim=1,
              inputs=[times, axis, angle, coef, coef, rows, pulled, source, target, 1, wp.uint64(0), wp.uint64(0),
                      wp.uint64(0), times, 0, rows, rows],
              outputs=[rhs, rhs, source], device="cpu")
    share = rodrigues(np.array([[0.0, 0.0, 1.0]]), np.array([0.15]))[0] @ np.ones(3)
    pull = 0.5 * np.array([1.0, 2.0, 3.0]) + 0.5 * np.array([-2.0, 0.5, 4.0])
    np.testing.assert_allclose(rhs.numpy()[:, 0], [share, -2.0 * share - pull], rtol=1e-15)


@pytest.mark.parametrize("system", ["reduced", "full"])
def test_frames_match_the_reference(bent_bar, system, monkeypatch):
    monkeypatch.setattr(frame_stages, "FACE_PARALLEL_WORK", 0)  # a batch's face loop on two threads
    monkeypatch.setattr(frame_stages, "cpu_threads", lambda: 2)
    src, tgt, faces = bent_bar
    m = wm.ARAPMorph(src, tgt, faces, anchor=7, system=system, device="cpu", consistent_rotations=False)
    ref = ReferenceARAP(src, tgt, faces, anchor=7, system=system)
    scale = float(np.ptp(np.vstack([src, tgt]), axis=0).max())
    times = [0.0, 0.3, 0.7, 1.0, 1.3, -0.2]
    for t, frame in zip(times, m.batch(times)):
        np.testing.assert_allclose(frame, ref(t), rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(m(t), ref(t), rtol=0, atol=1e-9 * scale)
