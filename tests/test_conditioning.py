"""Scale invariance and ill-conditioned faces (issue 10, items 2 and 5).

- Any finite scale and a far translation give the unscaled morph's frames,
  scaled and moved (the method is invariant to both).
- The constructor's end check (``arap.END_TOLERANCE``): a morph is either
  refused with a MeshError or reproduces the source at t = 0 and the target
  at t = 1 within 1e-8 of the bounding-box diagonal. Checked on slivers (the
  issue's tetrahedron, and slivers put into an icosphere) without fixing
  which of the two outcomes a case gets, and on a solver made to miss.
"""

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import warpmorph.arap as arap
from warpmorph import ARAPMorph, MeshError, shapes

TIMES = [-0.4, 0.0, 0.3, 0.5, 1.0, 1.3]


def sphere_pair():
    vertices, faces = shapes.icosphere(2)
    return vertices, shapes.twisted_sphere(vertices), faces


def extent(*point_sets):
    """Bounding-box diagonal, computed without overflow or underflow at any scale."""
    stacked = np.concatenate(point_sets)
    box = stacked.max(axis=0) - stacked.min(axis=0)
    big = np.abs(box).max()
    return float(big * np.linalg.norm(box / big)) if big > 0 else 0.0


def worst_miss(frame, pose):
    """Largest vertex distance between two point sets, safe at any scale."""
    difference = frame - pose
    big = np.abs(difference).max()
    return float(big * np.linalg.norm(difference / big, axis=1).max()) if big > 0 else 0.0


@pytest.fixture(scope="module")
def unscaled():
    source, target, faces = sphere_pair()
    return ARAPMorph(source, target, faces, device="cpu").batch(TIMES)


SCALES = [
    (1e100, 0.0), (1e-100, 0.0), (1e300, 0.0), (1e-300, 0.0),  # scale alone
    (1.0, 1e6),  # a translation of a million diagonals
    (1e100, 1e6), (1e-300, 1e6),  # both
]


@pytest.mark.parametrize("scale, shift", SCALES, ids=[f"{s:g}x+{d:g}" for s, d in SCALES])
def test_scaled_and_translated_frames(unscaled, scale, shift):
    source, target, faces = sphere_pair()
    offset = np.array([1.0, -0.5, 0.25]) * shift  # in units of the unscaled scene
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # see test_no_overflow_warnings_at_extreme_scales
        morph = ARAPMorph(scale * (source + offset), scale * (target + offset), faces, device="cpu")
        frames = morph.batch(TIMES)
    assert np.isfinite(frames).all()
    expected = scale * (unscaled + offset)
    diagonal = scale * extent(source, target)
    for frame, want in zip(frames, expected):
        assert worst_miss(frame, want) <= 1e-9 * diagonal


def test_no_overflow_warnings_at_extreme_scales():
    source, target, faces = sphere_pair()
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        for scale in (1e300, 1e-300):
            ARAPMorph(scale * source, scale * target, faces, device="cpu")(0.5)


# -- the end check, on a solver made to miss ---------------------------------------


def missing_solver(monkeypatch, error):
    """Make every solve land ``error`` (normalised units: the bounding box is
    about 1 across) off, by patching the solver ARAPMorph makes."""
    real = arap.make_solver

    def make(kind, matrix, device, points=None):
        solver = real(kind, matrix, device, points=points)
        solve = solver.solve

        def biased(rhs, **options):  # options: a CPU frame's threads
            solve(rhs, **options)
            rhs.numpy()[...] += error  # on the CPU the Warp array's memory itself

        solver.solve = biased
        return solver

    monkeypatch.setattr(arap, "make_solver", make)


@pytest.mark.parametrize("scale", [1.0, 1e-3, 1e5])
def test_end_check_refuses_a_solve_that_misses(monkeypatch, scale):
    source, target, faces = sphere_pair()
    missing_solver(monkeypatch, 1e-6)
    with pytest.raises(MeshError, match="does not reproduce the source"):
        ARAPMorph(scale * source, scale * target, faces, device="cpu")


@pytest.mark.parametrize("scale", [1.0, 1e5])
def test_end_check_accepts_round_off(monkeypatch, scale):
    source, target, faces = sphere_pair()
    missing_solver(monkeypatch, 1e-3 * arap.END_TOLERANCE)
    morph = ARAPMorph(scale * source, scale * target, faces, device="cpu")
    assert worst_miss(morph(0.0), scale * source) <= arap.END_TOLERANCE * scale * extent(source, target)


