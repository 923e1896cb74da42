"""Normalised coordinates for the setup and the solve, piece by piece where pieces lie far apart.

The method is invariant to translation and uniform scale, and every
connected piece of a mesh (its own anchor, its own block of the system) to
its own: so each piece may be moved and scaled on its own. Working in one
box for the whole mesh costs a small piece far from the box's centre the
digits of its coordinates: a piece of size ``s`` at distance ``D`` keeps
about ``eps D / s`` of its size (a horse beside a triangle 1e8 away: its
frame at t = 0 misses the source by 2.5e-4 of its size). Where some piece is
more than :data:`PIECE_RATIO` times smaller than the whole box, each piece
gets the box of its own (both poses) instead, and the frames are taken back
to the caller's coordinates vertex by vertex.
"""

import dataclasses

import numpy as np

from .topology import face_components

#: Pieces get boxes of their own when the whole box is more than this many
#: times the smallest piece's box (its largest side): below it a piece keeps
#: all but about log10(PIECE_RATIO) of the digits it has in a box of its own.
PIECE_RATIO = 64.0


@dataclasses.dataclass(frozen=True)
class Normalisation:
    """Normalised coordinates: ``(x - offset) / scale``, per vertex or for the whole mesh.

    Attributes
    ----------
    offset : (n, 3) float64, per vertex (the centre of its piece's box)
    scale : (n,) float64, per vertex (the largest side of its piece's box, 1 where it is a point)
    per_piece : bool, whether pieces have boxes of their own; if not, every
        row of ``offset`` and ``scale`` is the same
    labels : (n,) int, the piece of each vertex, -1 for vertices no face uses
    n_pieces : int
    diagonals : (n_pieces,) float64, each piece's bounding-box diagonal (both
        poses) in normalised coordinates (1 where it is a point)
    """

    offset: np.ndarray
    scale: np.ndarray
    per_piece: bool
    labels: np.ndarray
    n_pieces: int
    diagonals: np.ndarray

    @property
    def kernel_scale(self):
        """The scale the frame kernels apply (1 when pieces have boxes of their own: :meth:`restore` does it)."""
        return 1.0 if self.per_piece else float(self.scale[0])

    @property
    def kernel_offset(self):
        """The offset (3,) the frame kernels add (0 when pieces have boxes of their own)."""
        return np.zeros(3) if self.per_piece else self.offset[0].copy()

    def apply(self, points):
        """(n, 3) caller coordinates -> normalised coordinates."""
        return (points - self.offset) / self.scale[:, None]

    def kernel_points(self, points):
        """The poses the frame kernels read for vertices on their linear paths:
        as given, or normalised when :meth:`restore` finishes the frames."""
        return self.apply(points) if self.per_piece else points

    def restore(self, frames):
        """Frames (k, n, 3) from the kernels into the caller's coordinates, in place
        (nothing to do unless pieces have boxes of their own)."""
        if self.per_piece:
            frames *= self.scale[:, None]
            frames += self.offset
        return frames

    def end_misses(self, frame, pose):
        """How far ``frame`` (n, 3) lands from ``pose`` (n, 3) at each vertex,
        relative to the bounding-box diagonal of that vertex's piece (both poses)
        for vertices a face uses, 0 for the others; shape (n,)."""
        miss = np.linalg.norm((frame - pose) / self.scale[:, None], axis=1)  # normalised: squares stay in range
        used = self.labels >= 0
        out = np.zeros(frame.shape[0])
        out[used] = miss[used] / self.diagonals[self.labels[used]]
        return out


def normalisation(source, target, faces):
    """The normalisation of a conforming pair: one box for the whole mesh, or
    one per piece where some piece is over :data:`PIECE_RATIO` times smaller.

    Parameters
    ----------
    source, target : (n, 3) float64, finite
    faces : (f, 3) int

    Returns
    -------
    :class:`Normalisation`
    """
    n = source.shape[0]
    labels, c = face_components(faces, n)
    both = np.concatenate([source, target])
    low, high = both.min(axis=0), both.max(axis=0)
    used = labels >= 0
    piece_low = np.full((c, 3), np.inf)
    piece_high = np.full((c, 3), -np.inf)
    for pose in (source, target):
        np.minimum.at(piece_low, labels[used], pose[used])
        np.maximum.at(piece_high, labels[used], pose[used])
    piece_side = np.array([_side(lo, hi) for lo, hi in zip(piece_low, piece_high)])
    whole_side = _side(low, high)
    per_piece = bool(c > 1 and whole_side > PIECE_RATIO * piece_side.min())
    offset = np.broadcast_to(0.5 * (low + high), (n, 3)).copy()
    scale = np.full(n, whole_side)
    if per_piece:
        offset[used] = 0.5 * (piece_low + piece_high)[labels[used]]
        scale[used] = piece_side[labels[used]]
        offset[~used], scale[~used] = 0.0, 1.0  # on their linear paths, as given
    else:
        piece_side = np.full(c, whole_side)
    diagonals = np.linalg.norm((piece_high - piece_low) / piece_side[:, None], axis=1)
    return Normalisation(offset=offset, scale=scale, per_piece=per_piece, labels=labels, n_pieces=c,
                         diagonals=np.where(diagonals > 0, diagonals, 1.0))


def _side(low, high):
    """The largest side of a box; 1 where it is a point (or not finite)."""
    side = float(np.max(high - low))
    return side if side > 0.0 and np.isfinite(side) else 1.0
