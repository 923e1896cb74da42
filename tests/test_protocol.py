"""The Morph protocol: every morph class offers call, batch, n_vertices and faces."""

import numpy as np

import warpmorph as wm
from warpmorph import Morph, shapes
from warpmorph.reference import ReferenceARAP


def bent_bar():
    vertices, faces = shapes.bar(8, 2, 2)
    return vertices, shapes.bend(vertices, 1.0), faces


def check_morph(morph, n, faces):
    assert isinstance(morph, Morph)
    assert morph.n_vertices == n and isinstance(morph.n_vertices, int)
    np.testing.assert_array_equal(morph.faces, faces)
    assert np.asarray(morph.faces).dtype.kind in "iu"
    assert morph(0.5).shape == (n, 3)
    frames = morph.batch([0.0, 0.5, 1.0])
    assert frames.shape == (3, n, 3)
    np.testing.assert_allclose(frames[1], morph(0.5), rtol=0, atol=1e-12)


def test_linear_morph_is_a_morph():
    src, tgt, faces = bent_bar()
    check_morph(wm.LinearMorph(src, tgt, faces), len(src), faces)


def test_reference_arap_is_a_morph_and_its_batch_matches_its_frames():
    src, tgt, faces = bent_bar()
    ref = ReferenceARAP(src, tgt, faces)
    check_morph(ref, len(src), faces)
    np.testing.assert_allclose(ref.batch([1.0])[0], tgt, atol=1e-9)  # the target at t = 1
    assert ref.batch([]).shape == (0, len(src), 3)


def test_arap_morph_is_a_morph():
    src, tgt, faces = bent_bar()
    check_morph(wm.ARAPMorph(src, tgt, faces), len(src), faces)


def test_keyframe_morph_is_a_morph():
    src, tgt, faces = bent_bar()
    check_morph(wm.KeyframeMorph([src, tgt, src], faces), len(src), faces)


def test_an_object_missing_a_member_is_not_a_morph():
    class FramesOnly:
        n_vertices = 3
        faces = np.array([[0, 1, 2]])

        def __call__(self, t):
            return np.zeros((3, 3))

    assert not isinstance(FramesOnly(), Morph)  # no batch
    assert not isinstance(np.zeros((3, 3)), Morph)
