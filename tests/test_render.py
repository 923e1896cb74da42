"""The headless rasteriser and camera against hand-counted pixels."""

import numpy as np
import pytest

from warpmorph import shapes
from warpmorph.io import render

BG = (0, 0, 0)


def _rect(x0, y0, x1, y1, depth):
    xy = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)
    return xy, np.full(4, float(depth)), np.array([[0, 1, 2], [0, 2, 3]])


def test_rectangle_covers_the_pixel_centres_inside():
    xy, z, f = _rect(2, 2, 6, 5, 0)
    image = render.rasterize(xy, z, f, np.full((2, 3), 200, np.uint8), 10, 8, BG)
    lit = image[..., 0] == 200
    expected = np.zeros((8, 10), bool)
    expected[2:5, 2:6] = True  # centres 2.5..5.5 across, 2.5..4.5 down
    assert np.array_equal(lit, expected)


def test_nearer_face_wins_whatever_the_order():
    near_xy, near_z, f = _rect(1, 1, 5, 5, 2.0)
    far_xy, far_z, _ = _rect(3, 3, 8, 8, 1.0)
    xy = np.vstack([far_xy, near_xy])
    z = np.r_[far_z, near_z]
    faces = np.vstack([f, f + 4])
    colors = np.array([[10] * 3, [10] * 3, [250] * 3, [250] * 3], np.uint8)
    for order in (slice(None), slice(None, None, -1)):
        image = render.rasterize(xy, z, faces[order], colors[order], 10, 10, BG)
        assert (image[3:5, 3:5, 0] == 250).all()  # overlap: the near square
        assert (image[6:8, 6:8, 0] == 10).all()  # far square alone
        assert (image[0, :, 0] == 0).all()


def test_off_screen_and_edge_on_faces_draw_nothing():
    xy = np.array([[-50.0, -50], [-40, -50], [-45, -40], [1, 1], [5, 5], [9, 9]])
    image = render.rasterize(xy, np.zeros(6), np.array([[0, 1, 2], [3, 4, 5]]),
                             np.full((2, 3), 255, np.uint8), 12, 12, BG)
    assert not image.any()


def test_view_basis_is_orthonormal_and_looks_broadside():
    v, _ = shapes.bar(10, 2, 2, length=10.0, width=1.0)  # long in x, thin in y and z
    right, up, toward = render.view_basis(v, up="y", azimuth=0.0, elevation=0.0)
    basis = np.array([right, up, toward])
    assert np.allclose(basis @ basis.T, np.eye(3))
    assert np.allclose(np.cross(right, up), toward)  # right-handed
    assert np.allclose(up, [0, 1, 0])
    assert abs(toward[0]) < 1e-12  # never looks along the bar's length
    right, up, toward = render.view_basis(v, up="-z", azimuth=0.0, elevation=0.0)
    assert np.allclose(up, [0, 0, -1])
    with pytest.raises(ValueError, match="up must be"):
        render.view_basis(v, up="w")


def test_camera_frames_every_set():
    a, _ = shapes.bar(4, 2, 2)
    b = a * 2.0 + [3.0, -1.0, 0.5]
    cam = render.fit_camera([a, b], height=100, margin=0.1)
    xy = np.vstack([cam.project(a)[0], cam.project(b)[0]])
    assert xy[:, 0].min() >= 0.1 * cam.width - 1e-6 and xy[:, 0].max() <= 0.9 * cam.width + 1e-6
    assert xy[:, 1].min() >= 0.1 * cam.height - 1e-6 and xy[:, 1].max() <= 0.9 * cam.height + 1e-6
    # tight along one axis at least
    assert (np.isclose(xy[:, 0].min(), 0.1 * cam.width) or np.isclose(xy[:, 1].min(), 0.1 * cam.height))


def test_render_mesh_draws_the_mesh_colour():
    v, f = shapes.icosphere(2)
    cam = render.fit_camera([v], height=40, width=40)
    image = np.asarray(render.render_mesh(v, f, cam, color=(1.0, 0.0, 0.0))).astype(int)
    centre = image[20, 20]
    assert centre[0] > 100 and centre[1] == centre[2] == 0
    assert tuple(image[0, 0]) == render.BACKGROUND
