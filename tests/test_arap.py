"""ARAP morph on the CPU backend against independent expectations: closed
forms (endpoints, rigid motions, uniform scaling), the numpy reference, the
two systems, batch vs single frames, components and unused vertices."""

import fractions
import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import warpmorph as wm
from warpmorph import shapes
from warpmorph.io import datasets
from warpmorph.reference import ReferenceARAP

# The seed's method exactly (short arcs, no robust treatment): what ReferenceARAP builds
_plain = {"consistent_rotations": False, "robust": False}

AREA_WEIGHTED = [False, True]

TIMES = [0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0]
EXTRAPOLATED = [-1.0, -0.3, 1.4, 2.0]


def extrapolated_times(factor):
    """The times of EXTRAPOLATED at which a uniform stretch ``factor`` still blends to a
    clearly positive ``(1-t) + t factor`` (at least half its value at the nearer end):
    how far past that an extrapolated face may be kept from collapsing is the
    library's choice, not a closed form."""
    return [t for t in EXTRAPOLATED if (1 - t) + t * factor >= 0.5 * (1.0 if t < 0 else factor)]


def arap(src, tgt, faces, **kw):
    return wm.ARAPMorph(src, tgt, faces, device="cpu", **kw)


def scale_of(*arrays):
    """Size of the scene: the largest bounding-box extent (tolerances are relative to it)."""
    pts = np.vstack(arrays)
    return float(np.ptp(pts, axis=0).max())


def assert_close(actual, expected, rel, scale):
    np.testing.assert_allclose(actual, expected, rtol=0, atol=rel * scale)


def edges(faces):
    e = np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0)


def edge_lengths(points, e):
    return np.linalg.norm(points[e[:, 1]] - points[e[:, 0]], axis=1)


def lerp(p, q, t):
    return (1 - t) * p + t * q


# -- meshes --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def bent_bar():
    src, faces = shapes.bar(10, 2, 2)  # 90 vertices, 176 faces
    tgt = shapes.bend(shapes.twist(src, 0.8), 1.5)
    return src, tgt, faces


@pytest.fixture(scope="module")
def sphere():
    src, faces = shapes.icosphere(1)  # 42 vertices, 80 faces
    tgt = src * np.array([1.3, 0.8, 1.0]) + 0.1 * np.sin(3.0 * src[:, [1, 2, 0]])
    return src, tgt, faces


@pytest.fixture(scope="module")
def bar_morphs(bent_bar):
    src, tgt, faces = bent_bar
    return {
        "reduced": arap(src, tgt, faces, anchor=7, **_plain),
        "full": arap(src, tgt, faces, anchor=7, system="full", **_plain),
        "ref-full": ReferenceARAP(src, tgt, faces, anchor=7),
        "ref-reduced": ReferenceARAP(src, tgt, faces, anchor=7, system="reduced"),
    }


# -- endpoints -----------------------------------------------------------------------


@pytest.mark.parametrize("system", ["reduced", "full"])
@pytest.mark.parametrize("area_weighted", AREA_WEIGHTED)
@pytest.mark.parametrize("mesh", ["bent_bar", "sphere"])
def test_endpoints_are_the_inputs(mesh, system, area_weighted, request):
    src, tgt, faces = request.getfixturevalue(mesh)
    m = arap(src, tgt, faces, anchor=3, system=system, area_weighted=area_weighted)
    s = scale_of(src, tgt)
    assert_close(m(0.0), src, 1e-9, s)
    assert_close(m(1.0), tgt, 1e-9, s)
    assert_close(m(0), src, 1e-9, s)
    assert_close(m(1), tgt, 1e-9, s)


def test_linear_morph(sphere):
    src, tgt, faces = sphere
    m = wm.LinearMorph(src, tgt, faces)
    s = scale_of(src, tgt)
    np.testing.assert_array_equal(m(0.0), src)
    assert_close(m(1.0), tgt, 1e-12, s)
    for t in TIMES + EXTRAPOLATED:
        assert_close(m(t), lerp(src, tgt, t), 1e-12, s)
    assert_close(m.batch(TIMES), np.stack([m(t) for t in TIMES]), 1e-15, s)


