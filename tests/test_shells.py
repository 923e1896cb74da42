"""The shell-space refinement (``ARAPMorph(refine="shells")``): its kernels
against the independent numpy reference (``warpmorph.refine.reference``),
whose Jacobians are checked against finite differences; exact ends,
determinism, threads, pickling, bad options."""

import pathlib
import pickle
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
import scipy.sparse as sp
import warp as wp
from scipy.sparse.linalg import splu
from warpmorph.kernels import shells as kernels

from warpmorph import ARAPMorph, MeshError, shapes
from warpmorph.quality import edge_error_stats, edge_length_error, enclosed_volume
from warpmorph.refine import reference, shells
from warpmorph.refine.targets import ShellTargets, ShellVolume, dihedral_angles, hinges, shell_volume, wrap
from warpmorph.solve import worker

ITERATIONS = 3


@pytest.fixture(scope="module")
def sphere_pair():
    vertices, faces = shapes.icosphere(2)
    target = shapes.twist(vertices, 1.2) * np.array([1.3, 1.0, 0.8])
    return vertices, target, faces


@pytest.fixture(scope="module")
def morphs(sphere_pair):
    source, target, faces = sphere_pair
    plain = ARAPMorph(source, target, faces, device="cpu")
    refined = ARAPMorph(source, target, faces, device="cpu", refine="shells", refine_iterations=ITERATIONS)
    return plain, refined


def reference_frame(plain, refined, t, iterations=None, taken=None):
    """The numpy reference's refinement of ``plain``'s frame at ``t``, in the
    caller's coordinates, with the morph's H, free vertices and damping."""
    r = refined._refiner
    offset, scale = refined._offset, refined._scale
    source = (refined.source - offset) / scale
    target = (refined.target - offset) / scale
    targets = ShellTargets(source, target, refined.faces,
                           shells.term_weights(refined.face_weight, refined.folded_faces), r.edge_floor)
    free = np.flatnonzero(r._vertex_free.numpy() >= 0)
    H = sp.csr_matrix((r._h_values.numpy(), r._h_columns.numpy(), r._h_offsets.numpy()), shape=(free.size,) * 2)
    factor = splu(H.tocsc())
    start = (plain(t) - offset) / scale
    iterations = r.iterations if iterations is None else iterations
    x = reference.refine(start, targets, t, free, H, factor.solve, iterations, r.cg_iterations, r.damping,
                         r.bending_weight, taken, volume_weight=r.volume_weight if r.has_volume else 0.0,
                         jacobi=r.jacobi)
    return x * scale + offset, targets, (start, x)


def test_jacobian_matches_finite_differences():
    vertices, faces = shapes.icosphere(1)
    rng = np.random.default_rng(3)
    source = vertices + 0.05 * rng.standard_normal(vertices.shape)
    targets = ShellTargets(source, shapes.twist(source, 1.0), faces, rng.uniform(0.2, 1.0, faces.shape[0]))
    x = source + 0.03 * rng.standard_normal(source.shape)
    assert targets.volume is not None
    J = reference.jacobian(x, targets, 0.4, 0.7, 0.3).toarray()
    assert J.shape[0] == targets.edges.shape[0] + targets.hinge.shape[0] + 1  # the volume row last
    eps = 1e-6
    numeric = np.empty_like(J)
    for c in range(x.size):
        step = np.zeros(x.size)
        step[c] = eps
        plus = np.concatenate(reference.residuals(x + step.reshape(-1, 3), targets, 0.4, 0.7, 0.3))
        minus = np.concatenate(reference.residuals(x - step.reshape(-1, 3), targets, 0.4, 0.7, 0.3))
        numeric[:, c] = (plus - minus) / (2 * eps)
    assert np.abs(J - numeric).max() < 1e-7 * np.abs(numeric).max()


