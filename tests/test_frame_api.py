"""The frame API of ARAPMorph: ``out=``, ``frame_on_device``, ``time_stages``,
the per-face rotations in the caller's face order, pickling and copying,
and a morph reused after an error."""

import copy
import pickle

import numpy as np
import pytest
import warp as wp
from scipy.spatial.transform import Rotation

from warpmorph import ARAPMorph, KeyframeMorph, shapes
from warpmorph.reference import ReferenceARAP, polar

TIMES = [-0.4, 0.0, 0.3, 0.71, 1.0, 1.5]


@pytest.fixture(scope="module")
def sphere():
    vertices, faces = shapes.icosphere(2)
    return vertices, shapes.twisted_sphere(vertices), faces


@pytest.fixture(scope="module")
def morph(sphere):
    return ARAPMorph(*sphere, device="cpu")


# -- out= -------------------------------------------------------------------


def test_call_writes_into_out(morph):
    for t in TIMES:
        expected = morph(t)
        out = np.full((morph.n_vertices, 3), np.nan)
        assert morph(t, out=out) is out
        assert np.array_equal(out, expected)


def test_batch_writes_into_out_across_chunks(morph):
    times = np.linspace(-0.5, 1.5, morph.BATCH_CHUNK + 5)  # more than one chunk
    expected = morph.batch(times)
    assert expected.shape == (times.size, morph.n_vertices, 3)
    out = np.full(expected.shape, np.nan)
    assert morph.batch(times, out=out) is out
    assert np.array_equal(out, expected)
    for t, frame in zip(times, out):
        np.testing.assert_allclose(frame, morph(t), rtol=0, atol=1e-12)


@pytest.mark.parametrize("inside", [True, False])
def test_batches_of_every_size_share_one_chunk_of_buffers(sphere, inside):
    morph = ARAPMorph(*sphere, device="cpu")
    chunk = morph._buffers(morph.BATCH_CHUNK)  # made at set-up on the CPU
    low, high = (0.0, 1.0) if inside else (-0.5, 1.5)
    for count in (2, 3, morph.BATCH_CHUNK - 1, morph.BATCH_CHUNK, 2 * morph.BATCH_CHUNK + 3):
        times = np.linspace(low, high, count)
        frames = morph.batch(times)
        for t, frame in zip(times, frames):
            np.testing.assert_allclose(frame, morph(t), rtol=0, atol=1e-12)
    assert morph._buffers(morph.BATCH_CHUNK) is chunk
    assert morph._buffers(3).rhs.ptr == chunk.rhs.ptr  # a smaller batch reuses the chunk's memory


@pytest.mark.parametrize("threads", [1, 2])
def test_a_batch_in_two_sets_of_frames_gives_each_frame_bitwise(sphere, threads, monkeypatch):
    """On two CPU threads a batch in [0, 1] runs as two sets of frames, each
    through every stage on a thread of its own: every frame is the single
    frame's, bitwise, for any count (odd, one chunk, several)."""
    from warpmorph.frame import stages

    monkeypatch.setattr(stages, "FACE_PARALLEL_WORK", 0)  # two sets however small the mesh
    monkeypatch.setattr(stages, "cpu_threads", lambda: threads)
    morph = ARAPMorph(*sphere, device="cpu")
    for count in (2, 3, 2 * morph.BATCH_CHUNK, 2 * morph.BATCH_CHUNK + 5):
        times = np.linspace(0.0, 1.0, count)
        assert stages.pair_pays(morph.faces.shape[0], times, morph._threads, morph.BATCH_CHUNK) == (threads == 2)
        frames = morph.batch(times, interpolate=False)
        for t, frame in zip(times, frames):
            np.testing.assert_array_equal(frame, morph(t))