# -- closed forms --------------------------------------------------------------------

ROTATIONS = [
    (0.0, [0, 0, 1]),
    (30.0, [1, 0, 0]),
    (90.0, [0, 1, 0]),
    (135.0, [1, 2, 3]),
    (170.0, [-2, 1, 0.5]),
]


def similarity_frame(src, anchor_src, anchor_tgt, rotvec, s, t):
    """Closed form for target = s R source + c: every face has A = s R, so the frame
    at t is (1 - t + t s) R(t theta) about the anchor, which follows its linear path."""
    k = (1 - t) + t * s
    return k * Rotation.from_rotvec(t * rotvec).apply(src - anchor_src) + lerp(anchor_src, anchor_tgt, t)


@pytest.mark.parametrize("system", ["reduced", "full"])
@pytest.mark.parametrize("degrees, axis", ROTATIONS)
@pytest.mark.parametrize("mesh", ["bent_bar", "sphere"])
def test_rigid_motion(mesh, degrees, axis, system, request):
    src, _, faces = request.getfixturevalue(mesh)
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    rotvec = np.radians(degrees) * axis
    tgt = Rotation.from_rotvec(rotvec).apply(src) + np.array([3.0, -7.0, 0.5])
    anchor = 5
    m = arap(src, tgt, faces, anchor=anchor, system=system)
    e = edges(faces)
    l0 = edge_lengths(src, e)
    s = scale_of(src, tgt)
    ts = TIMES + EXTRAPOLATED
    frames = m.batch(ts)
    for t, frame in zip(ts, frames):
        assert_close(frame, similarity_frame(src, src[anchor], tgt[anchor], rotvec, 1.0, t), 1e-9, s)
        np.testing.assert_allclose(edge_lengths(frame, e), l0, rtol=1e-8, atol=0)


@pytest.mark.parametrize("system", ["reduced", "full"])
@pytest.mark.parametrize("factor", [0.25, 0.9, 1.0, 1.5, 4.0])
@pytest.mark.parametrize("mesh", ["bent_bar", "sphere"])
def test_uniform_scaling(mesh, factor, system, request):
    src, _, faces = request.getfixturevalue(mesh)
    center = np.array([0.3, -1.0, 2.0])
    tgt = factor * (src - center) + center + np.array([1.0, 2.0, -0.5])
    anchor = 11
    m = arap(src, tgt, faces, anchor=anchor, system=system)
    s = scale_of(src, tgt)
    for t in TIMES + extrapolated_times(factor):
        k = (1 - t) + t * factor
        expected = k * (src - src[anchor]) + lerp(src[anchor], tgt[anchor], t)
        assert_close(m(t), expected, 1e-9, s)


@pytest.mark.parametrize("factor", [0.5, 2.0])
@pytest.mark.parametrize("degrees, axis", ROTATIONS[1:])
def test_similarity(sphere, degrees, axis, factor):
    src, _, faces = sphere
    rotvec = np.radians(degrees) * np.asarray(axis, float) / np.linalg.norm(axis)
    tgt = factor * Rotation.from_rotvec(rotvec).apply(src) + np.array([-2.0, 0.0, 1.0])
    m = arap(src, tgt, faces)
    s = scale_of(src, tgt)
    ts = TIMES + extrapolated_times(factor)
    for t, frame in zip(ts, m.batch(ts)):
        assert_close(frame, similarity_frame(src, src[0], tgt[0], rotvec, factor, t), 1e-9, s)


def test_per_face_transforms_of_a_rigid_motion(sphere):
    src, _, faces = sphere
    rotvec = np.radians(120.0) * np.array([0.0, 0.0, 1.0])
    tgt = Rotation.from_rotvec(rotvec).apply(src)
    m = arap(src, tgt, faces)
    np.testing.assert_allclose(m.rotation_angles, np.radians(120.0), atol=1e-12)
    for t in (0.0, 0.5, 1.0, 1.5):
        expected = Rotation.from_rotvec(t * rotvec).as_matrix()
        np.testing.assert_allclose(m.transforms(t), np.broadcast_to(expected, (80, 3, 3)), atol=1e-12)


