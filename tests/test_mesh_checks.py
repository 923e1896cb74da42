"""Bad input: every problem is a MeshError (a ValueError) whose message names
the problem and the offending indices; a non-finite ``t`` is a ValueError.
Faces that the affine fit turns inside out are a warning, never an error.
Nothing here may segfault, hang or return NaN."""

import re
import warnings

import numpy as np
import pytest

import warpmorph as wm
from warpmorph import mesh_checks, shapes
from warpmorph.mesh_checks import MAX_ABS_TIME, check_out, check_time
from warpmorph.reference import RobustReferenceARAP

MORPHS = [
    pytest.param(wm.LinearMorph, id="linear"),
    pytest.param(lambda *a, **k: wm.ARAPMorph(*a, device="cpu", **k), id="arap"),
    pytest.param(lambda *a, **k: wm.ARAPMorph(*a, device="cpu", system="full", **k), id="arap-full"),
]
ARAP_MORPHS = MORPHS[1:]


def _all(*patterns):
    """A regex that matches when every pattern occurs somewhere (any order)."""
    return "(?s)" + "".join(f"(?=.*(?:{p}))" for p in patterns)


def _base():
    """icosphere(1): 42 vertices, 80 faces, and a smoothly deformed target."""
    src, faces = shapes.icosphere(1)
    tgt = src * np.array([1.2, 0.9, 1.0]) + 0.05 * np.sin(3.0 * src)
    return src, tgt, faces


def _with_extra_face(corners_src, corners_tgt=None):
    """The base mesh plus one separate face (index 80) on three new vertices (42, 43, 44)."""
    src, tgt, faces = _base()
    corners_src = np.asarray(corners_src, dtype=float)
    corners_tgt = corners_src + 5.0 if corners_tgt is None else np.asarray(corners_tgt, dtype=float)
    n = src.shape[0]
    src = np.vstack([src, corners_src])
    tgt = np.vstack([tgt, corners_tgt])
    faces = np.vstack([faces, [[n, n + 1, n + 2]]])
    return src, tgt, faces


# -- the well-formed base is accepted by every morph -------------------------------


@pytest.mark.parametrize("make", MORPHS)
def test_base_mesh_is_accepted(make):
    src, tgt, faces = _base()
    m = make(src, tgt, faces)
    assert np.isfinite(m(0.5)).all()


# -- coordinates --------------------------------------------------------------------


@pytest.mark.parametrize("make", MORPHS)
@pytest.mark.parametrize("which", ["source", "target"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf], ids=["nan", "inf", "-inf"])
def test_non_finite_coordinates(make, which, bad):
    src, tgt, faces = _base()
    arr = src if which == "source" else tgt
    arr[17, 1] = bad
    with pytest.raises(wm.MeshError, match=_all(which, "NaN|infinite|finite", r"\b17\b")):
        make(src, tgt, faces)


@pytest.mark.parametrize("make", MORPHS)
def test_non_finite_coordinates_name_every_vertex(make):
    src, tgt, faces = _base()
    tgt[4, 0] = np.nan
    tgt[29, 2] = np.inf
    with pytest.raises(wm.MeshError, match=_all("target", r"\b4\b", r"\b29\b")):
        make(src, tgt, faces)


@pytest.mark.parametrize("make", MORPHS)
@pytest.mark.parametrize(
    "which, shape",
    [
        ("source", (42, 2)),
        ("source", (42, 4)),
        ("source", (42, 3, 1)),
        ("source", (126,)),
        ("target", (3, 42)),
        ("target", (42, 2)),
    ],
)
def test_points_of_wrong_shape(make, which, shape):
    src, tgt, faces = _base()
    bad = np.zeros(shape)
    args = (bad, tgt) if which == "source" else (src, bad)
    with pytest.raises(wm.MeshError, match=_all(which, "shape", re.escape(str(shape)))):
        make(*args, faces)