def test_batch_in_chunks_bounded_by_bytes(sphere, monkeypatch):
    morph = ARAPMorph(*sphere, device="cpu")
    times = np.linspace(-0.2, 1.2, 7)
    expected = morph.batch(times)
    monkeypatch.setattr(morph, "BATCH_CHUNK_BYTES", 1)  # one frame per chunk
    assert morph._chunk_size(times) == 1  # times outside [0, 1]: the shares buffer counts
    assert morph._chunk_size(np.array([0.0, 0.5])) == morph.BATCH_CHUNK  # none needed on the CPU
    out = np.empty_like(expected)
    assert morph.batch(times, out=out) is out
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-12)
    for t, frame in zip(times, out):
        assert np.array_equal(frame, morph(t))


def test_batch_of_no_times_with_out(morph):
    out = np.empty((0, morph.n_vertices, 3))
    assert morph.batch([], out=out) is out


def bad_outs(shape):
    full = np.empty(shape)
    read_only = np.empty(shape)
    read_only.flags.writeable = False
    wider = np.empty(shape[:-1] + (6,))
    return [
        pytest.param(np.empty(shape[:-1] + (4,)), "shape", id="shape"),
        pytest.param(np.empty((shape[0] + 1,) + shape[1:]), "shape", id="rows"),
        pytest.param(full.reshape(-1), "shape", id="flat"),
        pytest.param(np.empty(shape, dtype=np.float32), "float32", id="float32"),
        pytest.param(np.empty(shape, dtype=np.int64), "int64", id="int64"),
        pytest.param(wider[..., ::2], "contiguous", id="strided"),
        pytest.param(np.asfortranarray(full), "contiguous", id="fortran") if len(shape) > 1 else None,
        pytest.param(read_only, "read-only", id="read-only"),
        pytest.param(full.tolist(), "list", id="list"),
        pytest.param(wp.empty(shape[0], dtype=wp.vec3d, device="cpu"), "array", id="warp-array"),
    ]


@pytest.mark.parametrize("bad, what", [p for p in bad_outs((162, 3)) if p is not None])
def test_call_rejects_bad_out(morph, bad, what):
    assert morph.n_vertices == 162
    with pytest.raises(ValueError, match="out") as info:
        morph(0.5, out=bad)
    assert what in str(info.value)


@pytest.mark.parametrize("bad, what", [p for p in bad_outs((3, 162, 3)) if p is not None])
def test_batch_rejects_bad_out(morph, bad, what):
    with pytest.raises(ValueError, match="out") as info:
        morph.batch([0.1, 0.2, 0.3], out=bad)
    assert what in str(info.value)


def test_out_is_untouched_when_t_is_bad(morph):
    out = np.full((morph.n_vertices, 3), 7.0)
    with pytest.raises(ValueError):
        morph(float("nan"), out=out)
    assert (out == 7.0).all()


def test_keyframe_morph_accepts_out(sphere):
    source, target, faces = sphere
    keys = KeyframeMorph([source, target, source], faces, device="cpu")
    out = np.empty((keys.n_vertices, 3))
    assert keys(0.5, out=out) is out
    assert np.array_equal(out, keys(0.5))


# -- frame_on_device -------------------------------------------------------------


def test_frame_on_device_equals_the_frame(morph):
    for t in TIMES:
        frame = morph.frame_on_device(t)
        assert isinstance(frame, wp.array) and frame.dtype == wp.vec3d and frame.shape == (morph.n_vertices,)
        assert np.array_equal(frame.numpy(), morph(t))


def test_frame_on_device_into_out(morph):
    out = wp.zeros(morph.n_vertices, dtype=wp.vec3d, device="cpu")
    assert morph.frame_on_device(0.6, out=out) is out
    assert np.array_equal(out.numpy(), morph(0.6))


@pytest.mark.parametrize("make", [
    lambda n: wp.empty(n + 1, dtype=wp.vec3d, device="cpu"),
    lambda n: wp.empty(n, dtype=wp.float64, device="cpu"),
    lambda n: wp.empty((n, 3), dtype=wp.float64, device="cpu"),
    lambda n: wp.empty(n, dtype=wp.vec3f, device="cpu"),
], ids=["rows", "float64", "n-by-3", "vec3f"])
def test_frame_on_device_rejects_bad_out(morph, make):
    with pytest.raises(ValueError, match="out"):
        morph.frame_on_device(0.5, out=make(morph.n_vertices))


