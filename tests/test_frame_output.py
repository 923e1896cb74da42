"""New frame arrays (warpmorph.frame.output): plain numpy arrays, advised into
small pages from SMALL_PAGES_FROM bytes on (Linux), and batch's frames in
them equal to the frames written into a caller's array."""

import os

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


linux = pytest.mark.skipif(not os.path.isdir("/sys/kernel/mm/transparent_hugepage"),
                           reason="huge-page advice needs Linux with transparent huge pages")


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


@pytest.mark.parametrize("page", [4096, 65536])
@pytest.mark.parametrize("shape", [(1, 1, 3), (2, 500, 3), (3, 50_000, 3)])
def test_the_advice_covers_only_whole_pages_inside_the_array(monkeypatch, page, shape):
    calls = []
    monkeypatch.setattr(output, "_MADVISE", lambda *args: calls.append(args) or 0)
    monkeypatch.setattr(output, "_PAGE", page)
    monkeypatch.setattr(output, "SMALL_PAGES_FROM", 0)
    out = output.new_frames(shape)
    lo, hi = out.ctypes.data, out.ctypes.data + out.nbytes
    whole = hi // page * page - -(-lo // page) * page  # bytes of the pages wholly inside [lo, hi)
    assert sum(length for _, length, _ in calls) == max(whole, 0)
    for start, length, advice in calls:
        assert advice == output.MADV_NOHUGEPAGE and length > 0
        assert start % page == 0 and length % page == 0 and lo <= start and start + length <= hi



def test_the_advice_is_in_pages_of_this_machine():
    import mmap

    assert output._PAGE == mmap.PAGESIZE  # madvise refuses a start that is not page-aligned (EINVAL)


# -- ReusedFrames: a dropped batch output's storage serves the next one -------------------------


def _bar_morph():
    src, faces = shapes.bar(12, 3, 3)
    return wm.ARAPMorph(src, shapes.bend(src, 1.0), faces, device="cpu"), src


@pytest.fixture
def reuse_all(monkeypatch):
    monkeypatch.setattr(output.ReusedFrames, "REUSE_FROM", 0)  # every output reused, however small


def test_a_dropped_output_is_reused_and_wholly_overwritten(reuse_all):
    morph, src = _bar_morph()
    ts = np.linspace(0.0, 1.0, 40)  # interpolated
    expected = morph.batch(ts, out=np.empty((40, src.shape[0], 3)))
    first = morph.batch(ts)
    address = first.ctypes.data
    first[:] = np.nan  # what a caller may leave in it
    del first
    assert morph._outputs.kept.ctypes.data == address  # kept, not freed (malloc alone may give the address again)
    again = morph.batch(ts)
    assert again.ctypes.data == address  # the same storage, handed out again
    np.testing.assert_array_equal(again, expected)
    solved = morph.batch(ts, interpolate=False, out=np.empty_like(expected))
    again[:] = np.nan
    del again
    np.testing.assert_array_equal(morph.batch(ts, interpolate=False), solved)


def test_an_output_is_not_reused_while_a_view_of_it_lives(reuse_all):
    morph, src = _bar_morph()
    ts = np.linspace(0.0, 1.0, 40)
    first = morph.batch(ts)
    kept = first[3]  # a view: the storage is still the caller's
    copy = kept.copy()
    address = first.ctypes.data
    del first
    second = morph.batch(ts * 0.5)
    assert not (second.ctypes.data <= kept.ctypes.data < second.ctypes.data + second.nbytes)
    np.testing.assert_array_equal(kept, copy)
    del second
    del kept  # now the first output is wholly dropped: its storage is the one kept
    assert morph.batch(ts).ctypes.data == address


def test_a_kept_storage_of_another_shape_is_replaced_and_clear_lets_it_go(reuse_all):
    store = output.ReusedFrames()
    a = store.new((4, 10, 3))
    a_base = a.ctypes.data
    del a
    assert store.kept is not None and store.kept.ctypes.data == a_base
    b = store.new((5, 10, 3))  # another shape: a fresh array, the kept one dropped
    assert b.shape == (5, 10, 3) and store.kept is None
    del b
    assert store.kept.shape == (5, 10, 3)
    store.clear()
    assert store.kept is None


def test_small_outputs_are_plain_owned_arrays():
    store = output.ReusedFrames()
    small = store.new((2, 10, 3))
    assert small.flags.owndata and small.nbytes < output.ReusedFrames.REUSE_FROM
    del small
    assert store.kept is None


