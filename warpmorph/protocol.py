"""The ``Morph`` protocol: what every morph in warpmorph offers, so code that
takes "a morph" needs no ``hasattr`` probes."""

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Morph(Protocol):
    """A morph between poses of one mesh: frames at any time ``t``.

    ``isinstance(m, Morph)`` checks that ``m`` has these members (not their
    signatures). Met by ``LinearMorph``, ``ARAPMorph``, ``KeyframeMorph`` and
    ``warpmorph.reference.ReferenceARAP``.

    Attributes
    ----------
    n_vertices : int, number of vertices n of every frame
    faces : (f, 3) int array, the triangles, shared by every frame
    """

    n_vertices: int
    faces: np.ndarray

    def __call__(self, t: float) -> np.ndarray:
        """The frame at time ``t``, (n, 3) float64."""
        ...

    def batch(self, ts) -> np.ndarray:
        """Frames at the times ``ts`` ((k,) array_like), (k, n, 3) float64."""
        ...