@pytest.mark.parametrize("make", [lambda n: np.empty((n, 3)), lambda n: [[0.0] * 3] * n], ids=["numpy", "list"])
def test_frame_on_device_rejects_non_warp_out(morph, make):
    with pytest.raises(ValueError, match="out"):
        morph.frame_on_device(0.5, out=make(morph.n_vertices))


def test_frame_on_device_strided_out_is_refused_or_right(morph):
    n = morph.n_vertices
    whole = wp.zeros(2 * n, dtype=wp.vec3d, device="cpu")
    view = whole[::2]
    try:
        morph.frame_on_device(0.5, out=view)
    except ValueError:
        return
    assert np.array_equal(view.numpy(), morph(0.5))
    assert (whole.numpy()[1::2] == 0.0).all()


# -- time_stages -----------------------------------------------------------------


def test_time_stages_keys_and_values(morph):
    expected = morph(0.37)
    stages = morph.time_stages(t=0.37, repeats=3)
    assert set(stages) == {"face_rhs", "gather", "solve", "scatter", "whole"}
    assert all(isinstance(v, float) and 0.0 < v < 1.0 for v in stages.values()), stages
    # timing leaves the morph as it was
    assert np.array_equal(morph(0.37), expected)
    assert np.array_equal(morph.batch([0.37])[0], expected)


def _solve_threads_seen(morph, monkeypatch):
    """The ``threads`` each later solve of ``morph`` is called with (None: not given), in a list."""
    seen = []
    solve = morph.solver.solve
    monkeypatch.setattr(morph.solver, "solve", lambda rhs, **options: (seen.append(options.get("threads")),
                                                                         solve(rhs, **options)))
    return seen


@pytest.mark.parametrize("faster", [1, 2])
def test_time_stages_times_the_stages_on_the_threads_of_the_whole_frame(sphere, faster, monkeypatch):
    from warpmorph.frame import stages as frame_stages

    monkeypatch.setattr(frame_stages, "cpu_threads", lambda: 2)
    morph = ARAPMorph(*sphere, device="cpu")
    buffers = morph._buffers(1)
    buffers.frame_choice.seconds = {faster: 1e-6, 3 - faster: 1.0}  # whole frames measured faster on `faster`
    seen = _solve_threads_seen(morph, monkeypatch)
    morph.time_stages(t=0.37, repeats=2)
    assert seen and all(t == faster for t in seen)


@pytest.mark.parametrize("fixed", [1, 2])
def test_time_stages_times_the_stages_on_the_threads_a_fixed_choice_gives(sphere, fixed, monkeypatch):
    from warpmorph.frame import stages as frame_stages

    monkeypatch.setattr(frame_stages, "cpu_threads", lambda: 2)
    morph = ARAPMorph(*sphere, device="cpu")
    choice = morph._buffers(1).frame_choice
    choice.seconds = {3 - fixed: 1e-6, fixed: 1.0}  # measured faster on the other side, but fixed
    choice.fixed = fixed
    seen = _solve_threads_seen(morph, monkeypatch)
    morph.time_stages(t=0.37, repeats=2)
    assert seen and all(t == fixed for t in seen)
    seen.clear()
    morph.time_stages(t=1.5, repeats=2)  # outside [0, 1] a frame's solve chooses its own threads
    assert seen and all(t is None for t in seen)


@pytest.mark.parametrize("consistent", [True, False])
def test_setup_times_keys(sphere, consistent):
    morph = ARAPMorph(*sphere, device="cpu", consistent_rotations=consistent)
    expected = {"fits", "polar", "robust", "build_H", "factorize", "check_ends"}
    if consistent:
        expected |= {"rotation_branches"}
    assert expected <= set(morph.setup_times) <= expected | {"branch_check"}
    assert all(isinstance(v, float) and v >= 0.0 for v in morph.setup_times.values())


# -- rotations and transforms in the caller's face order --------------------------