@pytest.mark.parametrize("make", MORPHS)
@pytest.mark.parametrize(
    "bad",
    [
        pytest.param(lambda a: a.astype(str), id="str"),
        pytest.param(lambda a: a.astype(object), id="object"),
        pytest.param(lambda a: a.astype(complex), id="complex"),
        pytest.param(lambda a: a > 0, id="bool"),
    ],
)
def test_points_of_wrong_dtype(make, bad):
    src, tgt, faces = _base()
    with pytest.raises(wm.MeshError, match=_all("source", "dtype|real")):
        make(bad(src), tgt, faces)
    with pytest.raises(wm.MeshError, match=_all("target", "dtype|real")):
        make(src, bad(tgt), faces)


@pytest.mark.parametrize("make", MORPHS)
def test_vertex_counts_differ(make):
    src, tgt, faces = _base()
    with pytest.raises(wm.MeshError, match=_all(r"\b42\b", r"\b41\b", "conform")):
        make(src, tgt[:41], faces)
    with pytest.raises(wm.MeshError, match=_all(r"\b42\b", r"\b43\b", "conform")):
        make(src, np.vstack([tgt, [[0.0, 0.0, 0.0]]]), faces)


@pytest.mark.parametrize("make", MORPHS)
@pytest.mark.parametrize("which", ["source", "target", "faces"])
def test_ragged_lists(make, which):
    src, tgt, faces = (a.tolist() for a in _base())
    arrays = {"source": src, "target": tgt, "faces": faces}
    arrays[which][5] = arrays[which][5][:2]  # one row of two numbers
    with pytest.raises(wm.MeshError, match=_all(which, "shape")):
        make(arrays["source"], arrays["target"], arrays["faces"])


# -- faces --------------------------------------------------------------------------


@pytest.mark.parametrize("make", MORPHS)
@pytest.mark.parametrize("value", [42, 1000, -1, -43], ids=["n", "big", "-1", "-n-1"])
def test_face_index_out_of_range(make, value):
    src, tgt, faces = _base()
    faces = faces.copy()
    faces[13, 2] = value
    with pytest.raises(wm.MeshError, match=_all(r"face 13\b", "out of range", re.escape(str(value)))):
        make(src, tgt, faces)


@pytest.mark.parametrize("make", MORPHS)
def test_face_indices_out_of_range_name_every_face(make):
    src, tgt, faces = _base()
    faces = faces.copy()
    faces[6, 0] = -5
    faces[71, 1] = 99
    with pytest.raises(wm.MeshError, match=_all(r"\b6\b", r"\b71\b", "out of range")):
        make(src, tgt, faces)


@pytest.mark.parametrize("make", MORPHS)
@pytest.mark.parametrize("pair", [(0, 1), (1, 2), (0, 2)])
def test_face_repeats_a_vertex(make, pair):
    src, tgt, faces = _base()
    faces = faces.copy()
    i, k = pair
    faces[37, k] = faces[37, i]
    with pytest.raises(wm.MeshError, match=_all(r"face 37\b", "repeat")):
        make(src, tgt, faces)


@pytest.mark.parametrize("make", MORPHS)
def test_faces_repeating_vertices_name_every_face(make):
    src, tgt, faces = _base()
    faces = faces.copy()
    faces[3] = [7, 7, 7]
    faces[50, 1] = faces[50, 0]
    with pytest.raises(wm.MeshError, match=_all(r"\b3\b", r"\b50\b", "repeat")):
        make(src, tgt, faces)


@pytest.mark.parametrize("make", MORPHS)
@pytest.mark.parametrize("shape", [(80, 4), (80, 2), (240,), (80, 3, 1)])
def test_faces_of_wrong_shape(make, shape):
    src, tgt, _ = _base()
    faces = np.zeros(shape, dtype=np.int64)
    with pytest.raises(wm.MeshError, match=_all("faces", "shape", re.escape(str(shape)))):
        make(src, tgt, faces)


