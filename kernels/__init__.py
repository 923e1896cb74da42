"""Warp kernels of warpmorph, installed as ``warpmorph.kernels``.

Kernels only: the Python that allocates arrays and launches them lives in
``warpmorph/``. Every kernel works in float64 and runs unchanged on Warp's CPU
and CUDA backends. Arguments are grouped as inputs, then outputs (``_out``).
"""