@pytest.fixture(scope="module")
def plain_pair(sphere):
    source, target, faces = sphere
    # shuffle the faces so that the caller's order differs from the solver's
    faces = faces[np.random.default_rng(4).permutation(faces.shape[0])]
    return (ARAPMorph(source, target, faces, device="cpu", consistent_rotations=False),
            ReferenceARAP(source, target, faces))


def test_rotation_axes_and_angles_match_the_reference_polar(plain_pair):
    morph, reference = plain_pair
    axes, angles = morph.rotation_axes, morph.rotation_angles
    f = morph.faces.shape[0]
    assert axes.shape == (f, 3) and angles.shape == (f,)
    np.testing.assert_allclose(np.linalg.norm(axes, axis=1), 1.0, atol=1e-12)
    assert (angles >= 0).all() and (angles <= np.pi + 1e-12).all()  # short arcs
    rotations = Rotation.from_rotvec(axes * angles[:, None]).as_matrix()
    expected = Rotation.from_rotvec(reference.rotvec).as_matrix()
    np.testing.assert_allclose(rotations, expected, rtol=0, atol=1e-9)
    # the angle itself, whatever the sign of the axis
    np.testing.assert_allclose(angles, np.linalg.norm(reference.rotvec, axis=1), rtol=0, atol=1e-9)


def test_rotations_against_an_independent_polar_decomposition(sphere):
    # a one-face-per-row check that needs nothing of the reference class:
    # the polar factor of each face's affine fit, from numpy's SVD
    source, target, faces = sphere
    from warpmorph.reference import frames

    morph = ARAPMorph(source, target, faces, device="cpu", consistent_rotations=False)
    affine = frames(target, faces) @ np.linalg.inv(frames(source, faces))
    rotation, _ = polar(affine)
    built = Rotation.from_rotvec(morph.rotation_axes * morph.rotation_angles[:, None]).as_matrix()
    np.testing.assert_allclose(built, rotation, rtol=0, atol=1e-9)


@pytest.mark.parametrize("t", [-0.5, 0.0, 0.35, 1.0, 1.7])
def test_transforms_in_the_callers_face_order(plain_pair, t):
    morph, reference = plain_pair
    np.testing.assert_allclose(morph.transforms(t), reference.transforms(t), rtol=0, atol=1e-9)


# -- pickling and copying ------------------------------------------------------------


OPTION_SETS = [
    {},
    {"system": "full", "area_weighted": True, "consistent_rotations": False, "anchor": 17},
    {"solver": "levels", "anchor": 5},
]


@pytest.mark.parametrize("options", OPTION_SETS, ids=["default", "full-weighted-plain", "levels"])
@pytest.mark.parametrize("how", ["pickle", "deepcopy", "copy"])
def test_pickled_and_copied_morph_is_the_same(sphere, options, how):
    original = ARAPMorph(*sphere, device="cpu", **options)
    original(0.2)  # with buffers made
    clone = {"pickle": lambda m: pickle.loads(pickle.dumps(m)), "deepcopy": copy.deepcopy, "copy": copy.copy}[how](original)
    assert clone is not original
    for name in ("system", "area_weighted", "consistent_rotations", "anchor", "n_vertices", "n_components"):
        assert getattr(clone, name) == getattr(original, name), name
    assert clone.solver.name == original.solver.name
    assert np.array_equal(clone.anchors, original.anchors)
    assert np.array_equal(clone.faces, original.faces)
    times = np.array(TIMES)
    assert np.array_equal(clone.batch(times), original.batch(times))
    for t in TIMES:
        assert np.array_equal(clone(t), original(t))
    # the two do not share frame buffers
    a = original(0.1)
    clone(0.9)
    assert np.array_equal(original(0.1), a)


