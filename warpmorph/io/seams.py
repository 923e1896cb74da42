"""Seams: vertices at one place that the faces keep apart, and welding them.

Many files store a vertex more than once where texture coordinates or
normals change (a UV seam), or every triangle's corners apart (STL, a
flat-shaded glTF export). A morph then moves the copies separately and the
surface cracks open along the seam. :func:`find_seams` reports them;
:func:`weld_pair` merges every group of vertices at one position into one
vertex, with one map for both poses, and keeps that map so frames can be
written back in the file's own vertex order (``frame[welded.index]``).
"""

import dataclasses

import numpy as np

from ..errors import MeshError
from ..setup.topology import face_components


def coincident_labels(vertices):
    """Which vertices share a position: the merged vertex of each vertex.

    Vertices at exactly the same position (bit for bit, ``-0.0`` and ``0.0``
    alike) get the same label; labels count 0, 1, 2, ... in order of first
    appearance, so two vertex lists with the same coincidences get the same
    labels.

    Parameters
    ----------
    vertices : (n, 3) float64, finite

    Returns
    -------
    (n,) int64
    """
    key = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64) + 0.0)  # + 0.0: -0.0 becomes 0.0
    # one 24-byte word per vertex: equal bytes are equal positions (NaN aside), and sorting
    # bytes is about 3 times faster than np.unique(axis=0)
    rows = key.view(np.dtype((np.void, key.dtype.itemsize * 3))).ravel()
    _, first, inverse = np.unique(rows, return_index=True, return_inverse=True)
    rank = np.empty(first.size, dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(first.size)
    return rank[inverse.ravel()]


def merge_coincident(vertices, faces, labels):
    """The mesh with every group of vertices sharing a label merged into one.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (f, 3) int
    labels : (n,) int, from :func:`coincident_labels` (0, 1, ... by first appearance)

    Returns
    -------
    vertices : (m, 3) float64, the first vertex of each group
    faces : (f, 3) int64, renumbered
    """
    _, first = np.unique(labels, return_index=True)
    return np.asarray(vertices)[first], labels[np.asarray(faces)].astype(np.int64)


def first_disagreement(labels_a, labels_b):
    """Where two labellings of one vertex list first group vertices differently.

    Returns
    -------
    None when they agree, else (i, j, a_joins): vertices j < i are one vertex
    under one labelling and two under the other; ``a_joins`` is True when the
    first labelling is the one that joins them.
    """
    differ = np.flatnonzero(labels_a != labels_b)
    if not differ.size:
        return None
    i = int(differ[0])
    # labels agree before i, so under one labelling i joins an earlier vertex j and under the other it does not
    for labels, other, a_joins in ((labels_a, labels_b, True), (labels_b, labels_a, False)):
        j = int(np.flatnonzero(labels == labels[i])[0])
        if j != i and other[j] != other[i]:
            return i, j, a_joins
    raise AssertionError("labellings differ but no pair tells them apart")  # not reached


@dataclasses.dataclass(frozen=True)
class Seams:
    """Vertices of one mesh at one place that the faces keep apart.

    Attributes
    ----------
    count : int, vertices (used by a face) at the position of an earlier used
        vertex: 0 for a mesh without seams, 2 f for a soup of f triangles
        whose corners all meet in threes
    pieces : int, connected components of the faces as stored
    welded_pieces : int, connected components once the seams are welded
    labels : (n,) int64, the welded vertex of each vertex (:func:`coincident_labels`)
    """

    count: int
    pieces: int
    welded_pieces: int
    labels: np.ndarray

    def crack(self, frame):
        """The widest opening of a seam in ``frame``.

        Parameters
        ----------
        frame : (n, 3) float64, a frame of the mesh (file vertex order)

        Returns
        -------
        (distance, i, j): the largest distance between two vertices of one
        seam group in ``frame`` and the vertices; (0.0, -1, -1) without seams
        """
        if self.count == 0:
            return 0.0, -1, -1
        # each vertex against the first of its group: at most twice the widest pair distance, and
        # exact for pairs (the usual seam)
        _, first = np.unique(self.labels, return_index=True)
        anchor = first[self.labels]
        gaps = np.linalg.norm(frame - frame[anchor], axis=1)
        i = int(np.argmax(gaps))
        return float(gaps[i]), int(anchor[i]), i


def find_seams(vertices, faces):
    """The seams of a mesh: vertices at one position that no face joins.

    Parameters
    ----------
    vertices : (n, 3) float64, finite
    faces : (f, 3) int, valid indices

    Returns
    -------
    :class:`Seams`
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    n = vertices.shape[0]
    labels = coincident_labels(vertices)
    used = np.zeros(n, dtype=bool)
    used[faces.ravel()] = True
    count = int(used.sum() - np.unique(labels[used]).size)
    _, pieces = face_components(faces, n)
    welded_faces = labels[faces]
    _, welded_pieces = face_components(welded_faces, int(labels.max()) + 1) if count else (None, pieces)
    return Seams(count=count, pieces=pieces, welded_pieces=welded_pieces, labels=labels)


@dataclasses.dataclass(frozen=True)
class WeldedPoses:
    """Conforming poses with their seams welded (see :func:`weld_poses`).

    Attributes
    ----------
    poses : list of (m, 3) float64, the welded vertices of each pose
    faces : (f, 3) int64, renumbered, in the file's face order
    index : (n,) int64, the welded vertex of each file vertex
    """

    poses: list
    faces: np.ndarray
    index: np.ndarray

    def in_file_order(self, morph):
        """``morph`` (of the welded poses) with its frames in the file's vertex order."""
        return FileOrder(morph, self.index)


class FileOrder:
    """The frames of a morph of welded poses, in the file's vertex order: ``frame[index]``.

    Parameters
    ----------
    morph : a morph (``__call__``, ``batch``) of the welded poses
    index : (n,) int, the welded vertex of each file vertex
    """

    def __init__(self, morph, index):
        self.morph, self.index = morph, np.asarray(index)
        self.n_vertices = int(self.index.size)

    def __call__(self, t):
        """(n, 3) float64, the frame at ``t`` in file order."""
        return self.morph(t)[self.index]

    def batch(self, ts):
        """(k, n, 3) float64, the frames at ``ts`` in file order."""
        return self.morph.batch(ts)[:, self.index]


def weld_poses(poses, faces, names=None):
    """:func:`weld_pair` for any number of poses: one map, from the first pose,
    that every other pose must agree with.

    Parameters
    ----------
    poses : sequence of (n, 3) float64, finite
    faces : (f, 3) int
    names : sequence of str or None, what error messages call the poses ("pose 0", ...)

    Returns
    -------
    :class:`WeldedPoses`
    """
    names = list(names) if names is not None else [f"pose {i}" for i in range(len(poses))]
    labels = coincident_labels(poses[0])
    for pose, name in zip(poses[1:], names[1:]):
        disagreement = first_disagreement(labels, coincident_labels(pose))
        if disagreement is not None:
            i, j, first_joins = disagreement
            here, there = (names[0], name) if first_joins else (name, names[0])
            raise MeshError(
                f"cannot weld: vertices {j} and {i} are at one place in the {here} and apart in the {there}, "
                "so the poses would weld to different meshes"
            )
    welded = [merge_coincident(pose, faces, labels)[0] for pose in poses]
    return WeldedPoses(welded, labels[np.asarray(faces)].astype(np.int64), labels)


@dataclasses.dataclass(frozen=True)
class Welded:
    """A conforming pair with its seams welded.

    Attributes
    ----------
    source, target : (m, 3) float64, the welded vertices (the first of each group)
    faces : (f, 3) int64, renumbered, in the file's face order
    index : (n,) int64, the welded vertex of each file vertex: ``frame[index]``
        is a welded frame in the file's vertex order
    """

    source: np.ndarray
    target: np.ndarray
    faces: np.ndarray
    index: np.ndarray


def weld_pair(source, target, faces, names=("source", "target")):
    """Merge the vertices at one place into one, with one map for both poses.

    Vertices coincide in the source exactly where they coincide in the target
    (else the two poses would weld to different meshes, and that is refused).

    Parameters
    ----------
    source, target : (n, 3) float64, finite
    faces : (f, 3) int
    names : (str, str), what error messages call the two poses

    Returns
    -------
    :class:`Welded`

    Raises
    ------
    MeshError naming two vertices at one place in one pose and apart in the other.
    """
    welded = weld_poses([source, target], faces, names)
    return Welded(welded.poses[0], welded.poses[1], welded.faces, welded.index)