@pytest.mark.parametrize("make", MORPHS)
@pytest.mark.parametrize(
    "convert",
    [
        pytest.param(lambda f: f.astype(np.float64), id="float"),
        pytest.param(lambda f: f.astype(str), id="str"),
        pytest.param(lambda f: f.astype(object), id="object"),
        pytest.param(lambda f: f > 0, id="bool"),
    ],
)
def test_faces_of_wrong_dtype(make, convert):
    src, tgt, faces = _base()
    with pytest.raises(wm.MeshError, match=_all("faces", "integer|dtype")):
        make(src, tgt, convert(faces))


@pytest.mark.parametrize("make", MORPHS)
def test_no_faces(make):
    src, tgt, _ = _base()
    with pytest.raises(wm.MeshError, match="no faces"):
        make(src, tgt, np.empty((0, 3), dtype=np.int64))


@pytest.mark.parametrize("make", MORPHS)
@pytest.mark.parametrize("dtype", [np.int32, np.int64, np.uint32, np.uint64, np.int16])
def test_any_integer_face_dtype_is_accepted(make, dtype):
    src, tgt, faces = _base()
    m = make(src, tgt, faces.astype(dtype))
    np.testing.assert_allclose(m(1.0), tgt, rtol=0, atol=1e-9)


# -- degenerate faces ---------------------------------------------------------------

DEGENERATE = {
    "coincident-corners": [[0.0, 0.0, 3.0], [0.0, 0.0, 3.0], [1.0, 0.0, 3.0]],
    "one-point": [[2.0, 2.0, 2.0], [2.0, 2.0, 2.0], [2.0, 2.0, 2.0]],
    "collinear": [[0.0, 0.0, 3.0], [1.0, 1.0, 3.0], [3.0, 3.0, 3.0]],
    "collinear-middle": [[0.0, 0.0, 3.0], [2.0, 0.0, 3.0], [1.0, 0.0, 3.0]],
    "nearly-collinear": [[0.0, 0.0, 3.0], [1.0, 1e-14, 3.0], [2.0, 0.0, 3.0]],
}
GOOD_TRIANGLE = [[0.0, 0.0, 3.0], [1.0, 0.0, 3.0], [0.0, 1.0, 3.0]]


@pytest.mark.parametrize("make", MORPHS)
@pytest.mark.parametrize("kind", sorted(DEGENERATE))
def test_degenerate_face_in_source(make, kind):
    src, tgt, faces = _with_extra_face(DEGENERATE[kind], np.asarray(GOOD_TRIANGLE) + 5.0)
    with pytest.raises(wm.MeshError, match=_all("source", "zero-area|collinear", r"\b80\b")):
        make(src, tgt, faces)


@pytest.mark.parametrize("make", MORPHS)
@pytest.mark.parametrize("kind", sorted(DEGENERATE))
def test_degenerate_face_in_target(make, kind):
    src, tgt, faces = _with_extra_face(GOOD_TRIANGLE, DEGENERATE[kind])
    with pytest.raises(wm.MeshError, match=_all("target", "zero-area|collinear", r"\b80\b")):
        make(src, tgt, faces)


@pytest.mark.parametrize("make", MORPHS)
def test_degenerate_faces_are_all_named(make):
    # moving one end of an edge onto the other collapses exactly the two faces sharing it
    src, tgt, faces = _base()
    a, b = faces[40, 0], faces[40, 1]
    src[a] = src[b]
    collapsed = np.flatnonzero((faces == a).any(axis=1) & (faces == b).any(axis=1))
    assert collapsed.size == 2
    patterns = [rf"\b{j}\b" for j in collapsed]
    with pytest.raises(wm.MeshError, match=_all("source", "zero-area|collinear", *patterns)):
        make(src, tgt, faces)


