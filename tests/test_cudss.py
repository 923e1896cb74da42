"""solver="cudss": a clear error where it cannot run (CPU device, nvmath or
cuDSS missing); on a GPU with nvmath installed, the solve against scipy's."""

import sys

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import warp as wp

from warpmorph import shapes
from warpmorph.reference import ReferenceARAP
from warpmorph.runtime import resolve_device
from warpmorph.solve import cudss as cudss_module
from warpmorph.solve import solvers


def bar_h():
    vertices, faces = shapes.bar(8, 2, 2)
    return sp.csc_matrix(ReferenceARAP(vertices, shapes.bend(vertices, 1.0), faces, system="reduced").H_ff)


def test_cudss_on_the_cpu_says_cuda_only():
    with pytest.raises(ValueError, match="CUDA devices only"):
        solvers.make_solver("cudss", bar_h(), resolve_device("cpu"))


def test_cudss_without_nvmath_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "nvmath", None)  # import nvmath now raises ImportError
    monkeypatch.setitem(sys.modules, "nvmath.bindings", None)
    with pytest.raises(ImportError, match=r'pip install "warpmorph\[cudss\]"'):
        cudss_module.load_cudss()
    assert not cudss_module.cudss_available()
    if wp.get_cuda_device_count():
        with pytest.raises(ImportError, match="cudss"):
            cudss_module.CudssSolver(bar_h(), "cuda:0")


def test_auto_on_the_cpu_is_subtrees():
    assert solvers.make_solver("auto", bar_h(), resolve_device("cpu")).name == "subtrees"


@pytest.mark.skipif(not (wp.get_cuda_device_count() and cudss_module.cudss_available()),
                    reason="needs a CUDA device and nvmath-python with cuDSS")
def test_cudss_matches_spsolve_on_the_gpu():
    matrix = bar_h()
    solver = cudss_module.CudssSolver(matrix, "cuda:0")
    m = matrix.shape[0]
    rhs = np.random.default_rng(2).standard_normal((m, 3, 3))
    array = wp.array(rhs, dtype=wp.vec3d, device="cuda:0")  # position is the identity
    solver.solve(array)
    expected = spla.spsolve(matrix, rhs.reshape(m, 9)).reshape(m, 3, 3)
    assert np.linalg.norm(array.numpy() - expected) <= 1e-10 * np.linalg.norm(expected)


@pytest.mark.skipif(not (wp.get_cuda_device_count() and cudss_module.cudss_available()),
                    reason="needs a CUDA device and nvmath-python with cuDSS")
def test_cudss_frames_and_batches_match_the_cpu():
    # a batch's chunks solve many frames at once: cuDSS's workspace for them is
    # made before any graph capture (it failed with ALLOC_FAILED inside one)
    import warpmorph as wm

    V, F = shapes.bar(12, 3, 3)
    W = shapes.bend(V, 0.9 * np.pi)
    cpu = wm.ARAPMorph(V, W, F, device="cpu")
    gpu = wm.ARAPMorph(V, W, F, device="cuda:0", solver="cudss")
    ts = np.linspace(-0.2, 1.2, 40)
    scale = np.abs(V).max()
    for _ in range(2):  # the second time through the captured graphs
        np.testing.assert_allclose(gpu.batch(ts), cpu.batch(ts), rtol=0, atol=1e-9 * scale)
    # a chunk's solve and a single frame's went into their graphs (else the frames ran without one)
    assert gpu.solver.capturable and gpu.solver.captures(16), "cuDSS's solve was not captured in a CUDA graph"
    np.testing.assert_allclose(gpu(0.3), cpu(0.3), rtol=0, atol=1e-9 * scale)