# -- reference, systems, batch -------------------------------------------------------


def test_horse():
    """The one big mesh (8431 vertices): the built-in gallop pair against the reference."""
    src, tgt, faces = datasets.horse_pair("gallop-0001", "gallop-0012")
    s = scale_of(src, tgt)
    m = arap(src, tgt, faces, **_plain)
    ref = ReferenceARAP(src, tgt, faces)
    ts = [0.0, 0.25, 0.5, 0.75, 1.0]  # (some horse faces stretch 0.25x..165x: no extrapolation here)
    frames = m.batch(ts)
    assert_close(frames[0], src, 1e-9, s)
    assert_close(frames[-1], tgt, 1e-9, s)
    for t, frame in zip(ts, frames):
        assert_close(frame, ref(t), 1e-9, s)
    assert_close(m(0.5), frames[2], 1e-13, s)


@pytest.mark.parametrize("name", ["reduced", "full", "ref-reduced"])
def test_bent_bar_matches_reference(bent_bar, bar_morphs, name):
    s = scale_of(*bent_bar[:2])
    ref = bar_morphs["ref-full"]
    m = bar_morphs[name]
    for t in TIMES + EXTRAPOLATED:
        assert_close(m(t), ref(t), 1e-9, s)


@pytest.mark.parametrize("area_weighted", AREA_WEIGHTED)
@pytest.mark.parametrize("anchor", [0, 50])
def test_bent_bar_matches_reference_options(bent_bar, anchor, area_weighted):
    src, tgt, faces = bent_bar
    s = scale_of(src, tgt)
    ref = ReferenceARAP(src, tgt, faces, anchor=anchor, area_weighted=area_weighted)
    for system in ("reduced", "full"):
        m = arap(src, tgt, faces, anchor=anchor, system=system, area_weighted=area_weighted, **_plain)
        for t in (0.2, 0.5, 0.8, 1.3):
            assert_close(m(t), ref(t), 1e-9, s)


def test_bent_bar_transforms_match_reference(bar_morphs):
    for t in (0.0, 0.3, 1.0, 1.6):
        np.testing.assert_allclose(bar_morphs["reduced"].transforms(t), bar_morphs["ref-full"].transforms(t),
                                   rtol=0, atol=1e-12)


def test_full_and_reduced_agree(bent_bar, bar_morphs):
    s = scale_of(*bent_bar[:2])
    ts = TIMES + EXTRAPOLATED
    assert_close(bar_morphs["full"].batch(ts), bar_morphs["reduced"].batch(ts), 1e-9, s)


@pytest.mark.parametrize("name", ["reduced", "full"])
def test_batch_equals_single(bent_bar, bar_morphs, name):
    m = bar_morphs[name]
    s = scale_of(*bent_bar[:2])
    ts = [0.5, 0.0, 1.0, 0.5, -0.7, 0.31, 2.5, 0.99]
    frames = m.batch(ts)
    assert frames.shape == (len(ts),) + bent_bar[0].shape
    assert frames.dtype == np.float64
    for t, frame in zip(ts, frames):
        assert_close(frame, m(t), 1e-13, s)
    # every container of times gives the same frames; a 1-long batch and a scalar too
    assert_close(m.batch(np.array(ts)), frames, 1e-13, s)
    assert_close(m.batch(tuple(ts)), frames, 1e-13, s)
    assert_close(m.batch([0.31])[0], m(0.31), 1e-13, s)
    assert_close(m.batch(0.31)[0], m(0.31), 1e-13, s)
    assert m.batch([]).shape == (0,) + bent_bar[0].shape


@pytest.mark.parametrize("name", ["reduced", "full"])
def test_long_batches_equal_single(bent_bar, bar_morphs, name):
    # long enough to be worked through in several chunks, with a short last one;
    # batches of other lengths in between reuse whatever buffers the first made
    m = bar_morphs[name]
    s = scale_of(*bent_bar[:2])
    rng = np.random.default_rng(3)
    singles = {}
    for k in (37, 5, 16, 17, 2, 33):
        ts = rng.uniform(-0.5, 1.5, k)
        frames = m.batch(ts)
        assert frames.shape == (k,) + bent_bar[0].shape
        for t, frame in zip(ts, frames):
            if t not in singles:
                singles[t] = m(t)
            assert_close(frame, singles[t], 1e-13, s)


