"""New host arrays for frames, in the pages that fault in fastest here.

numpy advises the kernel to back arrays of 4 MB and more with transparent
huge pages (2 MB). On this project's 2-core VM (Firecracker; free memory is
handed back to the host a few seconds after it is freed) that makes the
first touch of cold memory slow: 141 MB (64 frames of 92k vertices) took
270-432 ms in huge pages against 57-87 ms in 4 KB pages; memory this
process freed less than a second before took 22-33 ms in huge pages and
57-87 in small ones (``bench/NOTES.md``, fourth session). So a new frames
array is advised into small pages unless a frames array at least as large
was freed within ``REUSE_WINDOW`` seconds (its memory is then most likely
reused, still backed). The array stays a plain numpy array its caller owns;
the advice only changes how the kernel backs it.
"""

import ctypes
import sys
import time
import weakref

import numpy as np

#: madvise's MADV_NOHUGEPAGE (Linux)
MADV_NOHUGEPAGE = 15
#: Arrays from this size on may get the advice (numpy advises huge pages from 4 MB on).
SMALL_PAGES_FROM = 4 * 2**20
#: Seconds after a large frames array is freed during which a new one keeps
#: numpy's huge pages (the freed memory has not gone back to the host yet).
REUSE_WINDOW = 1.0
_PAGE = 4096
_last_freed = [-np.inf, 0]  # when the last large frames array was freed, and its bytes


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


def _note_freed(nbytes):
    _last_freed[:] = [time.monotonic(), nbytes]


def new_frames(shape):
    """An uninitialised float64 C-contiguous array of ``shape`` (e.g. (k, n, 3)).
    From ``SMALL_PAGES_FROM`` bytes on it is advised into small pages (Linux;
    a refused advice is ignored: the array is the same either way), unless a
    frames array at least as large was freed in the last ``REUSE_WINDOW`` s."""
    out = np.empty(shape)
    if _MADVISE is None or out.nbytes < SMALL_PAGES_FROM:
        return out
    freed_at, freed_bytes = _last_freed
    if not (freed_bytes >= out.nbytes and time.monotonic() - freed_at < REUSE_WINDOW):
        start = out.ctypes.data
        first, end = -(-start // _PAGE) * _PAGE, (start + out.nbytes) // _PAGE * _PAGE  # pages wholly inside it
        _MADVISE(first, end - first, MADV_NOHUGEPAGE)
    _last_freed[1] = 0  # its memory, if reused, is taken now
    weakref.finalize(out, _note_freed, out.nbytes).atexit = False
    return out
