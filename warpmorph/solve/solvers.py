"""Choosing a solver for ``H_ff u = g``: one factorisation, made once, and a solve per frame.

Every solver has the same contract (:class:`Solver`): it owns its order of the
unknowns (``position``) and solves ``(m, k)`` ``vec3d`` right-hand sides in
place, on its device, without synchronising the host, so a frame can be
captured in a CUDA graph.

- :class:`SequentialLDL` (``"sequential"``, the CPU default): SuperLU's
  ``L D L^T`` walked by one thread in a Warp kernel.
- :class:`LevelScheduledLDL` (``"levels"``, the CUDA default): the same factor
  in the nested-dissection order, its rows grouped by dependency level.
- :class:`SupernodalLDL` (``"supernodal"``): the same kind of factor cut
  into supernodes, dense triangles per supernode, the supernodal tree level
  by level; the order (minimum degree or nested dissection) chosen per mesh.
- :class:`CholmodSolver` (``"cholmod"``, optional: ``pip install
  "warpmorph[cholmod]"``): CHOLMOD through ``cholespy``, on the CPU.
"""

from .cholmod import CholmodSolver
from .levels import LevelScheduledLDL
from .sequential import SequentialLDL
from .supernodal_gpu import SupernodalLDL

SOLVERS = ("auto", "sequential", "levels", "supernodal", "cholmod")


def make_solver(kind, matrix, device, points=None):
    """The solver ``kind`` (one of SOLVERS) for ``matrix`` with right-hand
    sides on ``device``; "auto": sequential on the CPU, levels on CUDA."""
    if kind not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {kind!r}")
    if kind == "auto":
        kind = "levels" if device.is_cuda else "sequential"
    if kind in ("sequential", "cholmod") and device.is_cuda:
        raise ValueError(f'solver="{kind}" runs on the CPU only; on {device} use "levels" or "auto"')
    if kind == "sequential":
        return SequentialLDL(matrix)
    if kind == "cholmod":
        return CholmodSolver(matrix)
    if kind == "supernodal":
        return SupernodalLDL(matrix, device, points=points)
    return LevelScheduledLDL(matrix, device, points=points)
