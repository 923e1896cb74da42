"""Linear morphing: every vertex on its straight line."""

import numpy as np

from .mesh_checks import check_out, check_pair, check_time, check_times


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

    def __call__(self, t, out=None):
        """The frame at ``t``, (n, 3) float64; into ``out`` if given (see ``ARAPMorph``)."""
        t = check_time(t)
        out = check_out(out, self.source.shape)
        np.multiply(self._delta, t, out=out)
        out += self.source
        return out

    def batch(self, ts, out=None):
        """Frames at many ``t``, (k, n, 3) float64; into ``out`` if given."""
        times = check_times(ts)
        out = check_out(out, (times.size,) + self.source.shape)
        np.multiply(times[:, None, None], self._delta[None], out=out)
        out += self.source[None]
        return out

    @property
    def n_vertices(self):
        """Number of vertices, n."""
        return self.source.shape[0]