def test_frames_are_new_arrays(bar_morphs):
    m = bar_morphs["reduced"]
    a = m(0.5)
    before = a.copy()
    m(0.7)
    m.batch([0.1, 0.2])
    np.testing.assert_array_equal(a, before)
    a[:] = 0.0
    np.testing.assert_array_equal(m(0.5), before)
    b = m.batch([0.1, 0.9])
    c = m.batch([0.1, 0.9])
    assert not np.shares_memory(b, c)


# -- any finite t --------------------------------------------------------------------


@pytest.mark.parametrize(
    "t",
    [0, 1, np.float32(0.25), np.float64(0.25), np.int64(1), np.array(0.25), fractions.Fraction(1, 4), 0.25],
    ids=["int0", "int1", "float32", "float64", "np-int", "0d-array", "fraction", "float"],
)
def test_any_real_t_is_accepted(bar_morphs, t):
    for m in bar_morphs.values():
        assert_close(m(t), m(float(t)), 0.0, 1.0)


@pytest.mark.parametrize("t", [-1e6, -50.0, -3.0, 5.0, 100.0, 1e6])
def test_extrapolation_is_finite(bar_morphs, t):
    for name in ("reduced", "full"):
        frame = bar_morphs[name](t)
        assert np.isfinite(frame).all()
        assert np.isfinite(bar_morphs[name].batch([t, 0.5])).all()


# -- anchors, components, unused vertices --------------------------------------------


def test_anchor_follows_linear_path_exactly(bent_bar, bar_morphs):
    src, tgt, _ = bent_bar
    for name in ("reduced", "full"):
        m = bar_morphs[name]
        assert list(m.anchors) == [7]
        for t in TIMES + EXTRAPOLATED:
            np.testing.assert_array_equal(m(t)[7], (1 - t) * src[7] + t * tgt[7])


def test_anchor_choice_only_translates(bent_bar, bar_morphs):
    src, tgt, faces = bent_bar
    s = scale_of(src, tgt)
    other = arap(src, tgt, faces, anchor=60)
    for t in (0.3, 0.6, 1.2):
        a = bar_morphs["reduced"](t)
        shift = lerp(src[60], tgt[60], t) - a[60]
        assert_close(other(t), a + shift, 1e-9, s)


def _two_copies(sphere, bent_bar, permute):
    """A sphere and a bent bar, far apart, as one mesh; vertices optionally interleaved."""
    s_src, s_tgt, s_faces = sphere
    b_src, b_tgt, b_faces = bent_bar
    offset = np.array([30.0, 0.0, 0.0])
    n1 = s_src.shape[0]
    src = np.vstack([s_src, b_src + offset])
    tgt = np.vstack([s_tgt, b_tgt - offset])
    faces = np.vstack([s_faces, b_faces + n1])
    part = np.repeat([0, 1], [n1, b_src.shape[0]])
    if permute:
        perm = np.random.default_rng(4).permutation(src.shape[0])  # new vertex i is old perm[i]
        inv = np.argsort(perm)
        src, tgt, faces, part = src[perm], tgt[perm], inv[faces], part[perm]
        faces = faces[np.random.default_rng(5).permutation(faces.shape[0])]
    return src, tgt, faces, part


