"""Linear morphing: every vertex on its straight line."""

from .mesh_checks import check_pair, check_time, check_times


class LinearMorph:
    """``v(t) = (1 - t) p + t q`` for every vertex.

    Parameters
    ----------
    source, target : (n, 3) array_like, vertex positions
    faces : (f, 3) array_like of int, shared by both meshes (checked, kept for export)
    """

    def __init__(self, source, target, faces):
        self.source, self.target, self.faces = check_pair(source, target, faces)
        self._delta = self.target - self.source

    def __call__(self, t):
        """The frame at ``t``, (n, 3) float64."""
        t = check_time(t)
        return self.source + t * self._delta

    def batch(self, ts):
        """Frames at many ``t``, (k, n, 3) float64."""
        times = check_times(ts)
        return self.source[None] + times[:, None, None] * self._delta[None]

    @property
    def n_vertices(self):
        """Number of vertices, n."""
        return self.source.shape[0]