@pytest.mark.parametrize("make", MORPHS)
def test_small_but_proper_triangle_is_accepted(make):
    # tiny, thin (1e-4 aspect) faces are fine: only zero-area/collinear ones are errors
    src, tgt, faces = _with_extra_face([[0, 0, 3], [1e-3, 0, 3], [0.5e-3, 1e-7, 3]])
    m = make(src, tgt, faces)
    assert np.isfinite(m.batch([-1.0, 0.5, 2.0])).all() if hasattr(m, "batch") else np.isfinite(m(0.5)).all()
    # (the full system is ill-conditioned by such a face: it is accurate to ~1e-8 here, not 1e-12)
    np.testing.assert_allclose(m(1.0), tgt, rtol=0, atol=1e-6)


# -- anchor -------------------------------------------------------------------------


@pytest.mark.parametrize("make", ARAP_MORPHS)
@pytest.mark.parametrize("anchor", [42, 43, 10**6, -1, -42])
def test_anchor_out_of_range(make, anchor):
    src, tgt, faces = _base()
    with pytest.raises(wm.MeshError, match=_all("anchor", re.escape(str(anchor)), r"\b42\b")):
        make(src, tgt, faces, anchor=anchor)


@pytest.mark.parametrize("make", ARAP_MORPHS)
@pytest.mark.parametrize("anchor", [1.5, "3", None, [0]])
def test_anchor_not_an_index(make, anchor):
    src, tgt, faces = _base()
    with pytest.raises(wm.MeshError, match="anchor"):
        make(src, tgt, faces, anchor=anchor)


@pytest.mark.parametrize("make", ARAP_MORPHS)
@pytest.mark.parametrize("anchor", [0, 41, np.int64(7), np.int32(7), np.uint8(7)])
def test_anchor_in_range_is_accepted(make, anchor):
    src, tgt, faces = _base()
    m = make(src, tgt, faces, anchor=anchor)
    a = int(anchor)
    np.testing.assert_allclose(m(0.3)[a], 0.7 * src[a] + 0.3 * tgt[a], rtol=0, atol=1e-12)


def test_other_bad_options():
    src, tgt, faces = _base()
    with pytest.raises(ValueError, match="system"):
        wm.ARAPMorph(src, tgt, faces, device="cpu", system="dense")
    with pytest.raises(ValueError, match="device"):
        wm.ARAPMorph(src, tgt, faces, device="no-such-device")


# -- t ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def morphs():
    src, tgt, faces = _base()
    return [
        wm.LinearMorph(src, tgt, faces),
        wm.ARAPMorph(src, tgt, faces, device="cpu"),
        wm.ARAPMorph(src, tgt, faces, device="cpu", system="full"),
    ]


@pytest.mark.parametrize("t", [np.nan, np.inf, -np.inf, np.float32("nan"), np.float32("inf"), float("-inf")])
def test_non_finite_t(morphs, t):
    for m in morphs:
        with pytest.raises(ValueError, match="finite"):
            m(t)
        if hasattr(m, "batch"):
            with pytest.raises(ValueError, match=_all("finite", r"\b2\b")):
                m.batch([0.0, 0.5, t, 1.0])
        if hasattr(m, "transforms"):
            with pytest.raises(ValueError, match="finite"):
                m.transforms(t)


@pytest.mark.parametrize("t", [None, 1j, 0.5 + 0j, [0.5], np.array([0.5, 0.6]), object(),
                               "0.5", b"1"],
                         ids=["None", "imag", "complex", "list", "array", "object", "str", "bytes"])
def test_t_that_is_not_a_real_number(morphs, t):
    for m in morphs:
        with pytest.raises((ValueError, TypeError)):
            m(t)


@pytest.mark.parametrize("ts", [[[0.0, 0.5]], ["a", "b"], [0.5j], np.zeros((2, 2))],
                         ids=["nested", "str", "complex", "2d"])
def test_batch_of_bad_times(morphs, ts):
    for m in morphs:
        if hasattr(m, "batch"):
            with pytest.raises((ValueError, TypeError)):
                m.batch(ts)



BEYOND = float(np.nextafter(MAX_ABS_TIME, np.inf))


@pytest.mark.parametrize("t", [BEYOND, -BEYOND, 1e7, 1e307, -1e307, np.finfo(float).max, np.float32(1e30)],
                         ids=["just-beyond", "just-below", "1e7", "1e307", "-1e307", "max", "float32"])