def test_reference_preconditioner_is_h_inverse_plus_the_dense_blocks():
    # the blocks from the dense Gauss-Newton matrix (no volume row), against reference.preconditioner's
    vertices, faces = shapes.icosphere(1)
    rng = np.random.default_rng(5)
    targets = ShellTargets(vertices, shapes.twist(vertices, 1.0), faces)
    x = vertices + 0.02 * rng.standard_normal(vertices.shape)
    J = reference.jacobian(x, targets, 0.3, 0.5)  # edges and hinges
    m, mu, jacobi = vertices.shape[0], 0.3, 1.5
    L = np.diag(rng.uniform(2.0, 3.0, m)) - 0.1  # some SPD matrix acting per coordinate
    A = (J.T @ J).toarray() + mu * np.kron(L, np.eye(3))
    blocks = np.stack([A[3 * i:3 * i + 3, 3 * i:3 * i + 3] for i in range(m)])
    scale = jacobi * np.trace(A) / (3.0 * np.trace(L))
    v = rng.standard_normal((m, 3))
    expected = np.linalg.solve(L, v) + scale * np.einsum("iab,ib->ia", np.linalg.inv(blocks), v)
    solve = reference.preconditioner(J, sp.csr_matrix(L), lambda b: np.linalg.solve(L, b), mu, jacobi)
    assert np.abs(solve(v) - expected).max() < 1e-12 * np.abs(expected).max()
    assert reference.preconditioner(J, sp.csr_matrix(L), np.negative, mu, 0.0) is np.negative


def test_capped_volume_is_the_quality_measure_and_its_gradient():
    vertices, faces = shapes.icosphere(2)
    rng = np.random.default_rng(5)
    x = vertices + 0.05 * rng.standard_normal(vertices.shape)
    open_faces = faces[7:]  # a hole, capped by a fan from its boundary's mean
    volume = ShellVolume(open_faces, x.shape[0])
    assert volume.loops == 1
    assert abs(volume.volume(x) - enclosed_volume(x, open_faces, cap_holes=True)) < 1e-12
    g = volume.gradient(x)
    eps = 1e-6
    for i in (0, int(open_faces[0, 0]), int(volume.loop_vertices[0]), 100):
        for c in range(3):
            d = np.zeros_like(x)
            d[i, c] = eps
            assert abs(g[i, c] - (volume.volume(x + d) - volume.volume(x - d)) / (2 * eps)) < 1e-8
    # a mesh that is a flat sheet has no volume term
    assert shell_volume(x * [1, 1, 0], x * [1, 1, 0], open_faces) is None


def test_volume_term_holds_the_blended_volume(sphere_pair):
    source, target, faces = sphere_pair
    t = 0.5
    blend = (1 - t) * enclosed_volume(source, faces) + t * enclosed_volume(target, faces)
    deviation = {}
    for weight in (0.0, 1.0):
        morph = ARAPMorph(source, target, faces, device="cpu", refine="shells", volume_weight=weight)
        assert morph._refiner.has_volume == (weight > 0)
        deviation[weight] = abs(enclosed_volume(morph(t), faces) - blend)
    assert deviation[1.0] < 0.2 * deviation[0.0]


def test_hinges_and_angles_of_a_known_mesh():
    # two triangles folded along x: flat, then the second turned by 90 degrees about the hinge
    points = np.array([[0.0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0]])
    faces = np.array([[0, 1, 2], [1, 0, 3]])
    hinge, hinge_faces = hinges(faces)
    assert hinge.tolist() == [[0, 1, 2, 3]] and hinge_faces.tolist() == [[0, 1]]
    assert dihedral_angles(points, hinge)[0] == 0.0
    folded = points.copy()
    folded[3] = [0.5, 0.0, 1.0]
    assert abs(abs(dihedral_angles(folded, hinge)[0]) - np.pi / 2) < 1e-15
    # a closed tetrahedron: six hinges; an open strip of two faces: one
    tetra = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    assert hinges(tetra)[0].shape == (6, 4)
    assert hinges(faces[:1])[0].shape == (0, 4)
    assert np.allclose(wrap(np.array([np.pi + 0.1, -np.pi - 0.1, 0.3])), [-np.pi + 0.1, np.pi - 0.1, 0.3])


def test_target_angle_is_the_branch_nearest_the_source():
    points = np.array([[0.0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0.0]])
    faces = np.array([[0, 1, 2], [1, 0, 3]])
    source, target = points.copy(), points.copy()
    source[3] = [0.5, np.cos(2.9), np.sin(2.9)]  # nearly folded shut, one way
    target[3] = [0.5, np.cos(-2.9), np.sin(-2.9)]  # and just past it
    targets = ShellTargets(source, target, faces)
    assert abs(targets.theta1[0] - targets.theta0[0]) < 0.6  # through the fold, not back round the flat side


