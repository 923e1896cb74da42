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
that batches again and again passes ``out=``, or drops each output before
the next (``ReusedFrames``), and pays neither. The array
stays a plain numpy array its caller owns; the advice only changes how the
kernel backs it. ``SMALL_PAGES_FROM = float("inf")`` keeps numpy's advice.

``ReusedFrames`` goes one step further for a caller that drops each batch
before the next: it keeps the storage of the last output dropped, already
touched, and hands it out again for the next output of that shape.
"""

import ctypes
import mmap
import sys
import weakref

import numpy as np

#: madvise's MADV_NOHUGEPAGE (Linux)
MADV_NOHUGEPAGE = 15
#: Arrays from this many bytes on get the advice (numpy advises huge pages from 4 MB on).
SMALL_PAGES_FROM = 4 * 2**20
_PAGE = mmap.PAGESIZE  # madvise takes whole pages of this size (64 KB on some aarch64 kernels)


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
        if end > first:
            _MADVISE(first, end - first, MADV_NOHUGEPAGE)
    return out


class _Lease:
    """The owner of a reused storage while a caller holds arrays of it (their ``base``)."""

    __slots__ = ("__array_interface__", "__weakref__")


class ReusedFrames:
    """New frame arrays for one morph's batches, each from ``REUSE_FROM`` to
    ``REUSE_UP_TO`` bytes a view of a storage that goes back to this object
    once the caller has dropped it (the array and every view of it) and is
    handed out again for the next array of the same shape: its pages are
    touched already, so a caller that batches again and again does not pay
    the first touch of fresh ones (a tenth of a frame or more each frame on
    this project's 2-core VM; ``bench/NOTES.md``, seventh session).

    At most one storage is kept, the last dropped; one of another shape
    replaces it, and ``clear()`` lets it go. In the usual loop (``frames =
    morph.batch(ts)`` again and again) the peak is what plain arrays need
    (the old output and the new one), but between calls the dropped output
    stays kept: one output more than plain arrays hold then, and after the
    last batch until ``clear()`` or the morph goes. Thread-safe without a
    lock (one dict operation each way, atomic in CPython, with or without
    the GIL), so a finalizer running inside ``new`` or a fork cannot
    deadlock it. The arrays are plain numpy arrays (``owndata`` False: their
    ``base`` owns the storage, so ``resize`` refuses them)."""

    #: Smaller arrays are plain ``new_frames`` arrays: glibc's heap hands freed blocks below its mmap
    #: threshold (which rises up to 32 MiB) out again anyway, already paged in.
    REUSE_FROM = SMALL_PAGES_FROM
    #: Larger arrays are plain too: keeping one more of them costs more memory than its first touch costs time.
    REUSE_UP_TO = 512 * 2**20

    def __init__(self):
        self._slot = {}  # "kept": the storage of the last output dropped

    def new(self, shape):
        """An uninitialised float64 C-contiguous array of ``shape`` ((k, n, 3));
        its values may be those of an earlier output."""
        size = 8
        for extent in shape:
            size *= extent
        if not self.REUSE_FROM <= size <= self.REUSE_UP_TO:
            return new_frames(shape)
        storage = self._slot.pop("kept", None)
        if storage is None or storage.shape != tuple(shape):
            storage = None  # dropped before the new one is made
            storage = new_frames(shape)
        lease = _Lease()
        lease.__array_interface__ = storage.__array_interface__
        frames = np.asarray(lease)
        weakref.finalize(lease, self._slot.__setitem__, "kept", storage).atexit = False
        return frames

    def clear(self):
        """Let the kept storage go (the memory of arrays still held is theirs)."""
        self._slot.pop("kept", None)

    @property
    def kept(self):
        """The kept storage ((k, n, 3) float64) or None."""
        return self._slot.get("kept")