def test_t_beyond_the_accepted_range(morphs, t):
    for m in morphs:
        with pytest.raises(ValueError, match=_all("outside the accepted range", r"\[-1e\+06, 1e\+06\]")):
            m(t)
        if hasattr(m, "batch"):
            with pytest.raises(ValueError, match=_all("accepted range", "position 1")):
                m.batch([0.5, t])
        if hasattr(m, "transforms"):
            with pytest.raises(ValueError, match="accepted range"):
                m.transforms(t)


def _rotation(axis, angle):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


# targets far from the source: turned by nearly pi, grown 1000 times, shrunk 1000 times
FAR_TARGETS = {
    "turned": lambda v: (v * [1.5, 0.7, 1.0]) @ _rotation([1, 2, 3], 3.1).T + 4.0,
    "grown": lambda v: 1e3 * v @ _rotation([0, 0, 1], 1.0).T,
    "shrunk": lambda v: 1e-3 * (v + 0.1 * np.sin(3 * v)),
}


@pytest.mark.parametrize("target", sorted(FAR_TARGETS))
@pytest.mark.parametrize("make", MORPHS)
def test_every_t_in_the_range_gives_a_finite_frame(make, target):
    src, faces = shapes.icosphere(1)
    tgt = FAR_TARGETS[target](src)
    m = make(src, tgt, faces)
    edge = [-MAX_ABS_TIME, float(np.nextafter(-MAX_ABS_TIME, 0)), -0.999e6, 0.999e6,
            float(np.nextafter(MAX_ABS_TIME, 0)), MAX_ABS_TIME]
    frames = np.stack([m(t) for t in edge])
    assert np.isfinite(frames).all()
    if hasattr(m, "batch"):
        assert np.isfinite(m.batch(edge)).all()
    if isinstance(m, wm.LinearMorph):
        expected = src + np.array(edge)[:, None, None] * (tgt - src)
    else:  # the numpy reference, in the seed's full system, with the morph's per-face treatment
        reference = RobustReferenceARAP(src, tgt, faces, m.robust_faces, m.face_weight)
        expected = np.stack([reference(t) for t in edge])
    size = np.abs(expected).max(axis=(1, 2))[:, None, None]
    assert (np.abs(frames - expected) <= 1e-9 * size).all()


@pytest.mark.parametrize("scale", [1e-300, 1e-150, 1e150, 1e300])
def test_degenerate_faces_do_not_depend_on_scale(scale):
    src, tgt, faces = _with_extra_face(GOOD_TRIANGLE, DEGENERATE["nearly-collinear"])
    np.testing.assert_array_equal(mesh_checks.degenerate_faces(scale * src, faces), [])
    np.testing.assert_array_equal(mesh_checks.degenerate_faces(scale * tgt, faces), [80])
    m = wm.LinearMorph(scale * src, scale * src, faces)  # accepted: no false zero-area face
    np.testing.assert_array_equal(m(0.5), scale * src)


def test_linear_frames_at_the_bound_stay_finite_for_huge_coordinates():
    src, faces = shapes.icosphere(1)
    m = wm.LinearMorph(1e295 * src, 2e295 * src, faces)
    for t in (-MAX_ABS_TIME, MAX_ABS_TIME):
        frame = m(t)
        assert np.isfinite(frame).all()
        np.testing.assert_allclose(frame, (1 + t) * 1e295 * src, rtol=1e-12)


# -- naming the meshes ------------------------------------------------------------------