@pytest.mark.parametrize("native", [True, False], ids=["native-loops", "per-thread-kernels"])
def test_kernels_match_numpy_reference(sphere_pair, native):
    source, target, faces = sphere_pair
    plain = ARAPMorph(source, target, faces, device="cpu")
    refined = ARAPMorph(source, target, faces, device="cpu", refine="shells", refine_iterations=ITERATIONS)
    refined._refiner.native = native
    for t in (0.3, 0.5):
        expected, targets, (start, x) = reference_frame(plain, refined, t)
        frame = refined(t)
        assert np.abs(frame - expected).max() < 1e-9 * np.abs(expected).max()
        # and the refinement did something: lower energy than the ARAP frame
        assert reference.energy(x, targets, t, refined._refiner.bending_weight) < 0.5 * reference.energy(
            start, targets, t, refined._refiner.bending_weight)


@pytest.mark.parametrize("native", [True, False], ids=["native-loops", "per-thread-kernels"])
def test_capped_volume_term_matches_numpy_reference(sphere_pair, native):
    # two holes (each capped by a fan from its apex, whose gradient the hole's vertices share)
    source, target, faces = sphere_pair
    open_faces = np.delete(faces, [0, 1, 2, 100, 101], axis=0)
    plain = ARAPMorph(source, target, open_faces, device="cpu")
    refined = ARAPMorph(source, target, open_faces, device="cpu", refine="shells", volume_weight=0.5)
    r = refined._refiner
    assert r.has_volume and r.n_loops == 2
    r.native = native
    expected = reference_frame(plain, refined, 0.4)[0]
    assert np.abs(refined(0.4) - expected).max() < 1e-9 * np.abs(expected).max()


@pytest.mark.parametrize("native", [True, False], ids=["native-loops", "per-thread-kernels"])
def test_dropped_steps_match_reference(sphere_pair, native):
    # a far too small first mu: the first steps overshoot and are dropped, then mu grows
    source, target, faces = sphere_pair
    # 0.2's solver pinned: the only step dropped is the last, at round-off level, so whether it is dropped
    # depends on the rounding of the solve and of the face loop (damping x 1e-9 took all six once the CPU face
    # loop made a face's first share from the others; x 1e-8 drops the last on both paths, 2026-12-15)
    plain = ARAPMorph(source, target, faces, device="cpu", solver="sequential")
    refined = ARAPMorph(source, target, faces, device="cpu", refine="shells", refine_iterations=6, solver="sequential")
    refined._refiner.native = native
    refined._refiner.damping *= 1e-8
    refined._refiner.cg_iterations = 8
    taken = []
    expected = reference_frame(plain, refined, 0.5, iterations=6, taken=taken)[0]
    assert False in taken and True in taken, taken
    assert np.abs(refined(0.5) - expected).max() < 1e-9 * np.abs(expected).max()


@pytest.mark.parametrize("native", [True, False], ids=["native-loops", "per-thread-kernels"])
def test_block_jacobi_part_and_schedule_match_reference(sphere_pair, native):
    # the preconditioner H alone and H plus the blocks, a schedule of (first, later) CG iterations: each as the
    # reference has it, and the blocks change the frame (so the comparison sees them)
    source, target, faces = sphere_pair
    plain = ARAPMorph(source, target, faces, device="cpu")
    refined = ARAPMorph(source, target, faces, device="cpu", refine="shells", refine_iterations=3)
    r = refined._refiner
    r.native, r.cg_iterations = native, (4, 2)
    frames = {}
    for jacobi in (0.0, 2.0):
        r.jacobi = jacobi
        frames[jacobi] = refined(0.6)
        expected = reference_frame(plain, refined, 0.6)[0]
        assert np.abs(frames[jacobi] - expected).max() < 1e-9 * np.abs(expected).max()
    assert np.abs(frames[0.0] - frames[2.0]).max() > 1e-6


@pytest.mark.parametrize("lanes", [1, 256], ids=["one-lane", "blocks-of-256"])
def test_rows_of_many_entries_summed_by_a_block_match_reference(sphere_pair, lanes):
    # the per-thread kernels' rows past ShellRefiner.heavy (a fan's centre on CUDA) go to the kernels that sum a
    # row with a block of threads: with the thresholds mid-way, both kinds of rows, in a batch, with
    # a hole's apex in the volume term, against the reference. Warp's CPU backend runs a tiled launch with one
    # thread a block unless wp.config.enable_cpu_blocks: with it, REDUCE_THREADS lanes a block (cooperative
    # fibers), so the lanes' strides and the tile sums over many threads run as on CUDA.
    saved = wp.config.enable_cpu_blocks
    wp.config.enable_cpu_blocks = lanes > 1
    try:
        _heavy_rows_match_reference(sphere_pair, lanes)
    finally:
        wp.config.enable_cpu_blocks = saved


