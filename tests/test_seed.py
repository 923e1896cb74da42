"""The seed's method exactly: ``ARAPMorph(robust=False, consistent_rotations=False)``
against the seed oracle ``ReferenceARAP`` (numpy/scipy, shares no code with the
morph), on meshes the robust path would treat hundreds of faces of; and the
robust default's guarantees on the same meshes (issue 17): no edge left to faces
of lowered weight, no tear beyond twice linear's.

``face-lips.npz``: the lips of face poses 1, 2, 3 (see ``tests/data/README.md``),
the faces 0.2's robust path treated on 1 -> 3 (folded or thin) and two rings
around them."""

import pathlib
import pickle
import re
import warnings

import numpy as np
import pytest

import warpmorph as wm
from warpmorph import shapes
from warpmorph.io import datasets
from warpmorph.quality import edge_error_stats, edge_length_error, unique_edges
from warpmorph.reference import ReferenceARAP
from warpmorph.setup import robust

DATA = pathlib.Path(__file__).parent / "data" / "face-lips.npz"
TIMES = (0.25, 0.5, 0.75)


def lips(a, b):
    data = np.load(DATA)
    return data[f"pose_{a}"], data[f"pose_{b}"], data["faces"]


def mirrored_horse():
    """The horse's front (faces with a corner in front of x = 0.25 of the bounding box: about a fifth),
    poses 1 -> 3 with the target mirrored in x."""
    src, tgt, faces = datasets.horse_pair("poses-1", "poses-3")
    low, high = src.min(axis=0), src.max(axis=0)
    keep = faces[(src[faces][:, :, 0] < low[0] + 0.25 * (high[0] - low[0])).any(axis=1)]
    used, faces = np.unique(keep, return_inverse=True)
    return src[used], np.asarray(tgt)[used] * [-1.0, 1.0, 1.0], faces.reshape(-1, 3)


def slivers():
    """A unit tetrahedron with two slivers hanging off edge 0-1 (heights 1e-4 and 1e-3 of its length: frame
    condition numbers near 1e4 and 1e3), turned and stretched. (At 1e-6 the seed's own system is too
    ill-conditioned to give back the source: ``ARAPMorph(robust=False)`` refuses it, the default does not.)"""
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0.5, 1e-4, 0], [0.3, 0, -1e-3]], dtype=float)
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3], [0, 1, 4], [1, 0, 5]])
    turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    return points, (points * [1.3, 1.0, 0.8]) @ turn.T, faces


MESHES = {"lips 1->3": lambda: lips(1, 3), "lips 1->2": lambda: lips(1, 2), "lips 2->3": lambda: lips(2, 3),
          "mirrored horse": mirrored_horse, "sliver": slivers}


def diagonal(src, tgt):
    return float(np.linalg.norm(np.ptp(np.vstack([src, tgt]), axis=0)))


@pytest.mark.parametrize("name", sorted(MESHES))
def test_seed_equals_the_oracle(name):
    src, tgt, faces = MESHES[name]()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wm.InvertedFacesWarning)
        seed = wm.ARAPMorph(src, tgt, faces, robust=False, consistent_rotations=False)
        default = wm.ARAPMorph(src, tgt, faces)
    assert seed.robust_faces.size == 0 and (seed.face_weight == 1.0).all()
    oracle = ReferenceARAP(src, tgt, faces, system="reduced")
    size = diagonal(src, tgt)
    got, want = seed.batch(TIMES), np.stack([oracle(t) for t in TIMES])
    assert np.abs(got - want).max() <= 1e-9 * size
    # the robust path is at work on these meshes: the default is another morph
    assert default.robust_faces.size + np.count_nonzero(default.face_weight < 1.0) > 0
    assert np.abs(default.batch(TIMES) - got).max() > 1e-6 * size


def test_slivers_the_seed_cannot_take_morph_by_default():
    points, target, faces = slivers()
    points[4, 1] = points[5, 2] = 1e-7
    target = (points * [1.3, 1.0, 0.8]) @ np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]).T
    with pytest.raises(wm.MeshError, match="does not reproduce"):
        wm.ARAPMorph(points, target, faces, robust=False)
    m = wm.ARAPMorph(points, target, faces)
    np.testing.assert_allclose(m(1.0), target, atol=1e-8 * diagonal(points, target))
    frame = m(0.5)  # the tetrahedron turns and stretches: its edges between their two lengths
    length = np.linalg.norm(frame[1:4] - frame[0], axis=1)
    ends = np.stack([np.linalg.norm(p[1:4] - p[0], axis=1) for p in (points, target)])
    assert (length >= 0.99 * ends.min(axis=0)).all() and (length <= 1.01 * ends.max(axis=0)).all()


