"""New host arrays for frames, in small pages.

numpy advises the kernel to back arrays of 4 MB and more with transparent
huge pages (2 MB). On this project's 2-core VM (Firecracker, free memory
handed back to the host) the first touch of such fresh memory is slow:
141 MB (64 frames of 92k vertices) took 362-432 ms in huge pages against
60-85 ms in 4 KB pages, while a later write of all of it took 22 against
23-31 ms and a read 11-14 against 18-21 ms (``bench/NOTES.md``, fourth
session). So a batch's new output is advised back to small pages before
anything touches it. It stays a plain numpy array its caller owns; the
advice only changes how the kernel backs it.
"""

import ctypes
import sys

import numpy as np

#: madvise's MADV_NOHUGEPAGE (Linux)
MADV_NOHUGEPAGE = 15
#: Arrays from this size on get the advice (numpy advises huge pages from 4 MB on).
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