@pytest.mark.parametrize("system", ["reduced", "full"])
@pytest.mark.parametrize("permute", [False, True], ids=["blocks", "interleaved"])
@pytest.mark.parametrize("anchor_part", [0, 1])
def test_disjoint_pieces_morph_like_each_alone(sphere, bent_bar, permute, anchor_part, system):
    src, tgt, faces, part = _two_copies(sphere, bent_bar, permute)
    anchor = int(np.flatnonzero(part == anchor_part)[3])
    m = arap(src, tgt, faces, anchor=anchor, system=system)
    assert m.n_components == 2
    anchors = np.asarray(m.anchors)
    assert sorted(part[anchors]) == [0, 1]
    # documented choice: the given anchor for its own piece, the lowest vertex for the other
    other = 1 - anchor_part
    assert anchor in anchors
    assert int(anchors[part[anchors] == other][0]) == int(np.flatnonzero(part == other)[0])

    s = scale_of(src, tgt)
    ts = [0.0, 0.4, 1.0, 1.6]
    frames = m.batch(ts)
    for piece in (0, 1):
        members = np.flatnonzero(part == piece)
        local = np.full(src.shape[0], -1)
        local[members] = np.arange(members.size)
        piece_faces = local[faces[(part[faces] == piece).all(axis=1)]]
        piece_anchor = int(local[anchors[part[anchors] == piece][0]])
        alone = arap(src[members], tgt[members], piece_faces, anchor=piece_anchor, system=system)
        for t, frame in zip(ts, frames):
            assert_close(frame[members], alone(t), 1e-9, s)
    for a in anchors:
        for t, frame in zip(ts, frames):
            np.testing.assert_array_equal(frame[a], (1 - t) * src[a] + t * tgt[a])


def test_two_identical_copies(sphere):
    # two copies of one mesh doing the same motion, at different places: same shape in each
    src, tgt, faces = sphere
    n = src.shape[0]
    shift = np.array([0.0, 10.0, 0.0])
    both = arap(np.vstack([src, src + shift]), np.vstack([tgt, tgt + 2 * shift]), np.vstack([faces, faces + n]))
    one = arap(src, tgt, faces)
    s = scale_of(src, tgt)
    for t in (0.3, 0.7):
        frame = both(t)
        assert_close(frame[:n], one(t), 1e-9, s)
        assert_close(frame[n:], one(t) + (1 + t) * shift, 1e-9, s)


def test_disjoint_pieces_match_reference(sphere, bent_bar):
    src, tgt, faces, _ = _two_copies(sphere, bent_bar, permute=True)
    s = scale_of(src, tgt)
    for anchor in (0, 77):
        ref = ReferenceARAP(src, tgt, faces, anchor=anchor)
        m = arap(src, tgt, faces, anchor=anchor, **_plain)
        for t in (0.25, 0.8):
            assert_close(m(t), ref(t), 1e-9, s)


def _with_unused(sphere):
    """The sphere with unused vertices inserted at 0, in the middle and at the end."""
    src, tgt, faces = sphere
    n = src.shape[0]
    rng = np.random.default_rng(1)
    unused = np.array([0, 20, n + 2])
    total = n + unused.size
    used = np.setdiff1d(np.arange(total), unused)
    new_src = rng.normal(size=(total, 3)) * 5
    new_tgt = rng.normal(size=(total, 3)) * 5
    new_src[used], new_tgt[used] = src, tgt
    return new_src, new_tgt, used[faces], used, unused


@pytest.mark.parametrize("system", ["reduced", "full"])
def test_unused_vertices_follow_linear_path_exactly(sphere, system):
    src, tgt, faces, used, unused = _with_unused(sphere)
    m = arap(src, tgt, faces, anchor=5, system=system)
    ts = [0.0, 0.1, 1 / 3, 0.5, 0.77, 1.0, -0.4, 1.9]
    for t in ts:
        np.testing.assert_array_equal(m(t)[unused], (1 - t) * src[unused] + t * tgt[unused])
    for t, frame in zip(ts, m.batch(ts)):
        np.testing.assert_array_equal(frame[unused], (1 - t) * src[unused] + t * tgt[unused])
    # and they change nothing for the others
    alone = arap(src[used], tgt[used], np.searchsorted(used, faces), anchor=int(np.searchsorted(used, 5)),
                 system=system)
    s = scale_of(src[used], tgt[used])
    for t in ts:
        assert_close(m(t)[used], alone(t), 1e-12, s)


