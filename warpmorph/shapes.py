"""Procedural test meshes and poses: subdivided bars, icospheres, bends, twists."""

import numpy as np
import trimesh
from scipy.spatial import cKDTree


def bar(nx=20, ny=3, nz=3, length=10.0, width=1.0):
    """Closed triangulated box surface along x, subdivided ``nx x ny x nz``.

    Returns
    -------
    vertices : (n, 3) float64, x in [0, length], y and z in [-width/2, width/2]
    faces : (f, 3) int64, outward oriented
    """
    vertices, faces = _box_grid(nx, ny, nz)
    vertices = vertices * np.array([length, width, width]) + np.array([0, -width / 2, -width / 2])
    return vertices, faces


def _box_grid(nx, ny, nz):
    """Unit-cube surface with a regular grid on each side, shared vertices."""
    points = {}
    verts = []
    faces = []

    def index(p):
        key = tuple(np.round(p * np.array([nx, ny, nz])).astype(int))
        if key not in points:
            points[key] = len(verts)
            verts.append(p)
        return points[key]

    counts = np.array([nx, ny, nz])
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        for side in (0.0, 1.0):
            for i in range(counts[u]):
                for k in range(counts[v]):
                    quad = []
                    for di, dk in ((0, 0), (1, 0), (1, 1), (0, 1)):
                        p = np.zeros(3)
                        p[axis] = side
                        p[u] = (i + di) / counts[u]
                        p[v] = (k + dk) / counts[v]
                        quad.append(index(p))
                    a, b, c, d = quad
                    tri = [(a, b, c), (a, c, d)]
                    # orient outward: normal of (u, v) order is +axis for a right-handed (u, v, axis)
                    right_handed = (u, v, axis) in ((0, 1, 2), (1, 2, 0), (2, 0, 1))
                    if right_handed != (side == 1.0):
                        tri = [(a, c, b), (a, d, c)]
                    faces.extend(tri)
    return np.array(verts, dtype=np.float64), np.array(faces, dtype=np.int64)


def icosphere(subdivisions=2, radius=1.0):
    """Icosphere vertices (n, 3) and faces (f, 3); f = 20 * 4**subdivisions."""
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def graded_sphere(points, k=0.35):
    """Unit-sphere points pulled towards the north pole along their meridians
    (polar angle ``phi -> 2 atan(k tan(phi / 2))``): on an icosphere, small
    faces in the north and large ones in the south. Returns (n, 3) float64."""
    phi = np.arccos(np.clip(points[:, 2], -1, 1))
    lam = np.arctan2(points[:, 1], points[:, 0])
    phi = 2 * np.arctan(k * np.tan(phi / 2))
    return np.column_stack([np.sin(phi) * np.cos(lam), np.sin(phi) * np.sin(lam), np.cos(phi)])


def twisted_sphere(points):
    """A smooth, non-isometric deformation of the unit sphere: a twist about z
    growing from 0 at the south pole to 100 degrees at the north, then a scale
    by (1.4, 1.0, 0.8). Returns (n, 3) float64."""
    z = points[:, 2]
    phi = np.radians(100.0) * (z + 1) / 2
    c, s = np.cos(phi), np.sin(phi)
    twisted = np.column_stack([c * points[:, 0] - s * points[:, 1], s * points[:, 0] + c * points[:, 1], z])
    return twisted * np.array([1.4, 1.0, 0.8])


def locate_on_sphere(points, vertices, faces):
    """Where points on the unit sphere fall on a sphere mesh (central projection).

    Returns
    -------
    face : (p,) int64, the face each point projects into
    bary : (p, 3) float64, its barycentric coordinates there
    """
    _, nearest = cKDTree(vertices).query(points)
    order = np.argsort(faces.ravel(), kind="stable")
    owner = (order // 3).reshape(-1)
    starts = np.searchsorted(faces.ravel()[order], np.arange(len(vertices)))
    counts = np.diff(np.r_[starts, faces.size])
    slots = np.minimum(np.arange(6)[None, :], counts[nearest, None] - 1)
    candidates = owner[starts[nearest, None] + slots]  # (p, 6) faces around the nearest vertex
    corners = vertices[faces[candidates]]
    rhs = np.broadcast_to(points[:, None, :, None], candidates.shape + (3, 1))
    coef = np.linalg.solve(np.swapaxes(corners, -1, -2), rhs)[..., 0]
    coef /= coef.sum(axis=-1, keepdims=True)
    best = coef.min(axis=-1).argmax(axis=-1)
    rows = np.arange(len(points))
    return candidates[rows, best], coef[rows, best]


def bend(vertices, angle, axis_length=None):
    """Bend a bar lying along x into an arc of ``angle`` radians (in the xy plane).

    The arc keeps the bar's length along its centre line, so the bend is
    (nearly) isometric. Returns (n, 3) float64.
    """
    length = axis_length if axis_length is not None else vertices[:, 0].max() - vertices[:, 0].min()
    if abs(angle) < 1e-12:
        return vertices.copy()
    radius = length / angle
    x0 = vertices[:, 0].min()
    phi = (vertices[:, 0] - x0) / radius
    r = radius - vertices[:, 1]
    out = vertices.copy()
    out[:, 0] = x0 + r * np.sin(phi)
    out[:, 1] = radius - r * np.cos(phi)
    return out


def twist(vertices, angle):
    """Twist a bar lying along x by ``angle`` radians end to end. Returns (n, 3)."""
    x = vertices[:, 0]
    phi = angle * (x - x.min()) / (x.max() - x.min())
    out = vertices.copy()
    c, s = np.cos(phi), np.sin(phi)
    out[:, 1] = c * vertices[:, 1] - s * vertices[:, 2]
    out[:, 2] = s * vertices[:, 1] + c * vertices[:, 2]
    return out


def bar_with_faces(n_faces):
    """A bar whose face count is near ``n_faces`` (for benchmarks), (vertices, faces)."""
    # faces = 4 * (nx*ny + nx*nz + ny*nz) with ny = nz = k, nx = 8k: 4 * (16 k^2 + k^2) = 68 k^2
    k = max(1, int(round(np.sqrt(n_faces / 68.0))))
    return bar(8 * k, k, k, length=8.0, width=1.0)