@wp.kernel
def _lanes_kernel(out: wp.array(dtype=wp.int32)):
    i, lane = wp.tid()
    total = wp.tile_sum(wp.tile(wp.int32(1)))[0]
    if lane == 0:
        out[i] = total


def _heavy_rows_match_reference(sphere_pair, lanes):
    lanes_seen = wp.zeros(1, dtype=wp.int32, device="cpu")
    wp.launch_tiled(_lanes_kernel, dim=(1,), outputs=[lanes_seen], block_dim=kernels.REDUCE_THREADS, device="cpu")
    assert lanes_seen.numpy()[0] == lanes
    source, target, faces = sphere_pair
    open_faces = np.delete(faces, [0, 1, 2, 100, 101], axis=0)
    plain = ARAPMorph(source, target, open_faces, device="cpu")
    refined = ARAPMorph(source, target, open_faces, device="cpu", refine="shells", volume_weight=0.5)
    r = refined._refiner
    r.native = False
    counts = np.diff(r._term_offsets.numpy()) + np.diff(r._h_offsets.numpy())
    corners = np.diff(r._corner_offsets.numpy())[r._free_vertex.numpy()]
    r.set_heavy((counts.min() + counts.max()) // 2, (corners.min() + corners.max()) // 2)
    assert 0 < r._heavy_rows.shape[0] < r.n_rows and 0 < r._heavy_volume_rows.shape[0] < r.n_rows
    times = np.array([0.3, 0.7])
    frames = refined.batch(times)
    for frame, t in zip(frames, times):
        expected = reference_frame(plain, refined, t)[0]
        assert np.abs(frame - expected).max() < 1e-9 * np.abs(expected).max()


def test_block_jacobi_part_in_a_batch_of_the_per_thread_kernels(sphere_pair):
    # the CUDA path's layout (several frames at once: blocks (m, k), a scale per frame) against the reference
    source, target, faces = sphere_pair
    plain = ARAPMorph(source, target, faces, device="cpu")
    refined = ARAPMorph(source, target, faces, device="cpu", refine="shells", refine_iterations=3)
    r = refined._refiner
    r.native, r.cg_iterations, r.jacobi = False, (4, 2), 2.0
    times = np.array([0.3, 0.6, 0.8])
    frames = refined.batch(times)
    for frame, t in zip(frames, times):
        expected = reference_frame(plain, refined, t)[0]
        assert np.abs(frame - expected).max() < 1e-9 * np.abs(expected).max()


def test_batch_matches_reference_and_single_frames(morphs):
    plain, refined = morphs
    times = np.array([0.2, 0.5, 0.9])
    frames = refined.batch(times)
    for frame, t in zip(frames, times):
        assert np.abs(frame - reference_frame(plain, refined, t)[0]).max() < 1e-9
        assert np.abs(frame - refined(t)).max() < 1e-12


def test_ends_are_the_poses_exactly(morphs, sphere_pair):
    source, target, _ = sphere_pair
    _, refined = morphs
    assert np.array_equal(refined(0.0), source) and np.array_equal(refined(1.0), target)
    frames = refined.batch([0.0, 0.5, 1.0])
    assert np.array_equal(frames[0], source) and np.array_equal(frames[2], target)


def test_outside_unit_range_is_the_arap_frame(morphs):
    plain, refined = morphs
    for t in (-0.5, 1.5):
        assert np.abs(refined(t) - plain(t)).max() < 1e-12


def test_anchor_stays_on_its_linear_path(morphs, sphere_pair):
    source, target, _ = sphere_pair
    _, refined = morphs
    t = 0.4
    assert np.abs(refined(t)[refined.anchor] - ((1 - t) * source[0] + t * target[0])).max() < 1e-12


def test_edges_come_closer_to_their_blended_lengths():
    vertices, faces = shapes.bar(12, 3, 3)
    target = shapes.bend(vertices, 0.9 * np.pi)
    plain = ARAPMorph(vertices, target, faces, device="cpu")
    refined = ARAPMorph(vertices, target, faces, device="cpu", refine="shells")
    for t in (0.25, 0.5):
        before = edge_error_stats(edge_length_error(plain(t), vertices, target, faces, t))
        after = edge_error_stats(edge_length_error(refined(t), vertices, target, faces, t))
        assert after.mean < 0.5 * before.mean and after.max < before.max


def test_energy_never_rises_with_more_iterations(morphs):
    plain, refined = morphs
    r = refined._refiner
    values = []
    for k in (1, 2, 3):
        _, targets, (_, x) = reference_frame(plain, refined, 0.6, iterations=k)
        values.append(reference.energy(x, targets, 0.6, r.bending_weight))
    assert values[0] >= values[1] >= values[2]


def test_frames_are_deterministic_and_thread_safe(morphs):
    _, refined = morphs
    times = np.linspace(0.05, 0.95, 8)
    serial = [refined(t) for t in times]
    with ThreadPoolExecutor(4) as pool:
        parallel = list(pool.map(refined, times))
    for a, b in zip(serial, parallel):
        assert np.array_equal(a, b)
    assert np.array_equal(refined(times[3]), serial[3])


@pytest.mark.parametrize("jacobi", [0.0, 1.0], ids=["H", "H-and-blocks"])
def test_two_threads_give_one_threads_frames_bitwise(morphs, jacobi):
    # the CPU loops on two threads (forced on this small mesh) sum in the order of one thread, with the second
    # half on the process's helper thread and on a thread made per phase
    plain, refined = morphs
    r = refined._refiner
    assert r.native
    saved = r.threads, r.parallel_terms, r.parallel_rows, r.parallel_direction_rows, r.jacobi
    try:
        r.jacobi = jacobi
        r.parallel_terms = r.parallel_rows = r.parallel_direction_rows = 0
        r.threads = 1
        one = refined.batch([0.3, 0.7])
        r.threads = 2
        jobs = sum(worker.served())
        two = refined.batch([0.3, 0.7])
        helped = sum(worker.served()) - jobs
        r.helper = False
        made = refined.batch([0.3, 0.7])
        expected = reference_frame(plain, refined, 0.7)[0]
    finally:
        r.threads, r.parallel_terms, r.parallel_rows, r.parallel_direction_rows, r.jacobi = saved
        r.helper = True
    assert not worker.supported() or helped > 0
    assert np.array_equal(one, two) and np.array_equal(one, made)
    assert np.abs(two[1] - expected).max() < 1e-9 * np.abs(expected).max()


def test_pickled_morph_refines_alike(morphs):
    _, refined = morphs
    copy = pickle.loads(pickle.dumps(refined))
    assert copy._refiner is not None and copy._refiner.iterations == ITERATIONS
    assert np.array_equal(copy(0.35), refined(0.35))


@pytest.mark.parametrize("options, message", [
    (dict(refine="bogus"), "refine must be one of"),
    (dict(refine="shells", refine_iterations=0), r"refine_iterations must be an integer in \[1, 100\]"),
    (dict(refine="shells", refine_iterations=2.5), "refine_iterations must be an integer in"),
    (dict(refine="shells", refine_iterations=101), "refine_iterations must be an integer in"),
    (dict(refine="shells", bending_weight=-1.0), r"bending_weight must be a finite number in \[0, 1e\+06\]"),
    (dict(refine="shells", bending_weight="a lot"), "bending_weight must be a number >= 0"),
    (dict(refine="shells", bending_weight="0.1"), "bending_weight must be a number >= 0"),
    (dict(refine="shells", system="full"), 'needs system="reduced"'),
    (dict(refine_iterations=3), 'need refine="shells"'),
    (dict(volume_weight=0.1), 'need refine="shells"'),
    (dict(refine="shells", volume_weight=float("nan")), "volume_weight must be a finite number in"),
    (dict(refine="shells", volume_weight=float("inf")), "volume_weight must be a finite number in"),
    (dict(refine="shells", volume_weight=-1.0), "volume_weight must be a finite number in"),
    (dict(refine="shells", volume_weight=1e200), "volume_weight must be a finite number in"),
    (dict(refine="shells", volume_weight=True), "volume_weight must be a number >= 0"),
])
def test_bad_options_say_which(options, message):
    vertices, faces = shapes.icosphere(0)
    with pytest.raises(ValueError, match=message):
        ARAPMorph(vertices, vertices * 1.1, faces, device="cpu", **options)


def test_mesh_errors_still_come_first():
    vertices, faces = shapes.icosphere(0)
    bad = vertices.copy()
    bad[2] = np.nan
    with pytest.raises(MeshError, match="vertex 2"):
        ARAPMorph(bad, vertices, faces, device="cpu", refine="shells")


@pytest.mark.slow
@pytest.mark.parametrize("arch", [80, 90])
def test_kernels_compile_for_cuda(tmp_path, arch):
    try:
        paths = wp.compile_aot_module(kernels, arch=arch, module_dir=str(tmp_path))
    except RuntimeError as exc:
        if "nvrtc" in str(exc).lower() and "not" in str(exc).lower():  # a Warp build without NVRTC
            pytest.skip(str(exc))
        raise
    assert paths and all(pathlib.Path(p).exists() for p in paths)


@pytest.mark.parametrize("lanes", [1, 256], ids=["one-lane", "blocks-of-256"])
@pytest.mark.parametrize("count", [1, 1024, 2 * 1024 + 3])
def test_tile_reductions_over_chunks_match_numpy(lanes, count):
    # the per-thread path's dot and square reductions (a partial per CHUNK rows, then a block a frame over the
    # partials) over one, exactly one and several chunks, into a column slice of a wider partial array as
    # ShellRefiner._reduce does, against numpy; with one lane a block and with REDUCE_THREADS (enable_cpu_blocks)
    assert int(kernels.CHUNK) == 1024
    rng = np.random.default_rng(count)
    k, blocks = 2, -(-count // 1024)
    a, c = rng.standard_normal((count, k, 3)), rng.standard_normal((count, k, 3))
    r = rng.standard_normal((count, k))
    partial = wp.full((k, blocks + 2), 1e300, dtype=wp.float64, device="cpu")[:, :blocks]
    dot, square = wp.zeros(k, dtype=wp.float64, device="cpu"), wp.zeros(k, dtype=wp.float64, device="cpu")
    saved = wp.config.enable_cpu_blocks
    wp.config.enable_cpu_blocks = lanes > 1
    try:
        tiled = dict(block_dim=kernels.REDUCE_THREADS, device="cpu")
        wp.launch_tiled(kernels.dot_blocks_kernel, dim=(k, blocks), inputs=[wp.array(a, dtype=wp.vec3d, device="cpu"),
                        wp.array(c, dtype=wp.vec3d, device="cpu")], outputs=[partial], **tiled)
        wp.launch_tiled(kernels.sum_partials_kernel, dim=(k,), inputs=[partial], outputs=[dot], **tiled)
        wp.launch_tiled(kernels.square_blocks_kernel, dim=(k, blocks), inputs=[wp.array(r, dtype=wp.float64,
                        device="cpu")], outputs=[partial], **tiled)
        wp.launch_tiled(kernels.sum_partials_kernel, dim=(k,), inputs=[partial], outputs=[square], **tiled)
    finally:
        wp.config.enable_cpu_blocks = saved
    np.testing.assert_allclose(dot.numpy(), np.einsum("ikj,ikj->k", a, c), rtol=1e-12, atol=1e-12 * count)
    np.testing.assert_allclose(square.numpy(), (r * r).sum(axis=0), rtol=1e-12)


def test_settings_that_replace_arrays_apply_after_frames_on_the_cpu(sphere_pair):
    # on the CPU no graph holds the refiner's arrays (ShellRefiner._check_not_captured is CUDA's): set_heavy and
    # set_volume_weight after frames, even after prepare, take effect: the volume term then moves the frame
    source, target, faces = sphere_pair
    open_faces = np.delete(faces, [0, 1, 2], axis=0)
    refined = ARAPMorph(source, target, open_faces, device="cpu", refine="shells", volume_weight=0.0)
    r = refined._refiner
    r.native = False
    before = refined(0.5)
    r.prepare(1)
    r.set_heavy(8)
    r.set_volume_weight(0.5)
    assert r.has_volume and r._heavy_rows.shape[0] > 0
    assert np.abs(refined(0.5) - before).max() > 1e-6


def test_a_reduction_past_the_buffers_partials_is_refused(sphere_pair):
    # ShellBuffers.partial holds the chunks of the largest array it reduces; a longer one would be written past it
    source, target, faces = sphere_pair
    r = ARAPMorph(source, target, faces, device="cpu", refine="shells")._refiner
    r.native = False
    b = r._buffers(1)
    rows = (b.partial.shape[1] + 1) * int(kernels.CHUNK)
    long = wp.zeros((rows, 1), dtype=wp.vec3d, device="cpu")
    with pytest.raises(ValueError, match=f"over {rows} rows needs"):
        r._dot(long, long, wp.zeros(1, dtype=wp.float64, device="cpu"), b)
