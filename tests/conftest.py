"""Test set-up: Warp's CPU backend and a kernel cache in a known directory."""

import os
import pathlib

# Set before warpmorph starts Warp: compiled kernels are kept here between runs.
os.environ.setdefault(
    "WARPMORPH_KERNEL_CACHE", str(pathlib.Path(__file__).resolve().parent.parent / ".cache" / "warp-kernels")
)

# Start Warp now, through warpmorph, so the cache above is in force before any
# test touches Warp directly (a kernel cache set after Warp started is used
# without its version folder, and Warp then warns on every later start).
from warpmorph.runtime import init_warp  # noqa: E402

init_warp()