def test_pickle_keeps_options_that_change_frames(sphere):
    # a bare ARAPMorph differs from the weighted, full, plain, anchored one: the
    # check above would see options lost in the copy
    options = OPTION_SETS[1]
    plain = ARAPMorph(*sphere, device="cpu")
    special = pickle.loads(pickle.dumps(ARAPMorph(*sphere, device="cpu", **options)))
    assert not np.array_equal(plain(0.5), special(0.5))
    assert special.system == "full" and special.area_weighted and not special.consistent_rotations
    assert special.anchor == 17


# -- reuse after an error -------------------------------------------------------------


def test_morph_reused_after_errors(sphere):
    morph = ARAPMorph(*sphere, device="cpu")
    expected = {t: morph(t) for t in TIMES}
    batch_expected = morph.batch(TIMES)
    for bad_call in (
        lambda: morph(0.5, out=np.empty((3, 3))),
        lambda: morph.batch([0.1, 0.2], out=np.empty((2, 3, 3))),
        lambda: morph(float("nan")),
        lambda: morph.batch([0.1, float("inf"), 0.3]),
        lambda: morph("half"),
        lambda: morph.frame_on_device(0.5, out=wp.empty(2, dtype=wp.vec3d, device="cpu")),
    ):
        with pytest.raises(ValueError):
            bad_call()
        for t in TIMES:
            assert np.array_equal(morph(t), expected[t])
        assert np.array_equal(morph.batch(TIMES), batch_expected)


class Interrupted(Exception):
    pass


def test_morph_reused_after_a_solve_raised_mid_frame(sphere, monkeypatch):
    # an exception between the stages of a frame (e.g. KeyboardInterrupt inside
    # the solve) leaves half-written buffers: the next frames must not see them
    morph = ARAPMorph(*sphere, device="cpu")
    expected = morph.batch(TIMES)
    single = morph(0.3)
    solver = morph.solver
    real_solve = solver.solve
    calls = {"n": 0}

    def failing_solve(rhs, **options):  # options: a frame's threads
        calls["n"] += 1
        real_solve(rhs, **options)
        rhs.fill_(1e300)  # garbage in the buffers, then the interruption
        raise Interrupted

    monkeypatch.setattr(solver, "solve", failing_solve)
    with pytest.raises(Interrupted):
        morph(0.3)
    with pytest.raises(Interrupted):
        morph.batch(TIMES)
    monkeypatch.undo()
    assert calls["n"] == 2
    assert np.array_equal(morph(0.3), single)
    assert np.array_equal(morph.batch(TIMES), expected)
    reference = ReferenceARAP(*sphere, system="reduced")
    scale = np.ptp(np.vstack(sphere[:2]), axis=0).max()
    # frames still right, against the reference (consistent rotations agree with
    # the short arcs on this gentle twist)
    np.testing.assert_allclose(morph(0.3), reference(0.3), rtol=0, atol=1e-9 * scale)


def test_set_rotations_turns_faces_as_told(sphere):
    morph = ARAPMorph(*sphere, device="cpu", consistent_rotations=False)
    axes, angles = morph.rotation_axes, morph.rotation_angles
    before = morph(0.4)
    morph.set_rotations(axes, angles)  # the same rotations: the same frames, bitwise
    assert np.array_equal(morph(0.4), before)
    morph.set_rotations(axes, angles - 2 * np.pi * (angles > 0))  # every turned face the long way round
    np.testing.assert_allclose(morph.rotation_angles, angles - 2 * np.pi * (angles > 0), rtol=0, atol=0)
    assert np.abs(morph(0.4) - before).max() > 1e-3
    np.testing.assert_allclose(morph(1.0), sphere[1], rtol=0, atol=1e-9)  # the ends stay the inputs
    with pytest.raises(ValueError, match="need axes of shape"):
        morph.set_rotations(axes[:-1], angles)
    with pytest.raises(ValueError, match="finite"):
        morph.set_rotations(axes, np.full_like(angles, np.nan))
    turned = int(np.flatnonzero(angles != 0.0)[0])
    longer = axes.copy()
    longer[turned] *= 1.5
    with pytest.raises(ValueError, match=f"unit vectors: face {turned}'s has length 1.5"):
        morph.set_rotations(longer, angles)
