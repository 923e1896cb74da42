"""The fixed data of the shell-space energy: edges, hinges, and the rest
lengths and dihedral angles of both poses (numpy, once per morph)."""

import numpy as np

from ..quality import unique_edges


def hinges(faces):
    """Interior edges shared by exactly two faces, as ``(h, 4)`` int64 rows
    ``(x0, x1, x2, x3)``: the edge ``x0 -> x1`` as the first face runs it, ``x2``
    that face's third vertex, ``x3`` the other face's; and the two faces, (h, 2)
    int64. Edges of more than two faces (non-manifold) and boundary edges have
    no hinge."""
    faces = np.asarray(faces, dtype=np.int64)
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    opposite = faces[:, [2, 0, 1]].reshape(-1)
    key = np.sort(directed, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    order = np.argsort(inverse, kind="stable")
    starts = np.concatenate([[0], np.cumsum(counts)])
    two = np.flatnonzero(counts == 2)
    first, second = order[starts[two]], order[starts[two] + 1]
    hinge = np.column_stack([directed[first, 0], directed[first, 1], opposite[first], opposite[second]])
    return hinge, np.column_stack([first // 3, second // 3])


def wrap(angle):
    """Angles into [-pi, pi)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def dihedral_angles(points, hinge):
    """Signed turning angle of each hinge (0 where flat), radians, (h,)."""
    x0, x1, x2, x3 = (points[hinge[:, i]] for i in range(4))
    e = x1 - x0
    na = np.cross(e, x2 - x0)
    nb = np.cross(x3 - x0, e)
    unit = e / np.linalg.norm(e, axis=1)[:, None]
    return np.arctan2(np.einsum("ij,ij->i", np.cross(na, nb), unit), np.einsum("ij,ij->i", na, nb))


class ShellTargets:
    """Rest lengths and dihedral angles of both poses, and the weight of each term.

    Parameters
    ----------
    source, target : (n, 3) float64
    faces : (f, 3) int
    face_weight : (f,) float64 or None (all 1): a hinge's weight is the
        least of its two faces' (ARAPMorph.face_weight gives folded and thin
        faces less: the dihedral angle across a fold is a coin toss)
    edge_floor : float in [0, 1], an edge's weight is the least of its faces'
        but at least this (an edge's length stays meaningful on a folded face;
        with weight near 0 it stretches freely)

    Attributes
    ----------
    edges : (e, 2) int64; hinge : (h, 4) int64 (see :func:`hinges`)
    l0, l1 : (e,) float64 edge lengths of source and target
    theta0, theta1 : (h,) float64, radians; ``theta1`` within pi of ``theta0``
    edge_face_weight : (e,) float64, the least face weight of each edge
    edge_weight : (e,) float64, that with the floor; hinge_weight : (h,) float64
    """

    def __init__(self, source, target, faces, face_weight=None, edge_floor=0.0):
        faces = np.asarray(faces, dtype=np.int64)
        face_weight = np.ones(faces.shape[0]) if face_weight is None else np.asarray(face_weight, np.float64)
        self.edges = unique_edges(faces)
        self.hinge, hinge_faces = hinges(faces)
        self.l0 = lengths(source, self.edges)
        self.l1 = lengths(target, self.edges)
        self.theta0 = dihedral_angles(source, self.hinge)
        self.theta1 = self.theta0 + wrap(dihedral_angles(target, self.hinge) - self.theta0)
        key = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        slot = np.searchsorted(self.edges[:, 0] * (faces.max() + 1) + self.edges[:, 1],
                               key[:, 0] * (faces.max() + 1) + key[:, 1])
        self.edge_face_weight = np.full(self.edges.shape[0], np.inf)
        np.minimum.at(self.edge_face_weight, slot, np.repeat(face_weight, 3))
        self.edge_weight = np.maximum(self.edge_face_weight, edge_floor)
        self.hinge_weight = face_weight[hinge_faces].min(axis=1)
        self.volume = shell_volume(source, target, faces)
        if self.volume is not None:
            self.v0, self.v1 = self.volume.volume(source), self.volume.volume(target)

    def at(self, t):
        """``L(t)`` (e,) and ``Theta(t)`` (h,)."""
        return (1.0 - t) * self.l0 + t * self.l1, (1.0 - t) * self.theta0 + t * self.theta1

    def volume_at(self, t):
        """The blended capped volume ``(1-t) V0 + t V1`` (None without a volume term)."""
        return None if self.volume is None else (1.0 - t) * self.v0 + t * self.v1


#: Poses whose capped volume is below this times their bounding-box diagonal
#: cubed get no volume term (a nearly flat sheet has no volume to hold).
MIN_VOLUME = 1e-3


def shell_volume(source, target, faces):
    """The capped volume (``ShellVolume``) of a mesh that has one: every edge
    in at most two faces, consistently oriented, both poses' capped volumes
    of one sign and at least ``MIN_VOLUME`` of their bounding box; else None."""
    faces = np.asarray(faces, dtype=np.int64)
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    _, counts = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    if (counts > 2).any() or np.unique(directed, axis=0).shape[0] != directed.shape[0]:
        return None
    volume = ShellVolume(faces, source.shape[0])
    values = []
    for points in (source, target):
        centred = points - points.mean(axis=0)
        diagonal = float(np.linalg.norm(centred.max(axis=0) - centred.min(axis=0)))
        value = volume.volume(centred)
        if not abs(value) >= MIN_VOLUME * diagonal**3:
            return None
        values.append(value)
    return volume if values[0] * values[1] > 0 else None


def lengths(points, edges):
    return np.linalg.norm(points[edges[:, 1]] - points[edges[:, 0]], axis=1)



class ShellVolume:
    """The enclosed volume of the mesh with its holes capped, as
    ``quality.enclosed_volume(..., cap_holes=True)`` measures it: each hole
    (a connected piece of the boundary edges) closed by a fan of triangles
    from the mean of its boundary vertices (its apex).

    Parameters
    ----------
    faces : (f, 3) int, consistently oriented, every edge in at most two faces
    n : int, vertices

    Attributes
    ----------
    triangles : (f + b, 3) int64, the faces, then a cap triangle per boundary
        edge; index ``n + l`` is the apex of hole ``l``
    loop_offsets : (L + 1,) int64 and loop_vertices : (sum,) int64, each hole's vertices (CSR)
    n : int
    """

    def __init__(self, faces, n):
        from ..quality import boundary_edges, loop_labels

        faces = np.asarray(faces, dtype=np.int64)
        self.n = int(n)
        edges = boundary_edges(faces)
        if edges.size == 0:
            self.triangles = faces
            self.loop_offsets = np.zeros(1, dtype=np.int64)
            self.loop_vertices = np.zeros(0, dtype=np.int64)
            return
        loop, count, verts, vertex_loop = loop_labels(edges)
        order = np.argsort(vertex_loop, kind="stable")
        self.loop_vertices = verts[order].astype(np.int64)
        self.loop_offsets = np.concatenate([[0], np.cumsum(np.bincount(vertex_loop, minlength=count))])
        # cap triangle (b, a, apex) runs each boundary edge (a, b) the other way
        self.triangles = np.concatenate([faces, np.column_stack([edges[:, 1], edges[:, 0], self.n + loop])])

    @property
    def loops(self):
        return self.loop_offsets.size - 1

    def points(self, points):
        """(n + L, 3): the vertices and the apex of each hole."""
        sizes = np.diff(self.loop_offsets)
        apex = np.add.reduceat(points[self.loop_vertices], self.loop_offsets[:-1], axis=0) / sizes[:, None] \
            if self.loops else np.zeros((0, 3))
        return np.concatenate([points, apex])

    def volume(self, points):
        """The capped volume of ``points`` ((n, 3), centred: the value does not depend on the origin)."""
        p = self.points(points)
        a, b, c = (p[self.triangles[:, i]] for i in range(3))
        return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)

    def gradient(self, points):
        """d volume / d points, (n, 3)."""
        p = self.points(points)
        a, b, c = (p[self.triangles[:, i]] for i in range(3))
        grad = np.zeros_like(p)
        for slot, value in ((0, np.cross(b, c)), (1, np.cross(c, a)), (2, np.cross(a, b))):
            np.add.at(grad, self.triangles[:, slot], value / 6.0)
        out = grad[: self.n]
        sizes = np.diff(self.loop_offsets)
        for l in range(self.loops):
            out[self.loop_vertices[self.loop_offsets[l]:self.loop_offsets[l + 1]]] += grad[self.n + l] / sizes[l]
        return out
