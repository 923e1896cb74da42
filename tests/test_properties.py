"""Property-based tests (hypothesis) on random small meshes and motions.

Meshes: perturbed icosphere(1) (42 vertices) or bar(3, 2, 2) (34 vertices).
Motions: a rigid motion (rotation up to 170 degrees), a similarity (rigid
plus uniform scale), or a smooth deformation (anisotropic scale plus a few
sine waves, its Jacobian kept well away from singular) followed by a rigid
motion. Only invariants that the method really has are tested:

* t = 0 and t = 1 give the inputs; a rigid motion or similarity gives its
  closed form (every face has the same A = s R);
* Warp == the numpy reference; full == reduced; batch == single;
* translating the target by c moves frame(t) by t c (the source: (1 - t) c);
  changing the anchor only translates the frame;
* rotating, mirroring and scaling both meshes about any point does the same
  to the frames (A_j -> Q A_j Q^T);
* renumbering vertices, reordering faces, rotating a face's corners or
  reversing its orientation changes nothing (each face's A is a property of
  the triangle, and B_j ranges over the same maps);
* separate pieces morph like each alone; unused vertices are exactly linear.

Not invariants (so not tested): time reversal (source <-> target, t <->
1 - t), equivariance under a rotation of the target alone, edge lengths or
volume for non-rigid motions, frames lying between source and target.
"""

import inspect
from dataclasses import dataclass

import numpy as np
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.spatial.transform import Rotation

import warpmorph as wm
from warpmorph import shapes
from warpmorph.reference import ReferenceARAP

_plain = {"consistent_rotations": False} if "consistent_rotations" in inspect.signature(wm.ARAPMorph).parameters else {}

FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
# properties that test_arap.py also checks on fixed meshes (endpoints, full == reduced, batch ==
# single, anchor, pieces, unused vertices, extreme t): fewer random examples each run
COVERED = settings(FAST, max_examples=10)
# closed forms and equivariances that test_arap.py / test_conditioning.py also check on fixed rotations,
# scales and shifts: fewer random examples than the comparisons with the reference
CLOSED_FORM = settings(FAST, max_examples=15)

BASES = {
    "icosphere1": shapes.icosphere(1),  # 42 vertices, 80 faces, edges ~0.6
    "bar322": shapes.bar(3, 2, 2, length=3.0),  # 34 vertices, 64 faces, edges >= 0.5
}


def arap(src, tgt, faces, **kw):
    return wm.ARAPMorph(src, tgt, faces, device="cpu", **kw)


def scale_of(*arrays):
    return float(np.ptp(np.vstack(arrays), axis=0).max())


def assert_close(actual, expected, rel, scale):
    np.testing.assert_allclose(actual, expected, rtol=0, atol=rel * scale)


def lerp(p, q, t):
    return (1 - t) * p + t * q


def edge_index(faces):
    e = np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0)


def edge_lengths(points, e):
    return np.linalg.norm(points[e[:, 1]] - points[e[:, 0]], axis=1)


# -- strategies ----------------------------------------------------------------------

seeds = st.integers(0, 2**32 - 1)


def vectors(bound):
    return st.tuples(*[st.floats(-bound, bound)] * 3).map(np.array)


@st.composite
def rotation_vectors(draw, max_degrees):
    polar = draw(st.floats(0.0, np.pi))
    azimuth = draw(st.floats(0.0, 2 * np.pi))
    axis = np.array([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)])
    return np.radians(draw(st.floats(0.0, max_degrees))) * axis


@st.composite
def source_meshes(draw):
    v, f = BASES[draw(st.sampled_from(sorted(BASES)))]
    rng = np.random.default_rng(draw(seeds))
    # vertex moves <= 0.05, a tenth of the shortest edge: no face degenerates
    v = v + draw(st.floats(0.0, 0.05)) * rng.uniform(-1.0, 1.0, v.shape)
    return v, f.astype(np.int64)


def smooth_deformation(v, seed, strength):
    """Anisotropic scale (0.7..1.4) plus three sine waves; the waves' Jacobian has
    norm <= 0.45 * strength < 0.7, so the map stays a diffeomorphism."""
    rng = np.random.default_rng(seed)
    freq = rng.uniform(0.5, 3.0)
    out = v * rng.uniform(0.7, 1.4, 3)
    for _ in range(3):
        omega = rng.normal(size=3)
        omega *= freq / np.linalg.norm(omega)
        a = rng.normal(size=3)
        a *= strength * 0.15 / freq / np.linalg.norm(a)
        out = out + a * np.sin(v @ omega + rng.uniform(0, 2 * np.pi))[:, None]
    return out


