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
- :class:`LevelScheduledLDL` (``"levels"``, 0.2's CUDA default): the same
  factor in the nested-dissection order, its rows grouped by dependency level.
- :class:`SupernodalLDL` (``"supernodal"``, the CUDA default): the same kind
  of factor cut into supernodes, dense triangles per supernode, the
  supernodal tree level by level; the order (minimum degree or nested
  dissection) chosen per mesh. On an H100 (2026-12-15) its 3-column solve
  took 0.52 / 3.35 / 3.51 ms (horse, 198k-face bar, 200k-face tube) where
  ``"levels"`` took 5.2 / 46 / 33 ms and cholespy's GPU solve 0.71 / 3.9 /
  4.9 ms (``bench/results/gpu/h100-2026-12-15.md``).
- :class:`CudssSolver` (``"cudss"``, optional, CUDA only: ``pip install
  "warpmorph[cudss]"``): NVIDIA cuDSS, factor and solve on the GPU.
  ``"auto"`` takes it on CUDA where it is installed (``CUDSS_FIRST``): on an
  H100 (issue 16, 2026-12-15) its 3-column solve took 0.89 ms and 2.75 ms at
  200k and 1M faces, where the whole ``"levels"`` frame took 43 ms and
  268 ms. Without it the default is a Warp substitution over scipy's
  factor (``CUDA_DEFAULT``).
- :class:`CholmodSolver` (``"cholmod"``, optional: ``pip install
  "warpmorph[cholmod]"``): CHOLMOD through ``cholespy``, on the CPU.
"""

from . import ordering
from .cholmod import CholmodSolver
from .cudss import CudssSolver, cudss_available
from .levels import LevelScheduledLDL
from .sequential import SequentialLDL
from .subtrees import SubtreeLDL
from .supernodal_gpu import SupernodalLDL

#: The Warp substitution "auto" takes on CUDA without cuDSS.
CUDA_DEFAULT = "supernodal"

SOLVERS = ("auto", "subtrees", "sequential", "levels", "supernodal", "cudss", "cholmod")

#: "auto" on CUDA prefers cuDSS where it is installed (see the module docstring for the measurement).
CUDSS_FIRST = True


def make_solver(kind, matrix, device, points=None):
    """The solver ``kind`` (one of SOLVERS) for ``matrix`` with right-hand
    sides on ``device``; "auto": subtrees on the CPU; on CUDA cuDSS where
    installed (``CUDSS_FIRST``), else ``CUDA_DEFAULT``."""
    if kind not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {kind!r}")
    if kind == "auto":
        if not device.is_cuda:
            kind = "subtrees"
        elif CUDSS_FIRST and cudss_available():
            kind = "cudss"
        else:
            kind = CUDA_DEFAULT
    if kind in ("subtrees", "sequential", "cholmod") and device.is_cuda:
        raise ValueError(f'solver="{kind}" runs on the CPU only; on {device} use "supernodal" or "auto"')
    if kind == "subtrees":
        factor, name, _ = ordering.choose_factor(matrix)
        solver = SubtreeLDL(factor)
        solver.order_name = name
        return solver
    if kind == "sequential":
        return SequentialLDL(matrix)
    if kind == "cholmod":
        return CholmodSolver(matrix)
    if kind == "cudss":
        return CudssSolver(matrix, device)
    if kind == "supernodal":
        return SupernodalLDL(matrix, device, points=points)
    return LevelScheduledLDL(matrix, device, points=points)