def test_check_pair_names_the_meshes_it_is_told():
    src, tgt, faces = _with_extra_face(GOOD_TRIANGLE, DEGENERATE["collinear"])
    names = ("key 1", "key 2")
    with pytest.raises(wm.MeshError, match=r"^key 2: zero-area, collinear or too thin \(frame condition number above 1e\+12\) face 80$"):
        mesh_checks.check_pair(src, tgt, faces, names=names)
    with pytest.raises(wm.MeshError, match=r"^key 1: zero-area, collinear or too thin \(frame condition number above 1e\+12\) face 80$"):
        mesh_checks.check_pair(tgt, src, faces, names=names)
    src[3, 0] = np.nan
    with pytest.raises(wm.MeshError, match=r"^key 1: NaN or infinite coordinates at vertex 3$"):
        mesh_checks.check_pair(src, tgt, faces, names=names)
    with pytest.raises(wm.MeshError, match=r"^key 1 has 45 vertices but key 2 has 44"):
        mesh_checks.check_pair(tgt, tgt[:-1], faces, names=names)


def test_check_nondegenerate():
    src, tgt, faces = _with_extra_face(DEGENERATE["one-point"], GOOD_TRIANGLE)
    mesh_checks.check_nondegenerate(tgt, faces, "pose 7")  # no error
    with pytest.raises(wm.MeshError, match=r"^pose 7: zero-area, collinear or too thin \(frame condition number above 1e\+12\) face 80$"):
        mesh_checks.check_nondegenerate(src, faces, "pose 7")

# -- inverted faces -----------------------------------------------------------------


def _reference_inverted(src, tgt, faces):
    """Faces with det(Q P^-1) < 0, computed here from the definition (DESIGN.md):
    frame columns b - a, c - a, e - a with e = centroid + (mean edge length) * unit normal."""

    def frames(points):
        a, b, c = (points[faces[:, i]] for i in range(3))
        normal = np.cross(b - a, c - a)
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        w = (np.linalg.norm(b - a, axis=1) + np.linalg.norm(c - b, axis=1) + np.linalg.norm(a - c, axis=1)) / 3
        e = (a + b + c) / 3 + w[:, None] * normal
        return np.stack([b - a, c - a, e - a], axis=2)

    return np.flatnonzero(np.linalg.det(frames(tgt)) * np.linalg.det(frames(src)) < 0)


def _folded_grid():
    """A flat 5x5 grid; in the target, vertex 12 (the centre) is pushed across its
    neighbours so that the faces around it flip over in the plane."""
    x, y = np.meshgrid(np.arange(5.0), np.arange(5.0), indexing="ij")
    src = np.column_stack([x.ravel(), y.ravel(), np.zeros(25)])
    faces = []
    for i in range(4):
        for k in range(4):
            a, b, c, d = 5 * i + k, 5 * (i + 1) + k, 5 * (i + 1) + k + 1, 5 * i + k + 1
            faces += [[a, b, c], [a, c, d]]
    faces = np.array(faces)
    tgt = src.copy()
    tgt[12] = [3.6, 3.4, 0.0]  # past vertex 18 = (3, 3)
    return src, tgt, faces


