"""Area weighting: a finely and a coarsely tessellated version of one shape
morph alike when each face's term is weighted by its area.

Each check runs on the numpy reference and on ``ARAPMorph``. The expectations
come from the continuous shape, not from either implementation: trajectories
of the same material points on spheres tessellated differently, invariance
under a change of length unit, and the no-op on a mesh of equal-area faces.
"""

import numpy as np
import pytest

import warpmorph as wm
from warpmorph import shapes
from warpmorph.reference import ReferenceARAP


def _morph(impl, source, target, faces, **options):
    if impl == "reference":
        return ReferenceARAP(source, target, faces, system="reduced", **options)
    return wm.ARAPMorph(source, target, faces, **options)


IMPLS = ["reference", "warp"]


def _offset(a, b):
    """Largest distance between two point sets after removing the mean offset
    (the anchors of two tessellations are different material points)."""
    d = a - b
    return np.linalg.norm(d - d.mean(axis=0), axis=1).max()


@pytest.fixture(scope="module")
def fine():
    """The fine, uniform icosphere's area-weighted morph at t = 0.25, 0.5, 0.75."""
    V, F = shapes.icosphere(4)
    ref = ReferenceARAP(V, shapes.twisted_sphere(V), F, system="reduced", area_weighted=True)
    return V, F, {t: ref(t) for t in (0.25, 0.5, 0.75)}


@pytest.mark.parametrize("impl", IMPLS)
def test_a_graded_sphere_morphs_like_a_uniform_one_when_area_weighted(impl, fine):
    Vf, Ff, frames = fine
    V, F = shapes.icosphere(2)
    Vg = shapes.graded_sphere(V)
    areas = wm.arap.face_areas(Vg, F)
    assert areas.max() / areas.min() > 50
    face, bary = shapes.locate_on_sphere(Vg, Vf, Ff)
    weighted = _morph(impl, Vg, shapes.twisted_sphere(Vg), F, area_weighted=True)
    plain = _morph(impl, Vg, shapes.twisted_sphere(Vg), F, area_weighted=False)
    for t, frame in frames.items():
        truth = np.einsum("pk,pkd->pd", bary, frame[Ff[face]])
        err_weighted, err_plain = _offset(weighted(t), truth), _offset(plain(t), truth)
        assert err_weighted < 0.01  # sphere radius 1, the motion about 0.5
        assert err_weighted < 0.25 * err_plain


@pytest.mark.parametrize("impl", IMPLS)
def test_coarse_icosphere_vertices_follow_the_fine_mesh(impl, fine):
    # icosphere(k) keeps the vertices of icosphere(k - 1) first, in order
    Vf, Ff, frames = fine
    errors = {}
    for sub in (2, 3):
        V, F = shapes.icosphere(sub)
        assert np.allclose(V, Vf[: len(V)])
        m = _morph(impl, V, shapes.twisted_sphere(V), F, area_weighted=True)
        errors[sub] = max(_offset(m(t), frame[: len(V)]) for t, frame in frames.items())
    assert errors[2] < 5e-3
    assert errors[3] < 0.4 * errors[2]  # converges as the coarse mesh is refined


@pytest.mark.parametrize("impl", IMPLS)
def test_endpoints_are_the_poses(impl):
    V, F = shapes.icosphere(1)
    T = shapes.twisted_sphere(V)
    m = _morph(impl, V, T, F, area_weighted=True)
    np.testing.assert_allclose(m(0.0), V, atol=1e-9)
    np.testing.assert_allclose(m(1.0), T, atol=1e-9)


@pytest.mark.parametrize("impl", IMPLS)
def test_the_length_unit_does_not_matter(impl):
    # areas scale with the unit squared; the frames must only scale with the unit
    V, F = shapes.icosphere(1)
    T = shapes.twisted_sphere(V)
    base = _morph(impl, V, T, F, area_weighted=True)(0.4)
    scaled = _morph(impl, 1000.0 * V, 1000.0 * T, F, area_weighted=True)(0.4)
    np.testing.assert_allclose(scaled, 1000.0 * base, rtol=0, atol=1e-6)


@pytest.mark.parametrize("impl", IMPLS)
def test_equal_areas_change_nothing(impl):
    # a bar of equal square cells: every face has area 1/8, so weighting is a no-op
    V, F = shapes.bar(4, 2, 2, length=2.0, width=1.0)
    areas = wm.arap.face_areas(V, F)
    np.testing.assert_allclose(areas, 0.125)
    T = shapes.twist(shapes.bend(V, np.radians(80)), np.radians(60))
    for t in (0.3, 0.7):
        np.testing.assert_allclose(
            _morph(impl, V, T, F, area_weighted=True)(t), _morph(impl, V, T, F)(t), atol=1e-9
        )


def test_warp_matches_the_reference():
    V, F = shapes.icosphere(2)
    Vg = shapes.graded_sphere(V)
    m = wm.ARAPMorph(Vg, shapes.twisted_sphere(Vg), F, area_weighted=True)
    ref = ReferenceARAP(Vg, shapes.twisted_sphere(Vg), F, area_weighted=True)
    for t in (0.25, 0.5):
        np.testing.assert_allclose(m(t), ref(t), atol=1e-9)