@pytest.mark.parametrize("scale", [1e300, 1e-300])
def test_end_check_refuses_a_solve_that_misses_at_extreme_scales(monkeypatch, scale):
    source, target, faces = sphere_pair()
    missing_solver(monkeypatch, 1e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        with pytest.raises(MeshError):
            ARAPMorph(scale * source, scale * target, faces, device="cpu")


# -- slivers: refused, or both ends exact -----------------------------------------------


def assert_refused_or_exact(source, target, faces, **options):
    """The contract of issue 10 item 2: a MeshError, or t = 0 and t = 1 within
    1e-8 of the bounding-box diagonal (and a finite frame in between)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            morph = ARAPMorph(source, target, faces, device="cpu", **options)
    except MeshError as exc:
        assert str(exc)  # a message, not a bare error
        return "refused"
    diagonal = extent(source, target)
    ends = morph.batch([0.0, 1.0])
    assert worst_miss(ends[0], source) <= 1e-8 * diagonal, "t = 0 misses the source"
    assert worst_miss(ends[1], target) <= 1e-8 * diagonal, "t = 1 misses the target"
    assert worst_miss(morph(0.0), source) <= 1e-8 * diagonal
    assert np.isfinite(morph(0.5)).all()
    return "exact"


def rigid(points, rotvec=(0.3, -0.5, 0.8), shift=(0.2, 1.0, -0.4)):
    return points @ Rotation.from_rotvec(rotvec).as_matrix().T + np.asarray(shift)


TETRAHEDRON_FACES = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3], [0, 1, 4]])


def sliver_tetrahedron(thinness):
    return np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0.5, thinness, 0]], dtype=float)


SLIVERS = [3e-10, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12]


@pytest.mark.parametrize("scale", [1.0, 1e100, 1e-100])
@pytest.mark.parametrize("area_weighted", [False, True])
@pytest.mark.parametrize("thinness", SLIVERS)
def test_sliver_tetrahedron_is_refused_or_exact(thinness, area_weighted, scale):
    points = scale * sliver_tetrahedron(thinness)
    assert_refused_or_exact(points, rigid(points, shift=scale * np.array([0.2, 1.0, -0.4])), TETRAHEDRON_FACES,
                            area_weighted=area_weighted)


@pytest.mark.parametrize("system", ["reduced", "full"])
def test_sliver_tetrahedron_of_the_issue(system):
    # P and the rigid motion of issue 10 item 2, the sliver of relative area 3e-10
    points = sliver_tetrahedron(3e-10)
    outcome = assert_refused_or_exact(points, rigid(points), TETRAHEDRON_FACES, system=system)
    assert outcome in ("refused", "exact")


def sphere_with_sliver(relative_area, face=7):
    """An icosphere with one face split at a point just off one of its edges:
    the face next to that edge has ``relative_area`` (area over its longest
    edge squared); the twisted sphere as target."""
    vertices, faces = shapes.icosphere(2)
    a, b, c = faces[face]
    pa, pb, pc = vertices[[a, b, c]]
    edge = pb - pa
    middle = 0.5 * (pa + pb)
    inward = (pc - middle) - np.dot(pc - middle, edge) / np.dot(edge, edge) * edge
    inward /= np.linalg.norm(inward)
    height = 2.0 * relative_area * np.linalg.norm(edge)  # area = |ab| h / 2 = relative_area |ab|^2
    point = middle + height * inward
    p = vertices.shape[0]
    vertices = np.vstack([vertices, point])
    faces = np.vstack([np.delete(faces, face, axis=0), [[a, b, p], [b, c, p], [c, a, p]]])
    return vertices, shapes.twisted_sphere(vertices), faces


@pytest.mark.parametrize("area_weighted", [False, True])
@pytest.mark.parametrize("relative_area", [1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12])
def test_sliver_in_a_sphere_is_refused_or_exact(relative_area, area_weighted):
    source, target, faces = sphere_with_sliver(relative_area)
    sliver = faces[-3]
    a, b, p = source[sliver]
    area = 0.5 * np.linalg.norm(np.cross(b - a, p - a))
    np.testing.assert_allclose(area / np.dot(b - a, b - a), relative_area, rtol=1e-3)
    assert_refused_or_exact(source, target, faces, area_weighted=area_weighted)


@pytest.mark.parametrize("area_weighted", [False, True])
@pytest.mark.parametrize("relative_area", [1e-5, 1e-6, 1e-10])
def test_sliver_in_a_sphere_under_a_rigid_motion(relative_area, area_weighted):
    # a rigid motion is the easiest target (today: 1e-5 and 1e-6 refused
    # unweighted, exact weighted; 1e-10 refused both ways, measured)
    source, _, faces = sphere_with_sliver(relative_area)
    assert_refused_or_exact(source, rigid(source), faces, area_weighted=area_weighted)
