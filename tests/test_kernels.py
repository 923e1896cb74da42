"""Kernel helpers against numpy."""

import numpy as np
import warp as wp

import warpmorph  # noqa: F401  (starts Warp, maps warpmorph.kernels)
from warpmorph.kernels import frame


@wp.kernel
def _sin_cos_kernel(x: wp.array(dtype=wp.float64), out: wp.array(dtype=wp.vec2d)):
    i = wp.tid()
    out[i] = frame.sin_cos(x[i])


def test_sin_cos_matches_numpy_to_round_off():
    rng = np.random.default_rng(0)
    x = np.concatenate([
        np.linspace(-4 * np.pi, 4 * np.pi, 20001),
        np.pi / 4 * np.arange(-40, 41),  # the reduction's boundaries
        rng.normal(0, 1e3, 2000),
        [0.0, -0.0, 1e-300, 5e5],
    ])
    out = wp.empty(x.size, dtype=wp.vec2d, device="cpu")
    wp.launch(_sin_cos_kernel, dim=x.size, inputs=[wp.array(x, dtype=wp.float64, device="cpu")],
              outputs=[out], device="cpu")
    sin_cos = out.numpy()
    np.testing.assert_allclose(sin_cos[:, 0], np.sin(x), rtol=0, atol=4e-16)
    np.testing.assert_allclose(sin_cos[:, 1], np.cos(x), rtol=0, atol=4e-16)