@pytest.mark.parametrize("case", ["mirror", "folded"])
@pytest.mark.parametrize("system", ["reduced", "full"])
def test_inside_out_faces_warn_and_complete(case, system):
    if case == "mirror":
        src, faces = shapes.icosphere(1)
        src = src + 0.02 * np.cos(5 * src)
        tgt = src * np.array([-1.0, 1.0, 1.0])  # reflected: every face inside out
    else:
        src, tgt, faces = _folded_grid()
    expected = _reference_inverted(src, tgt, faces)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        m = wm.ARAPMorph(src, tgt, faces, device="cpu", system=system)
        frames = m.batch(np.linspace(-0.5, 1.5, 9))
    inverted = [w for w in caught if issubclass(w.category, wm.InvertedFacesWarning)]
    np.testing.assert_array_equal(np.sort(m.inverted_faces), expected)
    if expected.size:
        assert len(inverted) == 1
        assert re.search(rf"\b{expected.size}\b", str(inverted[0].message))
    else:
        assert inverted == []
    assert np.isfinite(frames).all()
    scale = np.ptp(np.vstack([src, tgt]), axis=0).max()
    np.testing.assert_allclose(m(0.0), src, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(m(1.0), tgt, rtol=0, atol=1e-9 * scale)


# -- well-formed input in other forms -----------------------------------------------


@pytest.mark.parametrize("make", MORPHS)
@pytest.mark.parametrize(
    "convert",
    [
        pytest.param(lambda s, t, f: (s.tolist(), t.tolist(), f.tolist()), id="lists"),
        pytest.param(lambda s, t, f: (np.asfortranarray(s), np.asfortranarray(t), np.asfortranarray(f)), id="F-order"),
        pytest.param(lambda s, t, f: (np.hstack([s, s])[:, :3], np.hstack([t, t])[:, :3], f[:, [0, 1, 2]]),
                     id="strided"),
        pytest.param(lambda s, t, f: (s.astype(np.float32).astype(np.float64), t.astype(np.float32),
                                      f.astype(np.int32)), id="float32"),
        pytest.param(lambda s, t, f: (np.round(s * 8).astype(np.int64), np.round(t * 8).astype(np.int32), f),
                     id="int-coordinates"),
    ],
)
def test_other_array_forms_are_accepted(make, convert):
    src, tgt, faces = _base()
    s, t, f = convert(src, tgt, faces)
    expected_src, expected_tgt = np.asarray(s, dtype=np.float64), np.asarray(t, dtype=np.float64)
    m = make(s, t, f)
    np.testing.assert_allclose(m(0.0), expected_src, rtol=0, atol=1e-9 * 8)
    np.testing.assert_allclose(m(1.0), expected_tgt, rtol=0, atol=1e-9 * 8)
    assert np.isfinite(m(0.5)).all()


@pytest.mark.parametrize("make", [
    pytest.param(wm.LinearMorph, id="linear"),
    *MORPHS[1:3],
])
def test_inputs_are_copied(make):
    # a morph is fixed when it is made: changing the caller's arrays afterwards changes no frame
    src, tgt, faces = _base()
    m = make(src, tgt, faces)
    before = [m(t) for t in (0.0, 0.5, 1.0)]
    src[:] = 0.0
    tgt[:] = 7.0
    faces[:] = 0
    after = [m(t) for t in (0.0, 0.5, 1.0)]
    for a, b in zip(before, after):
        np.testing.assert_array_equal(b, a)


@pytest.mark.parametrize("make", MORPHS)
def test_inputs_are_not_modified(make):
    src, tgt, faces = _base()
    copies = src.copy(), tgt.copy(), faces.copy()
    m = make(src, tgt, faces)
    m(0.5)
    if hasattr(m, "batch"):
        m.batch([0.2, 1.5])
    for a, b in zip((src, tgt, faces), copies):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("t", [0.25, 1, np.float64(0.75), -MAX_ABS_TIME, MAX_ABS_TIME, 0])
def test_check_time_takes_plain_numbers_in_range_as_floats(t):
    value = check_time(t)
    assert type(value) is float and value == float(t)


@pytest.mark.parametrize("t", [float("nan"), np.float64("nan"), float("inf"), -float("inf"), np.float64("-inf"),
                               np.nextafter(MAX_ABS_TIME, np.inf), -2 * MAX_ABS_TIME, 10**400, True, np.bool_(False)])
def test_check_time_still_refuses_what_its_fast_path_lets_by(t):
    with pytest.raises(ValueError):
        check_time(t)


def test_check_out_returns_a_fitting_array_itself_and_refuses_near_misses():
    out = np.empty((4, 3))
    assert check_out(out, (4, 3)) is out
    for bad in (np.empty((4, 3), dtype=">f8"), np.empty((3, 4)).T, np.empty((4, 3), dtype=np.float32),
                np.empty((4, 4))[:, :3], np.empty((3, 3))):
        with pytest.raises(ValueError, match="out does not fit"):
            check_out(bad, (4, 3))
    frozen = np.empty((4, 3))
    frozen.flags.writeable = False
    with pytest.raises(ValueError, match="read-only"):
        check_out(frozen, (4, 3))