@dataclass
class Pair:
    src: np.ndarray
    tgt: np.ndarray
    faces: np.ndarray
    kind: str
    rotvec: np.ndarray
    factor: float

    @property
    def n(self):
        return self.src.shape[0]

    @property
    def scale(self):
        return scale_of(self.src, self.tgt)


@st.composite
def pairs(draw, kinds=("rigid", "similarity", "smooth")):
    src, faces = draw(source_meshes())
    kind = draw(st.sampled_from(kinds))
    # smooth deformations turn faces by up to ~50 degrees on their own: keep the total well below 180
    rotvec = draw(rotation_vectors(170.0 if kind != "smooth" else 110.0))
    shift = draw(vectors(10.0))
    if kind == "smooth":
        base = smooth_deformation(src, draw(seeds), draw(st.floats(0.0, 1.0)))
        factor = draw(st.floats(0.5, 2.0))
    else:
        base = src
        factor = 1.0 if kind == "rigid" else draw(st.floats(0.25, 4.0))
    tgt = factor * Rotation.from_rotvec(rotvec).apply(base) + shift
    return Pair(src, tgt, faces, kind, rotvec, factor)


anchors = st.integers(0, 10**6)  # taken modulo the vertex count
unit_times = st.floats(0.0, 1.0)
times = st.floats(-2.0, 3.0)


# -- closed forms --------------------------------------------------------------------


@CLOSED_FORM
@given(pairs(kinds=("rigid",)), anchors, st.lists(times, min_size=1, max_size=4), st.sampled_from(["reduced", "full"]))
def test_rigid_motion_gives_rigid_frames(p, anchor, ts, system):
    a = anchor % p.n
    m = arap(p.src, p.tgt, p.faces, anchor=a, system=system)
    e = edge_index(p.faces)
    for t, frame in zip(ts, m.batch(ts)):
        expected = Rotation.from_rotvec(t * p.rotvec).apply(p.src - p.src[a]) + lerp(p.src[a], p.tgt[a], t)
        assert_close(frame, expected, 1e-9, p.scale)
        np.testing.assert_allclose(edge_lengths(frame, e), edge_lengths(p.src, e), rtol=1e-8, atol=0)


@CLOSED_FORM
@given(pairs(kinds=("similarity",)), anchors, times)
def test_similarity_gives_scaled_rigid_frames(p, anchor, t):
    k = (1 - t) + t * p.factor
    # past the ends, only where the blend stays clearly positive (how an extrapolated
    # face is kept from collapsing through zero is the library's choice)
    if not 0.0 <= t <= 1.0 and k < 0.5 * (1.0 if t < 0 else p.factor):
        t = min(max(t, 0.0), 1.0)
        k = (1 - t) + t * p.factor
    a = anchor % p.n
    frame = arap(p.src, p.tgt, p.faces, anchor=a)(t)
    expected = k * Rotation.from_rotvec(t * p.rotvec).apply(p.src - p.src[a]) + lerp(p.src[a], p.tgt[a], t)
    assert_close(frame, expected, 1e-9, p.scale)


@COVERED
@given(pairs(), anchors, st.sampled_from(["reduced", "full"]))
def test_endpoints_are_the_inputs(p, anchor, system):
    m = arap(p.src, p.tgt, p.faces, anchor=anchor % p.n, system=system)
    start, end = m.batch([0.0, 1.0])
    assert_close(start, p.src, 1e-9, p.scale)
    assert_close(end, p.tgt, 1e-9, p.scale)
    assert_close(m(0.0), p.src, 1e-9, p.scale)
    assert_close(m(1.0), p.tgt, 1e-9, p.scale)


# -- implementations against each other ---------------------------------------------


@FAST
@given(pairs(), anchors, st.sampled_from(["reduced", "full"]), st.lists(unit_times, min_size=1, max_size=3))
def test_warp_matches_reference(p, anchor, system, ts):
    a = anchor % p.n
    m = arap(p.src, p.tgt, p.faces, anchor=a, system=system, **_plain)
    ref = ReferenceARAP(p.src, p.tgt, p.faces, anchor=a)
    for t, frame in zip(ts, m.batch(ts)):
        assert_close(frame, ref(t), 1e-9, p.scale)


@COVERED
@given(pairs(), anchors, st.lists(times, min_size=1, max_size=3))
def test_full_matches_reduced(p, anchor, ts):
    a = anchor % p.n
    reduced = arap(p.src, p.tgt, p.faces, anchor=a).batch(ts)
    full = arap(p.src, p.tgt, p.faces, anchor=a, system="full").batch(ts)
    assert_close(full, reduced, 1e-9, p.scale)


