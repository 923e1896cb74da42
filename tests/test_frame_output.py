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
def test_a_large_new_frames_array_is_advised_into_small_pages(monkeypatch):
    monkeypatch.setattr(output, "_last_freed", [-np.inf, 0])  # no frames array freed lately
    n = output.SMALL_PAGES_FROM // 24 + 5000  # more than the threshold: numpy itself advises huge pages
    out = output.new_frames((1, n, 3))
    middle = out.ctypes.data + out.nbytes // 2
    assert "nh" in _vm_flags(middle)  # VM_NOHUGEPAGE
    plain = np.empty((1, n, 3))
    assert "nh" not in (_vm_flags(plain.ctypes.data + plain.nbytes // 2) or [])
    out[:] = 1.5  # usable as any array
    assert float(out.sum()) == 1.5 * out.size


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


@linux
def test_a_new_frames_array_keeps_huge_pages_just_after_a_large_one_was_freed(monkeypatch):
    monkeypatch.setattr(output, "_last_freed", [-np.inf, 0])
    shape = (2, output.SMALL_PAGES_FROM // 48 + 5000, 3)
    first = output.new_frames(shape)
    assert _advised_small(first)
    del first  # freed now: its memory is still backed, a new array likely reuses it
    second = output.new_frames(shape)
    assert not _advised_small(second)
    third = output.new_frames(shape)  # the freed memory went to `second`: nothing freed is left for this one
    assert _advised_small(third)
    larger = (3, shape[1], 3)
    del third
    assert _advised_small(output.new_frames(larger))  # more than was freed
    monkeypatch.setattr(output, "REUSE_WINDOW", 0.0)
    del second
    assert _advised_small(output.new_frames(shape))  # freed too long ago