def test_unused_anchor_falls_back_to_lowest_vertex(sphere):
    src, tgt, faces, used, unused = _with_unused(sphere)
    m = arap(src, tgt, faces, anchor=0)  # vertex 0 is used by no face
    assert list(m.anchors) == [used[0]]
    ref = ReferenceARAP(src, tgt, faces, anchor=0)
    s = scale_of(src[used], tgt[used])
    for t in (0.3, 0.6):
        frame = m(t)
        np.testing.assert_array_equal(frame[0], (1 - t) * src[0] + t * tgt[0])
        np.testing.assert_array_equal(frame[used[0]], (1 - t) * src[used[0]] + t * tgt[used[0]])
        assert_close(frame, ref(t), 1e-9, max(s, scale_of(src, tgt)))


@pytest.mark.parametrize("unit", [1e-20, 1e-6, 1e-3, 1e3, 1e6, 1e20])
def test_units_do_not_matter(sphere, unit):
    # the same meshes in other units (nm ... km and beyond) morph to the same frames, scaled
    src, tgt, faces = sphere
    ts = [0.0, 0.3, 0.8, 1.0]
    base = arap(src, tgt, faces).batch(ts)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning either
        scaled = arap(unit * src, unit * tgt, faces).batch(ts)
    assert_close(scaled / unit, base, 1e-12, scale_of(src, tgt))


def test_single_triangle():
    src = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    rotvec = np.radians(100.0) * np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    tgt = 2.0 * Rotation.from_rotvec(rotvec).apply(src) + 1.0
    for system in ("reduced", "full"):
        m = arap(src, tgt, [[0, 1, 2]], system=system)
        for t in (0.0, 0.5, 1.0, 1.5):
            assert_close(m(t), similarity_frame(src, src[0], tgt[0], rotvec, 2.0, t), 1e-12, 3.0)


def test_isometric_bend_keeps_edge_lengths_better_than_linear(bent_bar, bar_morphs):
    # a sanity check of the method, not a closed form: the bend is near-isometric
    src, tgt, faces = bent_bar
    e = edges(faces)
    l0, l1 = edge_lengths(src, e), edge_lengths(tgt, e)
    expected = 0.5 * (l0 + l1)
    arap_err = np.abs(edge_lengths(bar_morphs["reduced"](0.5), e) - expected) / expected
    linear_err = np.abs(edge_lengths(lerp(src, tgt, 0.5), e) - expected) / expected
    assert arap_err.max() < 0.5 * linear_err.max()


def test_extra_vertices_match_the_definition(sphere):
    # centroid + mean edge length * unit normal, from the reference's numpy code
    from warpmorph.arap import extra_vertices
    from warpmorph.reference import extra_vertices as reference_extra_vertices

    src, tgt, faces = sphere
    np.testing.assert_allclose(extra_vertices(src, faces, device="cpu"), reference_extra_vertices(src, faces),
                               rtol=0, atol=1e-14)
    # a right triangle in the xy plane: its extra vertex sits above the centroid by the mean edge length
    tri = np.array([[0.0, 0, 0], [3, 0, 0], [0, 4, 0]])
    expected = np.array([[1.0, 4 / 3, (3 + 4 + 5) / 3]])
    np.testing.assert_allclose(extra_vertices(tri, [[0, 1, 2]], device="cpu"), expected, rtol=0, atol=1e-14)


@pytest.mark.parametrize("t", [-4.0, 2.5, 6.0])
def test_extrapolation_clamps_the_stretch_and_keeps_faces_oriented(sphere, t):
    # target = source shrunk to half: (1-t) + t/2 passes through zero at t = 2, where a plain
    # blend would turn every face inside out; the floor keeps each principal stretch at or above
    # 0.1 of its value at the nearer end, so for t >= 2 the frame is the source scaled by 0.05
    src, _, faces = sphere
    tgt = 0.5 * src
    m = wm.ARAPMorph(src, tgt, faces, device="cpu", anchor=0)
    frame = m(t)
    scale = max((1 - t) + t * 0.5, 0.1 * (0.5 if t > 1 else 1.0))
    anchor_path = (1 - t) * src[0] + t * tgt[0]
    np.testing.assert_allclose(frame, anchor_path + scale * (src - src[0]), rtol=0, atol=1e-9)

    def normals(points):
        a, b, c = (points[faces[:, i]] for i in range(3))
        return np.cross(b - a, c - a)

    assert (np.einsum("ij,ij->i", normals(frame), normals(src)) > 0).all()
