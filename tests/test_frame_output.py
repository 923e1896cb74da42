"""New frame arrays (warpmorph.frame.output): plain numpy arrays, advised into
small pages from SMALL_PAGES_FROM bytes on (Linux), and batch's frames in
them equal to the frames written into a caller's array."""

import sys

import numpy as np
import pytest

import warpmorph as wm
from warpmorph import shapes
from warpmorph.frame import output


def _vm_flags(address):
    """The VmFlags of the mapping of this process that holds ``address`` (/proc/self/smaps)."""
    with open("/proc/self/smaps") as smaps:
        inside = False
        for line in smaps:
            head = line.split()[0]
            if "-" in head and not head.endswith(":"):
                lo, hi = (int(x, 16) for x in head.split("-"))
                inside = lo <= address < hi
            elif inside and head == "VmFlags:":
                return line.split()[1:]
    return None


def test_a_new_frames_array_is_a_plain_owned_array():
    out = output.new_frames((3, 1000, 3))
    assert out.shape == (3, 1000, 3) and out.dtype == np.float64
    assert out.flags.c_contiguous and out.flags.writeable and out.flags.owndata


linux = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="madvise advice is Linux's")


def _advised_small(array):
    return "nh" in (_vm_flags(array.ctypes.data + array.nbytes // 2) or [])


@linux
def test_a_large_new_frames_array_is_advised_into_small_pages():
    # 40 MB: above glibc's largest mmap threshold, so a mapping of its own (numpy advises it huge pages)
    n = 40 * 2**20 // 24
    out = output.new_frames((1, n, 3))
    assert _advised_small(out)  # VM_NOHUGEPAGE on its mapping
    assert not _advised_small(np.empty((1, n, 3)))  # numpy's own array keeps its huge-page advice
    out[0, :1000] = 1.5  # usable as any array
    assert float(out[0, :1000].sum()) == 1.5 * 3000


def test_batch_into_a_new_array_equals_batch_into_a_given_one(monkeypatch):
    src, faces = shapes.bar(12, 3, 3)
    morph = wm.ARAPMorph(src, shapes.bend(src, 1.0), faces, device="cpu")
    ts = np.linspace(0.0, 1.0, 5)
    given = np.zeros((5, src.shape[0], 3))
    morph.batch(ts, out=given)
    monkeypatch.setattr(output, "SMALL_PAGES_FROM", 0)  # every new array advised, however small
    fresh = morph.batch(ts)
    np.testing.assert_array_equal(fresh, given)
    np.testing.assert_allclose(fresh[0], src, atol=1e-9 * np.ptp(src, axis=0).max())

