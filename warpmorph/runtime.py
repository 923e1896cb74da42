"""Warp start-up: quiet initialisation, a known kernel cache, device lookup."""

import os
import tempfile
import time

import numpy as np
import warp as wp

_initialised = False

# Printed by Warp's native library on machines without a GPU; not news to a CPU user.
_NO_DRIVER_NOTICE = "Could not find or load the NVIDIA CUDA driver"


def init_warp():
    """Initialise Warp once, quietly.

    The kernel cache goes to ``$WARPMORPH_KERNEL_CACHE`` when that is set
    (tests and CI set it), else to Warp's own default.
    """
    global _initialised
    if _initialised:
        return
    if hasattr(wp, "LOG_WARNING"):
        wp.config.log_level = wp.LOG_WARNING
    else:  # older Warp
        wp.config.quiet = True
    cache = os.environ.get("WARPMORPH_KERNEL_CACHE")
    if cache:
        # Warp adds its version folder when it starts; if it has started already,
        # add it here (artifacts outside it make every later Warp start warn)
        started = getattr(getattr(getattr(wp, "_src", None), "context", None), "runtime", None) is not None
        wp.config.kernel_cache_dir = os.path.join(cache, wp.config.version) if started else cache
    with tempfile.TemporaryFile(mode="w+b") as captured:
        saved = os.dup(2)
        os.dup2(captured.fileno(), 2)
        try:
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        captured.seek(0)
        for line in captured.read().decode(errors="replace").splitlines():
            if line.strip() and _NO_DRIVER_NOTICE not in line:
                os.write(2, (line + "\n").encode())
    _initialised = True


def resolve_device(device):
    """A Warp device for ``device`` ("cpu", "cuda:0", None = Warp's default)."""
    init_warp()
    try:
        return wp.get_device(device)
    except Exception as exc:  # Warp raises RuntimeError/ValueError by version
        available = ", ".join(str(d) for d in wp.get_devices())
        raise ValueError(f"unknown or unavailable device {device!r}; available: {available}") from exc


def median_seconds(fn, repeats, device):
    """Median wall time of ``fn()`` over ``repeats`` runs, in seconds, the
    Warp ``device`` synchronised before and after each run (for benchmarks)."""
    runs = []
    for _ in range(repeats):
        wp.synchronize_device(device)
        start = time.perf_counter()
        fn()
        wp.synchronize_device(device)
        runs.append(time.perf_counter() - start)
    return float(np.median(runs))


def kernel_cache_dir():
    """The folder where Warp keeps compiled kernels (``$WARPMORPH_KERNEL_CACHE`` or Warp's default)."""
    init_warp()
    return wp.config.kernel_cache_dir


# Every module that runs kernels imports this one first: Warp starts quietly,
# with the kernel cache chosen above, before any kernel is compiled or launched.
init_warp()