@COVERED
@given(pairs(), st.lists(times, min_size=1, max_size=40), st.sampled_from(["reduced", "full"]))
def test_batch_equals_single(p, ts, system):
    m = arap(p.src, p.tgt, p.faces, system=system)
    frames = m.batch(ts)
    assert frames.shape == (len(ts), p.n, 3)
    for t, frame in zip(ts, frames):
        assert_close(frame, m(t), 1e-13, p.scale)


@COVERED
@given(pairs(), st.floats(-1e6, 1e6))
def test_any_finite_t_gives_finite_frames(p, t):
    m = arap(p.src, p.tgt, p.faces)
    assert np.isfinite(m(t)).all()


# -- equivariances -------------------------------------------------------------------


@CLOSED_FORM
@given(pairs(), vectors(20.0), vectors(20.0), st.lists(times, min_size=1, max_size=3))
def test_translations(p, c_src, c_tgt, ts):
    base = arap(p.src, p.tgt, p.faces).batch(ts)
    moved = arap(p.src + c_src, p.tgt + c_tgt, p.faces).batch(ts)
    s = p.scale + 40.0
    for t, a, b in zip(ts, base, moved):
        assert_close(b, a + (1 - t) * c_src + t * c_tgt, 1e-9, s)


@COVERED
@given(pairs(), anchors, anchors, st.lists(times, min_size=1, max_size=3))
def test_anchor_only_translates(p, first, second, ts):
    a, b = first % p.n, second % p.n
    frames_a = arap(p.src, p.tgt, p.faces, anchor=a).batch(ts)
    frames_b = arap(p.src, p.tgt, p.faces, anchor=b).batch(ts)
    for t, fa, fb in zip(ts, frames_a, frames_b):
        assert_close(fb, fa + (lerp(p.src[b], p.tgt[b], t) - fa[b]), 1e-9, p.scale)


@CLOSED_FORM
@given(pairs(), rotation_vectors(180.0), st.booleans(), st.floats(0.1, 10.0), vectors(5.0),
       st.lists(times, min_size=1, max_size=3))
def test_rotating_mirroring_and_scaling_both_meshes(p, rotvec, mirror, factor, center, ts):
    # A_j -> Q A_j Q^T for any orthogonal Q, also a reflection: a reflected face's extra
    # vertex lands on the other side, but a face's A does not depend on its orientation
    Q = Rotation.from_rotvec(rotvec).as_matrix()
    if mirror:
        Q = Q @ np.diag([-1.0, 1.0, 1.0])

    def move(x):
        return factor * (x - center) @ Q.T + center

    base = arap(p.src, p.tgt, p.faces).batch(ts)
    moved = arap(move(p.src), move(p.tgt), p.faces).batch(ts)
    s = factor * (p.scale + 10.0)
    for a, b in zip(base, moved):
        assert_close(b, move(a), 1e-9, s)


@FAST
@given(pairs(), seeds, anchors, st.lists(times, min_size=1, max_size=3), st.sampled_from(["reduced", "full"]))
def test_relabeling_changes_nothing(p, seed, anchor, ts, system):
    rng = np.random.default_rng(seed)
    perm = rng.permutation(p.n)  # new vertex i is old vertex perm[i]
    new_index = np.argsort(perm)
    faces = new_index[p.faces]
    faces = faces[rng.permutation(len(faces))]  # face order
    shift = rng.integers(0, 3, len(faces))  # rotate each face's corners
    faces = np.take_along_axis(faces, (np.arange(3)[None] + shift[:, None]) % 3, axis=1)
    flip = rng.random(len(faces)) < 0.5  # and reverse some faces' orientation
    faces[flip] = faces[flip][:, ::-1]
    a = anchor % p.n
    base = arap(p.src, p.tgt, p.faces, anchor=a, system=system).batch(ts)
    relabeled = arap(p.src[perm], p.tgt[perm], faces, anchor=int(new_index[a]), system=system).batch(ts)
    for x, y in zip(base, relabeled):
        assert_close(y, x[perm], 1e-9, p.scale)


# -- pieces and unused vertices -----------------------------------------------------


