"""Choosing a solver for ``H_ff u = g``: one factorisation, made once, and a solve per frame.

Every solver has the same contract (:class:`Solver`): it owns its order of the
unknowns (``position``) and solves ``(m, k)`` ``vec3d`` right-hand sides in
place, on its device, without synchronising the host, so a frame can be
captured in a CUDA graph.

- :class:`SubtreeLDL` (``"subtrees"``, the CPU default): the ``L D L^T``
  factor in the order that fills least (``ordering.choose_factor``), in
  postorder, both passes split over two threads by subtree.
- :class:`SequentialLDL` (``"sequential"``): SuperLU's minimum-degree
  ``L D L^T`` walked by one thread in a Warp kernel (0.2's CPU default).
- :class:`LevelScheduledLDL` (``"levels"``, the CUDA default): the same factor
  in the nested-dissection order, its rows grouped by dependency level.
- :class:`CholmodSolver` (``"cholmod"``, optional: ``pip install
  "warpmorph[cholmod]"``): CHOLMOD through ``cholespy``, on the CPU.
"""

from . import ordering
from .cholmod import CholmodSolver
from .levels import LevelScheduledLDL
from .sequential import SequentialLDL
from .subtrees import SubtreeLDL

SOLVERS = ("auto", "subtrees", "sequential", "levels", "cholmod")


def make_solver(kind, matrix, device, points=None):
    """The solver ``kind`` (one of SOLVERS) for ``matrix`` with right-hand
    sides on ``device``; "auto": subtrees on the CPU, levels on CUDA."""
    if kind not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {kind!r}")
    if kind == "auto":
        kind = "levels" if device.is_cuda else "subtrees"
    if kind in ("subtrees", "sequential", "cholmod") and device.is_cuda:
        raise ValueError(f'solver="{kind}" runs on the CPU only; on {device} use "levels" or "auto"')
    if kind == "subtrees":
        factor, name, _ = ordering.choose_factor(matrix)
        solver = SubtreeLDL(factor)
        solver.order_name = name
        return solver
    if kind == "sequential":
        return SequentialLDL(matrix)
    if kind == "cholmod":
        return CholmodSolver(matrix)
    return LevelScheduledLDL(matrix, device, points=points)
