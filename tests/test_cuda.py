"""The kernels unchanged on CUDA: frames agree with the CPU backend. Skipped
without a GPU (CI has none); run on the GPU machine with the benchmarks."""

import numpy as np
import pytest
import warp as wp

import warpmorph as wm
from warpmorph import shapes

pytestmark = pytest.mark.skipif(not wp.is_cuda_available(), reason="no CUDA device")


@pytest.fixture(scope="module")
def bent_bar():
    V, F = shapes.bar(12, 3, 3)
    return V, shapes.bend(V, 0.9 * np.pi), F


def test_frames_match_cpu(bent_bar):
    cpu = wm.ARAPMorph(*bent_bar, device="cpu")
    gpu = wm.ARAPMorph(*bent_bar, device="cuda:0")
    ts = [-0.5, 0.0, 0.3, 0.5, 1.0, 1.7]
    scale = np.abs(bent_bar[0]).max()
    for t in ts:
        np.testing.assert_allclose(gpu(t), cpu(t), rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(gpu.batch(ts), cpu.batch(ts), rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(gpu.transforms(0.4), cpu.transforms(0.4), rtol=0, atol=1e-12)


def test_interpolated_batches_on_cuda_match_cpu(bent_bar):
    # the solved frames at the Chebyshev nodes come from the GPU, the interpolation runs on the host
    cpu = wm.ARAPMorph(*bent_bar, device="cpu")
    gpu = wm.ARAPMorph(*bent_bar, device="cuda:0")
    ts = np.linspace(0.0, 1.0, 64)
    assert gpu._interpolation_nodes(ts) is not None
    scale = np.abs(bent_bar[0]).max()
    frames = gpu.batch(ts)
    np.testing.assert_allclose(frames, cpu.batch(ts), rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(frames, gpu.batch(ts, interpolate=False), rtol=0, atol=1e-11 * scale)
    np.testing.assert_array_equal(frames[-1], gpu(1.0))


def test_interpolated_cuda_batches_far_from_the_origin_reuse_their_output(bent_bar, monkeypatch):
    from warpmorph.frame import output

    monkeypatch.setattr(output.ReusedFrames, "REUSE_FROM", 0)  # this small bar's outputs reused too
    source, target, faces = bent_bar
    offset = np.array([1e7, -2e7, 3e6])
    gpu = wm.ARAPMorph(source + offset, target + offset, faces, device="cuda:0")
    ts = np.linspace(0.0, 1.0, 64)
    sizes = []
    solve = gpu._solved
    monkeypatch.setattr(gpu, "_solved", lambda times, out: sizes.append(times.size) or solve(times, out))
    first = gpu.batch(ts)
    assert len(sizes) == 1  # the nodes and the check only: the check passed this far out
    address, expected = first.ctypes.data, first.copy()
    first[:] = np.nan
    del first
    again = gpu.batch(ts)
    assert again.ctypes.data == address  # the dropped output's memory, handed out again and wholly written
    np.testing.assert_array_equal(again, expected)
    solved = gpu.batch(ts, interpolate=False)
    ulp = np.spacing(np.abs(solved).max())
    assert np.abs(again - solved).max() <= 8 * ulp


def test_frame_stays_on_the_device(bent_bar):
    gpu = wm.ARAPMorph(*bent_bar, device="cuda:0")
    frame = gpu.frame_on_device(0.4)
    assert frame.device.is_cuda and frame.shape == (bent_bar[0].shape[0],)
    np.testing.assert_array_equal(frame.numpy(), gpu(0.4))
    again = gpu.frame_on_device(0.6, out=frame)
    assert again is frame
    np.testing.assert_array_equal(frame.numpy(), gpu(0.6))


def test_dlpack_without_copy(bent_bar):
    torch = pytest.importorskip("torch")
    gpu = wm.ARAPMorph(*bent_bar, device="cuda:0")
    frame = gpu.frame_on_device(0.4)
    tensor = torch.from_dlpack(frame)
    assert tensor.data_ptr() == frame.ptr and tuple(tensor.shape) == (bent_bar[0].shape[0], 3)
    np.testing.assert_array_equal(tensor.cpu().numpy(), gpu(0.4))


def test_threads_on_gpu(bent_bar):
    import concurrent.futures

    gpu = wm.ARAPMorph(*bent_bar, device="cuda:0")
    ts = np.linspace(-0.2, 1.2, 32)
    expected = [gpu(t) for t in ts]
    with concurrent.futures.ThreadPoolExecutor(4) as pool:
        got = list(pool.map(gpu, ts))
    for a, b in zip(got, expected):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("solver", ["supernodal", "levels"])
def test_frames_match_cpu_with_each_warp_solver(bent_bar, solver):
    cpu = wm.ARAPMorph(*bent_bar, device="cpu")
    gpu = wm.ARAPMorph(*bent_bar, device="cuda:0", solver=solver)
    assert gpu.solver.name == solver
    scale = np.abs(bent_bar[0]).max()
    ts = [-0.5, 0.3, 1.0, 1.7]
    np.testing.assert_allclose(gpu.batch(ts), cpu.batch(ts), rtol=0, atol=1e-9 * scale)


@pytest.mark.parametrize("block_dim", [32, 128, 256])
@pytest.mark.parametrize("max_size", [7, 300])
def test_supernodal_solve_on_cuda_matches_spsolve(block_dim, max_size):
    """Supernodes of several panels and of one, every block width: the CUDA
    branch of the triangle kernel (barriers, the panel warp) against scipy."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from warpmorph.solve.supernodal_gpu import SupernodalLDL

    a = np.random.default_rng(4).standard_normal((200, 200))
    dense = sp.csc_matrix(a @ a.T + 200 * np.eye(200))
    V, F = shapes.bar(20, 4, 4)
    from warpmorph.reference import ReferenceARAP

    ref = ReferenceARAP(V, shapes.bend(V, 1.0), F, system="reduced")
    bar = sp.csc_matrix(ref.H_ff)
    for matrix, points in ((dense, None), (bar, V[ref.free])):
        for order in (["mmd"] if points is None else ["mmd", "nd"]):
            solver = SupernodalLDL(matrix, "cuda:0", points=points, order=order, block_dim=block_dim,
                                   max_size=max_size)
            m = matrix.shape[0]
            rhs = np.random.default_rng(m).standard_normal((m, 4, 3))
            rows = np.empty_like(rhs)
            rows[solver.position] = rhs
            x = wp.array(rows, dtype=wp.vec3d, device="cuda:0")
            solver.solve(x)
            got = x.numpy()[solver.position]
            expected = spla.spsolve(matrix, rhs.reshape(m, 12)).reshape(m, 4, 3)
            assert np.linalg.norm(got - expected) <= 1e-10 * np.linalg.norm(expected), (order, block_dim, max_size)


def test_shell_refinement_on_cuda_matches_cpu(bent_bar):
    # the refinement's per-thread CUDA kernels and its device-side step rule, inside the frame's graph
    cpu = wm.ARAPMorph(*bent_bar, device="cpu", refine="shells")
    gpu = wm.ARAPMorph(*bent_bar, device="cuda:0", refine="shells")
    scale = np.abs(bent_bar[0]).max()
    ts = [0.0, 0.25, 0.5, 1.0]
    np.testing.assert_allclose(gpu.batch(ts), cpu.batch(ts), rtol=0, atol=1e-9 * scale)
    np.testing.assert_array_equal(gpu(0.0), bent_bar[0])
    np.testing.assert_array_equal(gpu(1.0), bent_bar[1])
    frame = gpu.frame_on_device(0.5)
    np.testing.assert_allclose(frame.numpy(), cpu(0.5), rtol=0, atol=1e-9 * scale)


def test_refined_batch_of_two_frames_is_refined_on_cuda(bent_bar):
    # the ends' check at set-up runs a 2-frame batch before the refiner exists: its captured graph (no
    # refinement) must not be what a later 2-frame batch, or a chunk's last two frames, replays
    scale = np.abs(bent_bar[0]).max()
    ts = [0.3, 0.7]
    plain = wm.ARAPMorph(*bent_bar, device="cuda:0").batch(ts)
    gpu = wm.ARAPMorph(*bent_bar, device="cuda:0", refine="shells")
    chunk = gpu._chunk_size(np.array(ts))
    more = np.linspace(0.1, 0.9, chunk + 2)
    last_two = gpu.batch(more)[-2:]  # a chunk, then 2 frames: before any 2-frame batch of this morph
    np.testing.assert_allclose(last_two, np.stack([gpu(t) for t in more[-2:]]), rtol=0, atol=1e-12 * scale)
    singles = np.stack([gpu(t) for t in ts])
    assert np.abs(singles - plain).max() > 1e-6 * scale  # the refinement moves these frames
    np.testing.assert_allclose(gpu.batch(ts), singles, rtol=0, atol=1e-12 * scale)


def test_refined_frames_after_the_branch_check_are_refined_on_cuda():
    # a face turned past 180 degrees makes the set-up check the rotation branches with single frames, before the
    # refiner exists: later single frames must not replay that graph
    V, F = shapes.bar(20, 3, 3)
    T = shapes.bend(V, np.radians(200))
    gpu = wm.ARAPMorph(V, T, F, device="cuda:0", refine="shells")
    assert "branch_check" in gpu.setup_times
    cpu = wm.ARAPMorph(V, T, F, device="cpu", refine="shells")
    np.testing.assert_allclose(gpu.rotation_angles, cpu.rotation_angles, rtol=0, atol=1e-12)  # the same branches
    scale = np.abs(V).max()
    np.testing.assert_allclose(gpu(0.3), cpu(0.3), rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(gpu.frame_on_device(0.5).numpy(), cpu(0.5), rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(gpu.batch([0.3, 0.7]), cpu.batch([0.3, 0.7]), rtol=0, atol=1e-9 * scale)


def test_refinement_settings_changed_after_a_captured_frame_take_effect_on_cuda(bent_bar):
    # steps, CG schedule and damping are baked into a captured frame graph: a change captures it again
    gpu = wm.ARAPMorph(*bent_bar, device="cuda:0", refine="shells")
    cpu = wm.ARAPMorph(*bent_bar, device="cpu", refine="shells")
    scale = np.abs(bent_bar[0]).max()
    before = gpu(0.4)
    for morph in (gpu, cpu):
        morph._refiner.iterations, morph._refiner.cg_iterations = 1, 2
    after = gpu(0.4)
    assert np.abs(after - before).max() > 1e-9 * scale
    np.testing.assert_allclose(after, cpu(0.4), rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(gpu.batch([0.4, 0.6]), cpu.batch([0.4, 0.6]), rtol=0, atol=1e-9 * scale)


def test_shell_refinement_tile_sums_and_heavy_rows_on_cuda_match_cpu():
    # the reductions as tile sums of 256 threads, two holes' apexes, and rows summed by a block of threads
    # (ShellRefiner.set_heavy mid-way, so both kinds of rows run) against the CPU's loops
    V, F = shapes.icosphere(2)
    F = np.delete(F, [0, 1, 2, 100, 101], axis=0)
    W = shapes.twist(V, 1.2) * np.array([1.3, 1.0, 0.8])
    cpu = wm.ARAPMorph(V, W, F, device="cpu", refine="shells", volume_weight=0.5)
    gpu = wm.ARAPMorph(V, W, F, device="cuda:0", refine="shells", volume_weight=0.5)
    r = gpu._refiner
    counts = np.diff(r._term_offsets.numpy()) + np.diff(r._h_offsets.numpy())
    corners = np.diff(r._corner_offsets.numpy())[r._free_vertex.numpy()]
    r.set_heavy((counts.min() + counts.max()) // 2, (corners.min() + corners.max()) // 2)
    assert r.n_loops == 2 and 0 < r._heavy_rows.shape[0] < r.n_rows and 0 < r._heavy_volume_rows.shape[0]
    ts = [0.3, 0.7]
    np.testing.assert_allclose(gpu.batch(ts), cpu.batch(ts), rtol=0, atol=1e-9 * np.abs(V).max())
    np.testing.assert_allclose(gpu(0.4), cpu(0.4), rtol=0, atol=1e-9 * np.abs(V).max())


def test_shell_settings_that_replace_arrays_refuse_after_a_captured_frame(bent_bar):
    # a frame's CUDA graph holds the refiner's arrays by address: set_heavy / set_volume_weight after it would
    # leave the graph on freed memory with the old settings; before the first frame they apply
    V, W, F = bent_bar
    morph = wm.ARAPMorph(V, W, F, device="cuda:0", refine="shells")
    morph._refiner.set_heavy(8)
    morph(0.5)
    with pytest.raises(RuntimeError, match="set_heavy.*before the morph's first frame"):
        morph._refiner.set_heavy(16)
    with pytest.raises(RuntimeError, match="set_volume_weight"):
        morph._refiner.set_volume_weight(0.5)


def test_keyframes_on_cuda_match_cpu(bent_bar):
    V, W, F = bent_bar
    poses = [V, W, shapes.bend(V, -0.5 * np.pi)]
    cpu = wm.KeyframeMorph(poses, F, device="cpu")
    gpu = wm.KeyframeMorph(poses, F, device="cuda:0")
    scale = np.abs(V).max()
    for t in (0.1, 0.5, 1.0, 1.6, 2.0):
        np.testing.assert_allclose(gpu(t), cpu(t), rtol=0, atol=1e-9 * scale)
