"""Test set-up: Warp's CPU backend and a kernel cache in a known directory."""

import os
import pathlib

# Set before warpmorph starts Warp: compiled kernels are kept here between runs.
os.environ.setdefault(
    "WARPMORPH_KERNEL_CACHE", str(pathlib.Path(__file__).resolve().parent.parent / ".cache" / "warp-kernels")
)
