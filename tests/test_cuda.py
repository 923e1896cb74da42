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


def test_conjugate_gradients_on_gpu(bent_bar):
    direct = wm.ARAPMorph(*bent_bar, device="cuda:0")
    cg = wm.ARAPMorph(*bent_bar, device="cuda:0", solver="cg", cg_tolerance=1e-12)
    for t in (0.2, 0.21, 0.5):
        np.testing.assert_allclose(cg(t), direct(t), rtol=0, atol=1e-8)