def test_reused_outputs_are_plain_writeable_contiguous_arrays(reuse_all):
    import pickle

    store = output.ReusedFrames()
    a = store.new((3, 7, 3))
    assert type(a) is np.ndarray and a.dtype == np.float64 and a.shape == (3, 7, 3)
    assert a.flags.c_contiguous and a.flags.writeable
    a[:] = np.arange(a.size).reshape(a.shape)
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(a)), a)


def test_batches_from_several_threads_never_share_a_live_output(reuse_all):
    import threading

    morph, src = _bar_morph()
    ts = np.linspace(0.0, 1.0, 40)
    expected = morph.batch(ts, out=np.empty((40, src.shape[0], 3)))
    live, errors = [], []
    guard = threading.Lock()

    def work():
        try:
            for _ in range(6):
                frames = morph.batch(ts)
                with guard:
                    live.append(frames)
                np.testing.assert_array_equal(frames, expected)
                frames[:] = np.nan  # scribble before dropping: another thread's live output must not see it
                if len(live) > 3:
                    with guard:
                        live.pop(0)
        except Exception as exc:  # noqa: BLE001 (reported below)
            errors.append(exc)

    threads = [threading.Thread(target=work) for _ in range(3)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not errors, errors


def test_a_batch_that_fails_leaves_the_store_usable(reuse_all, monkeypatch):
    morph, src = _bar_morph()
    ts = np.linspace(0.0, 1.0, 40)
    expected = morph.batch(ts, out=np.empty((40, src.shape[0], 3)))

    def fail(*args, **kwargs):
        raise RuntimeError("stopped in the middle")

    with monkeypatch.context() as patch:
        patch.setattr(morph, "_interpolated", fail)
        with pytest.raises(RuntimeError, match="middle"):
            morph.batch(ts)
    np.testing.assert_array_equal(morph.batch(ts), expected)


def test_a_morph_that_has_batched_pickles_and_its_copy_batches(reuse_all):
    import pickle

    morph, src = _bar_morph()
    ts = np.linspace(0.0, 1.0, 40)
    frames = morph.batch(ts)
    del frames  # a kept storage: not part of the pickle
    copy = pickle.loads(pickle.dumps(morph))
    np.testing.assert_allclose(copy.batch(ts), morph.batch(ts), atol=1e-12)


def test_holding_only_the_base_keeps_the_storage_from_reuse(reuse_all):
    morph, src = _bar_morph()
    ts = np.linspace(0.0, 1.0, 40)
    first = morph.batch(ts)
    owner = first.base  # what owns the storage while arrays of it live
    copy = first.copy()
    del first
    assert morph._outputs.kept is None
    second = morph.batch(ts * 0.5)
    np.testing.assert_array_equal(np.asarray(owner), copy)  # not written over by the second batch
    assert not np.shares_memory(np.asarray(owner), second)


def test_outputs_past_the_upper_size_are_plain(monkeypatch):
    monkeypatch.setattr(output.ReusedFrames, "REUSE_FROM", 0)
    monkeypatch.setattr(output.ReusedFrames, "REUSE_UP_TO", 1000)
    store = output.ReusedFrames()
    large = store.new((2, 100, 3))  # 4800 bytes
    assert large.flags.owndata
    del large
    assert store.kept is None


def test_release_outputs_lets_the_kept_memory_go(reuse_all):
    morph, src = _bar_morph()
    del_me = morph.batch(np.linspace(0.0, 1.0, 40))
    del del_me
    assert morph._outputs.kept is not None
    morph.release_outputs()
    assert morph._outputs.kept is None


def test_the_ends_check_at_construction_keeps_no_output(reuse_all):
    morph, src = _bar_morph()
    assert morph._outputs.kept is None


@pytest.mark.parametrize("shuffle", [False, True])
def test_keyframe_batches_leave_no_memory_kept_in_their_segments(reuse_all, shuffle):
    src, faces = shapes.bar(12, 3, 3)
    keys = wm.KeyframeMorph([src, shapes.bend(src, 0.5), shapes.bend(src, 1.0)], faces, device="cpu")
    ts = np.linspace(0.0, 2.0, 81)
    if shuffle:
        ts = np.random.default_rng(0).permutation(ts)
    frames = keys.batch(ts)
    assert all(segment._outputs.kept is None for segment in keys.segments)
    for i in (0, 17, 40, 80):
        np.testing.assert_allclose(frames[i], keys(ts[i]), rtol=0, atol=1e-11 * np.ptp(src, axis=0).max())
    keys.release_outputs()  # and on a linear keyframe morph too
    wm.KeyframeMorph([src, shapes.bend(src, 0.5)], faces, method="linear").release_outputs()