def test_the_lips_have_hundreds_of_faces_to_treat():
    src, tgt, faces = lips(1, 3)
    cond = np.maximum(robust.frame_condition(robust.frames(src, faces)),
                      robust.frame_condition(robust.frames(tgt, faces)))
    folded = robust.folded_faces(src, tgt, faces)
    assert np.union1d(folded, np.flatnonzero(cond > 200)).size >= 300  # what 0.2 weighted down


def _orphan_edges(faces, weight):
    """Edges all of whose faces carry a weight below 1."""
    edges = unique_edges(faces)
    key = edges[:, 0] * (faces.max() + 1) + edges[:, 1]
    face_edges = np.sort(faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
    index = np.searchsorted(key, face_edges[:, 0] * (faces.max() + 1) + face_edges[:, 1])
    full = np.zeros(len(edges), dtype=bool)
    np.logical_or.at(full, index, np.repeat(weight >= 1.0, 3))
    return edges[~full]


@pytest.mark.parametrize("pair", [(1, 3), (1, 2), (2, 3)])
def test_no_edge_is_left_to_faces_of_lowered_weight(pair):
    src, tgt, faces = lips(*pair)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wm.InvertedFacesWarning)
        m = wm.ARAPMorph(src, tgt, faces)
    # a share of a face's weight below 1 goes to its edges only where its frame is too thin for the seed's term
    cond = np.maximum(robust.frame_condition(robust.frames(src, faces)),
                      robust.frame_condition(robust.frames(tgt, faces)))
    lowered = np.flatnonzero(m.face_weight < 1.0)
    assert (cond[lowered] > robust.CONDITION_LIMIT).all()
    assert _orphan_edges(faces, m.face_weight).size == 0
    # and nothing tears: every edge within twice linear's largest error, at every t
    for t in TIMES:
        default = edge_error_stats(edge_length_error(m(t), src, tgt, faces, t))
        linear = edge_error_stats(edge_length_error((1 - t) * src + t * tgt, src, tgt, faces, t))
        assert default.max <= 2.0 * linear.max


def test_orphan_edges_are_found():
    # the check itself: a boundary edge whose only face is weighted down is an orphan
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    assert _orphan_edges(faces, np.array([1.0, 1.0])).size == 0
    assert sorted(map(tuple, _orphan_edges(faces, np.array([1.0, 0.5])).tolist())) == [(0, 3), (2, 3)]


def test_keyframes_take_robust_false():
    src, tgt, faces = lips(1, 3)
    _, mid, _ = lips(1, 2)
    keys = wm.KeyframeMorph([src, mid, tgt], faces, robust=False, consistent_rotations=False)
    assert [m.robust for m in keys.segments] == [False, False]
    oracle = ReferenceARAP(mid, tgt, faces, system="reduced")
    np.testing.assert_allclose(keys(1.5), oracle(0.5), atol=1e-9 * diagonal(mid, tgt))


def test_robust_false_survives_pickling():
    src, tgt, faces = lips(1, 3)
    seed = wm.ARAPMorph(src, tgt, faces, robust=False, consistent_rotations=False)
    copy = pickle.loads(pickle.dumps(seed))
    assert copy.robust is False and copy.consistent_rotations is False
    np.testing.assert_array_equal(copy(0.5), seed(0.5))


@pytest.mark.parametrize("change, words", [
    (lambda s, t, f: (s[:, :2], t, f), "shape (n, 3)"),
    (lambda s, t, f: (np.where(np.arange(len(s))[:, None] == 4, np.nan, s), t, f), "vertex [4]"),
    (lambda s, t, f: (s, t[:-1], f), "vertices"),
    (lambda s, t, f: (s, t, np.vstack([f, [[0, 1, len(s)]]])), "faces [80]"),
    (lambda s, t, f: (s, t, np.vstack([f, [[0, 1, 1]]])), "repeat a corner"),
    (lambda s, t, f: (np.vstack([s, s[:1]]), np.vstack([t, t[:1]]), np.vstack([f, [[0, len(s), 1]]])), "zero area"),
])
def test_the_oracle_checks_its_own_input(change, words):
    # the oracle shares no input checks with the morph: its own say what is wrong and where
    src, faces = shapes.icosphere(1)
    with pytest.raises(ValueError, match=re.escape(words)):
        ReferenceARAP(*change(src, 1.1 * src, faces))
    with pytest.raises(ValueError, match="finite"):
        ReferenceARAP(src, 1.1 * src, faces)(np.inf)
