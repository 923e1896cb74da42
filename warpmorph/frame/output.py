"""New host arrays for frames, in small pages.

numpy advises the kernel to back arrays of 4 MB and more with transparent
huge pages (2 MB). On this project's 2-core VM (Firecracker; free memory is
handed back to the host a few seconds after it is freed) the first touch of
such cold memory is slow: 141 MB (64 frames of 92k vertices) took 270-432 ms
in huge pages against 57-87 ms in 4 KB pages, and a process's first few
batches paid for it (face scan, batch(64) a frame: 1.60-1.62 ms in its first
five calls, 0.79-0.89 after; in small pages 0.89-0.92 from the first;
tube 5.45-5.55 against 2.94-3.13, small pages 3.23-3.45; ``bench/NOTES.md``,
fourth session). Warm, small pages cost more faults (141 MB freed just
before: 52 against 18 ms), hence the slower steady state above; a caller
that batches again and again passes ``out=`` and pays neither. The array
stays a plain numpy array its caller owns; the advice only changes how the
kernel backs it. ``SMALL_PAGES_FROM = float("inf")`` keeps numpy's advice.
"""

import ctypes
import sys

import numpy as np

#: madvise's MADV_NOHUGEPAGE (Linux)
MADV_NOHUGEPAGE = 15
#: Arrays from this many bytes on get the advice (numpy advises huge pages from 4 MB on).
SMALL_PAGES_FROM = 4 * 2**20
_PAGE = 4096


def _madvise():
    """libc's madvise with its argument types, or None (not Linux, no libc)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        fn = ctypes.CDLL(None, use_errno=True).madvise
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
    fn.restype = ctypes.c_int
    return fn


_MADVISE = _madvise()


def new_frames(shape):
    """An uninitialised float64 C-contiguous array of ``shape`` (e.g. (k, n, 3)),
    from ``SMALL_PAGES_FROM`` bytes on advised into small pages (Linux; a
    refused advice is ignored: the array is the same either way)."""
    out = np.empty(shape)
    if _MADVISE is not None and out.nbytes >= SMALL_PAGES_FROM:
        start = out.ctypes.data
        first, end = -(-start // _PAGE) * _PAGE, (start + out.nbytes) // _PAGE * _PAGE  # pages wholly inside it
        _MADVISE(first, end - first, MADV_NOHUGEPAGE)
    return out