@COVERED
@given(pairs(), pairs(), seeds, anchors, st.lists(times, min_size=1, max_size=3))
def test_pieces_morph_like_each_alone(p, q, seed, anchor, ts):
    offset = np.array([40.0, 0.0, 0.0])  # keep them apart (not that it matters to the method)
    src = np.vstack([p.src, q.src + offset])
    tgt = np.vstack([p.tgt, q.tgt + offset])
    faces = np.vstack([p.faces, q.faces + p.n])
    part = np.repeat([0, 1], [p.n, q.n])
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(src))  # interleave the pieces' vertices
    new_index = np.argsort(perm)
    src, tgt, part, faces = src[perm], tgt[perm], part[perm], new_index[faces]
    a = anchor % len(src)
    m = arap(src, tgt, faces, anchor=a)
    assert m.n_components == 2
    frames = m.batch(ts)
    s = scale_of(src, tgt)
    for piece in (0, 1):
        members = np.flatnonzero(part == piece)
        local = np.full(len(src), -1)
        local[members] = np.arange(members.size)
        piece_anchor = a if part[a] == piece else members[0]  # documented: lowest vertex of the piece
        alone = arap(src[members], tgt[members], local[faces[part[faces[:, 0]] == piece]],
                     anchor=int(local[piece_anchor])).batch(ts)
        for frame, expected in zip(frames, alone):
            assert_close(frame[members], expected, 1e-9, s)


@COVERED
@given(pairs(), seeds, st.integers(1, 4), st.lists(times, min_size=1, max_size=4), st.sampled_from(["reduced", "full"]))
def test_unused_vertices_are_exactly_linear(p, seed, count, ts, system):
    rng = np.random.default_rng(seed)
    total = p.n + count
    unused = np.sort(rng.choice(total, count, replace=False))
    used = np.setdiff1d(np.arange(total), unused)
    src = rng.normal(size=(total, 3)) * 10
    tgt = rng.normal(size=(total, 3)) * 10
    src[used], tgt[used] = p.src, p.tgt
    faces = used[p.faces]
    m = arap(src, tgt, faces, system=system)
    alone = arap(p.src, p.tgt, p.faces, system=system)
    for t, frame in zip(ts, m.batch(ts)):
        np.testing.assert_array_equal(frame[unused], (1 - t) * src[unused] + t * tgt[unused])
        np.testing.assert_array_equal(m(t)[unused], (1 - t) * src[unused] + t * tgt[unused])
        # anchor 0, or, when vertex 0 is unused, the lowest vertex a face uses: alone's vertex 0 either way
        assert_close(frame[used], alone(t), 1e-12, p.scale)


# -- area weighting ------------------------------------------------------------------


@settings(FAST)
@given(pairs(), anchors, st.sampled_from(["reduced", "full"]), st.lists(unit_times, min_size=1, max_size=3))
def test_area_weighted_matches_reference_and_endpoints(p, anchor, system, ts):
    a = anchor % p.n
    m = arap(p.src, p.tgt, p.faces, anchor=a, system=system, area_weighted=True, **_plain)
    ref = ReferenceARAP(p.src, p.tgt, p.faces, anchor=a, area_weighted=True)
    assert_close(m(0.0), p.src, 1e-9, p.scale)
    assert_close(m(1.0), p.tgt, 1e-9, p.scale)
    for t, frame in zip(ts, m.batch(ts)):
        assert_close(frame, ref(t), 1e-9, p.scale)


# -- arbitrary input: an error or a finite morph, nothing else --------------------------


@st.composite
def arbitrary_inputs(draw):
    """Few vertices anywhere (some coinciding), faces of distinct in-range vertices;
    now and then one coordinate NaN or infinite, one face index out of range or repeated."""
    n = draw(st.integers(3, 10))
    finite = st.floats(-10.0, 10.0) | st.sampled_from([0.0, 1.0])
    src = draw(hnp.arrays(np.float64, (n, 3), elements=finite))
    tgt = draw(hnp.arrays(np.float64, (n, 3), elements=finite))
    face = st.lists(st.integers(0, n - 1), min_size=3, max_size=3, unique=True)
    faces = np.array(draw(st.lists(face, min_size=1, max_size=8)), dtype=np.int64)
    if draw(st.integers(0, 9)) == 0:
        arr = src if draw(st.booleans()) else tgt
        arr[draw(st.integers(0, n - 1)), draw(st.integers(0, 2))] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    if draw(st.integers(0, 9)) == 0:
        faces[draw(st.integers(0, len(faces) - 1)), draw(st.integers(0, 2))] = draw(st.integers(-2, n + 1))
    return src, tgt, faces


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(arbitrary_inputs(), st.sampled_from(["reduced", "full"]), st.sampled_from([False, True]))
def test_arbitrary_input_is_an_error_or_a_finite_morph(data, system, linear):
    src, tgt, faces = data
    try:
        m = wm.LinearMorph(src, tgt, faces) if linear else arap(src, tgt, faces, system=system)
    except wm.MeshError:
        event("rejected")
        return
    event("morphed")
    assert np.isfinite(src).all() and np.isfinite(tgt).all()
    assert np.isfinite(m.batch([-1.0, 0.0, 0.3, 1.0, 2.0])).all()
