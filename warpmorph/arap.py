"""As-rigid-as-possible morphing (Alexa, Cohen-Or & Levin 2000) with Warp kernels."""

import contextlib
import time
import warnings

import numpy as np
import warp as wp

from . import robust, rotation_branches
from .errors import InvertedFacesWarning
from .iterative import ConjugateGradientSolve
from .kernels import face_setup, frame
from .mesh_checks import check_anchor, check_faces, check_pair, check_points, check_time, check_times
from .runtime import resolve_device
from .system import AnchoredSystem, assemble_matrix, unknown_indices
from .topology import component_anchors, face_components

SYSTEMS = ("reduced", "full")
SOLVERS = ("direct", "cg")


class ARAPMorph:
    """As-rigid-as-possible interpolation between two conforming meshes.

    Each face's affine map ``A = R S`` (with one extra vertex per face) is
    interpolated as ``A(t) = R(t) ((1-t) I + t S)``, ``R(t)`` the rotation by
    ``t * theta`` about ``R``'s axis; one sparse least-squares solve glues the
    faces into a mesh. The system matrix is factorised once, here; a frame is
    two kernel launches and one back-substitution.

    Parameters
    ----------
    source, target : (n, 3) array_like, vertex positions (any length unit)
    faces : (f, 3) array_like of int, shared by both meshes
    anchor : int, vertex that moves on its linear path ``(1-t) p + t q``.
        Every other connected component is anchored at its lowest vertex;
        vertices no face uses follow their linear path.
    device : str or None, Warp device for the per-face kernels ("cpu",
        "cuda:0"; None: Warp's default). The solve runs on the CPU.
    system : "reduced" (default, extra vertices eliminated, ``n x n``) or
        "full" (the seed's literal ``(n + f) x (n + f)`` system); the
        vertices agree to round-off.
    area_weighted : bool, weight each face's term by its source area, so a
        finer and a coarser tessellation of one shape morph alike.
    consistent_rotations : bool, default True: choose each face's rotation
        branch (``theta`` or ``theta - 2 pi`` about its axis, or more turns) so
        that neighbouring faces agree, per connected component (see
        ``warpmorph.rotation_branches``); False: every face takes the short
        arc, the seed's plain form.
    solver : "direct" (default): back-substitution with the factor made once,
        on the CPU, exact to round-off. "cg": conjugate gradients on the
        kernels' device, warm-started from the previous frame, to a relative
        residual of ``cg_tolerance`` (a GPU-resident alternative; ``batch``
        then solves its frames one after another).
    cg_tolerance : float, see ``solver``

    Attributes
    ----------
    n_components : int, connected components that have faces
    anchors : (c,) int array, the anchor vertex of each component
    inverted_faces : (d,) int array, faces whose affine fit has det < 0
    folded_faces : (d,) int64 array, faces that fold over between the poses
        (``warpmorph.robust.folded_faces``)
    robust_faces : (r,) int64 array, faces the robust path treats (folded,
        thin or strongly stretched): their transform is the linear blend
        ``(1-t) I + t A_j`` for t in [0, 1] (``warpmorph.robust.face_trust``)
    face_weight : (f,) float64, each face's weight factor in the energy
        (1, or less for folded and thin faces)
    setup_times : dict, seconds spent in each setup stage ("fits", "polar",
        "robust", "rotation_branches", "build_H", "factorize", and
        "branch_check" when some face is put past 180°)
    """

    def __init__(self, source, target, faces, anchor=0, device=None, system="reduced", area_weighted=False,
                 consistent_rotations=True, solver="direct", cg_tolerance=1e-10):
        self.source, self.target, self.faces = check_pair(source, target, faces)
        n = self.source.shape[0]
        self.anchor = check_anchor(anchor, n)
        if system not in SYSTEMS:
            raise ValueError(f"system must be one of {SYSTEMS}, got {system!r}")
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
        self.solver = solver
        self.system = system
        self.device = resolve_device(device)
        f = self.faces.shape[0]
        rows = 3 if system == "reduced" else 4

        d = self.device
        self.setup_times = {}
        with self._timed("fits"):
            source_wp = wp.array(self.source, dtype=wp.vec3d, device=d)
            target_wp = wp.array(self.target, dtype=wp.vec3d, device=d)
            faces_wp = wp.array(self.faces, dtype=wp.vec3i, device=d)
            frame_inv = wp.empty(f, dtype=wp.mat33d, device=d)
            affine = wp.empty(f, dtype=wp.mat33d, device=d)
            wp.launch(face_setup.affine_fit_kernel, dim=f, inputs=[source_wp, target_wp, faces_wp],
                      outputs=[frame_inv, affine], device=d)
        with self._timed("polar"):
            self._axis = wp.empty(f, dtype=wp.vec3d, device=d)
            self._angle = wp.empty(f, dtype=wp.float64, device=d)
            self._stretch = wp.empty(f, dtype=wp.mat33d, device=d)
            self._stretch_basis = wp.empty(f, dtype=wp.mat33d, device=d)
            self._stretch_values = wp.empty(f, dtype=wp.vec3d, device=d)
            det = wp.empty(f, dtype=wp.float64, device=d)
            wp.launch(face_setup.polar_decomposition_kernel, dim=f, inputs=[affine],
                      outputs=[self._axis, self._angle, self._stretch, self._stretch_basis,
                               self._stretch_values, det], device=d)
        with self._timed("robust"):
            pairs = rotation_branches.face_adjacency(self.faces)
            trust = robust.face_trust(self.source, self.target, self.faces, self._stretch_values.numpy(), pairs)
            self.face_weight, self.robust_faces, self.folded_faces = trust.weight, trust.treated, trust.folded
            if trust.treated.size:
                angle, stretch = robust.blend_treated(self._angle.numpy(), self._stretch.numpy(), affine.numpy(),
                                                      trust.treated)
                self._angle = wp.array(angle, dtype=wp.float64, device=d)
                self._stretch = wp.array(stretch, dtype=wp.mat33d, device=d)
        self.consistent_rotations = bool(consistent_rotations)
        short_arcs = None
        if self.consistent_rotations:
            with self._timed("rotation_branches"):
                axis, angle = rotation_branches.consistent_rotations(
                    self.faces, self._axis.numpy(), self._angle.numpy(), treated=self.robust_faces, pairs=pairs
                )
                if (angle > np.pi).any():  # some face off its short arc: checked below, once H is factorised
                    short_arcs = (self._axis, self._angle)
                self._axis = wp.array(axis, dtype=wp.vec3d, device=d)
                self._angle = wp.array(angle, dtype=wp.float64, device=d)

        self.inverted_faces = np.flatnonzero(det.numpy() < 0.0)
        if self.inverted_faces.size:
            warnings.warn(
                InvertedFacesWarning(
                    f"{self.inverted_faces.size} face(s) turn inside out between source and target "
                    f"(det A < 0), first: {self.inverted_faces[:10].tolist()}; the morph goes on"
                ),
                stacklevel=2,
            )

        with self._timed("build_H"):
            weight = self.face_weight * (face_areas(self.source, self.faces) if area_weighted else 1.0)
            weight_wp = wp.array(weight, dtype=wp.float64, device=d)
            self._coef = wp.empty((f, rows), dtype=wp.vec3d, device=d)
            self._stretched_coef = wp.empty((f, rows), dtype=wp.vec3d, device=d)
            wp.launch(face_setup.coefficient_rows_kernel, dim=f,
                      inputs=[frame_inv, self._stretch, weight_wp, int(rows == 3)],
                      outputs=[self._coef, self._stretched_coef], device=d)
            labels, self.n_components = face_components(self.faces, n)
            self.anchors = component_anchors(labels, self.n_components, self.anchor)
            size = n + (f if rows == 4 else 0)
            fixed = np.zeros(size, dtype=bool)
            fixed[:n] = labels < 0
            fixed[self.anchors] = True
            unknowns = unknown_indices(self.faces, n, rows)
            fixed_source = np.zeros((size, 3))
            fixed_target = np.zeros((size, 3))
            fixed_source[:n], fixed_target[:n] = self.source, self.target
            matrix = assemble_matrix(self._coef.numpy(), unknowns, size, None if (weight == 1.0).all() else weight)
        with self._timed("factorize"):
            self._system = AnchoredSystem(matrix, fixed, unknowns, fixed_source, fixed_target,
                                          keep_matrix=solver == "cg")
        del matrix
        s = self._system
        self._slot_offsets = wp.array(s.slot_offsets, dtype=wp.int32, device=d)
        self._slots = wp.array(s.slots, dtype=wp.int32, device=d)
        self._anchor_rhs_source = wp.array(s.anchor_rhs_source, dtype=wp.vec3d, device=d)
        self._anchor_rhs_target = wp.array(s.anchor_rhs_target, dtype=wp.vec3d, device=d)
        cpu = "cpu"
        self._solution_row = wp.array(s.solution_row[:n], dtype=wp.int32, device=cpu)
        self._source_cpu = wp.array(self.source, dtype=wp.vec3d, device=cpu)
        self._target_cpu = wp.array(self.target, dtype=wp.vec3d, device=cpu)
        self._single = self._buffers(1)
        self._chunk = None
        self._cg = None
        if solver == "cg":
            with self._timed("cg_setup"):
                self._cg = ConjugateGradientSolve(s.matrix_in_factor_order, d, tolerance=cg_tolerance)
                self._cg_guess = wp.zeros(s.n_free, dtype=wp.vec3d, device=d)
        if short_arcs is not None:
            with self._timed("branch_check"):
                chosen = (self._axis, self._angle)
                frame_chosen = self(rotation_branches.CHECK_TIME)
                self._axis, self._angle = short_arcs
                frame_short = self(rotation_branches.CHECK_TIME)
                keep = rotation_branches.keep_branches(self.source, self.target, self.faces, frame_short,
                                                       frame_chosen, labels)[labels[self.faces[:, 0]]]
                if keep.all():
                    self._axis, self._angle = chosen
                elif keep.any():
                    self._axis = wp.array(np.where(keep[:, None], chosen[0].numpy(), short_arcs[0].numpy()),
                                          dtype=wp.vec3d, device=d)
                    self._angle = wp.array(np.where(keep, chosen[1].numpy(), short_arcs[1].numpy()),
                                           dtype=wp.float64, device=d)
                if self._cg is not None:
                    self._cg_guess.zero_()

    @contextlib.contextmanager
    def _timed(self, stage):
        """Record the wall time of a setup stage in ``setup_times`` (seconds),
        the device synchronised at both ends."""
        wp.synchronize_device(self.device)
        start = time.perf_counter()
        yield
        wp.synchronize_device(self.device)
        self.setup_times[stage] = time.perf_counter() - start

    # -- per-frame work ---------------------------------------------------

    #: ``batch`` works through its times in chunks of at most this many frames,
    #: and of at most ``BATCH_CHUNK_BYTES`` of per-face shares, so its buffers
    #: stay bounded however many times it is given.
    BATCH_CHUNK = 16
    BATCH_CHUNK_BYTES = 256 * 2**20

    def _buffers(self, k):
        """Arrays for k frames at once, made once and reused."""
        d, cpu = self.device, "cpu"
        f, rows = self._coef.shape
        m = self._system.n_free
        on_gpu = d.is_cuda
        times_cpu = wp.empty(k, dtype=wp.float64, device=cpu, pinned=on_gpu)
        rhs = wp.empty((m, k), dtype=wp.vec3d, device=d)
        return {
            "times": wp.empty(k, dtype=wp.float64, device=d) if on_gpu else times_cpu,
            "times_cpu": times_cpu,
            "contrib": wp.empty((f * rows, k), dtype=wp.vec3d, device=d),
            "rhs": rhs,
            "rhs_cpu": wp.empty((m, k), dtype=wp.vec3d, device=cpu, pinned=True) if on_gpu else rhs,
        }

    def _chunk_buffers(self):
        if self._chunk is None:
            f, rows = self._coef.shape
            k = max(1, min(self.BATCH_CHUNK, self.BATCH_CHUNK_BYTES // (24 * f * rows)))
            self._chunk = self._buffers(k)
        return self._chunk

    def _frames(self, times, bufs, out):
        """Frames for ``times`` (k,) float64, k at most the buffers' size, into
        ``out`` ((k, n, 3) float64 numpy, C-contiguous)."""
        bufs = self._stage_times(times, bufs)
        self._stage_face_rhs(bufs)
        self._stage_gather(bufs)
        if self._cg is None:
            self._stage_to_host(bufs)
            self._stage_solve(bufs)
        else:
            self._stage_solve_cg(bufs)
        self._stage_scatter(bufs, out)

    # The stages of a frame, apart so that the benchmarks can time each one.

    def _stage_times(self, times, bufs):
        """Views of ``bufs`` for ``len(times)`` frames, the times copied in."""
        k = times.shape[0]
        if k < bufs["times"].shape[0]:  # a last, short chunk: views of the leading frames
            bufs = {"times": bufs["times"][:k], "times_cpu": bufs["times_cpu"][:k],
                    "contrib": _leading_columns(bufs["contrib"], k),
                    "rhs": _leading_columns(bufs["rhs"], k), "rhs_cpu": _leading_columns(bufs["rhs_cpu"], k)}
        bufs["times_cpu"].numpy()[:] = times
        if self.device.is_cuda:
            wp.copy(bufs["times"], bufs["times_cpu"])
        return bufs

    def _stage_face_rhs(self, bufs):
        """A_j(t) applied to each face's coefficient rows (kernel, on the device)."""
        f = self._coef.shape[0]
        wp.launch(frame.face_rhs_kernel, dim=(f, bufs["times"].shape[0]),
                  inputs=[bufs["times"], self._axis, self._angle, self._coef, self._stretched_coef,
                          self._stretch_basis, self._stretch_values],
                  outputs=[bufs["contrib"]], device=self.device)

    def _stage_gather(self, bufs):
        """g(t): each unknown sums its faces' shares (kernel, on the device)."""
        wp.launch(frame.gather_rhs_kernel, dim=(self._system.n_free, bufs["times"].shape[0]),
                  inputs=[bufs["times"], bufs["contrib"], self._slot_offsets, self._slots,
                          self._anchor_rhs_source, self._anchor_rhs_target],
                  outputs=[bufs["rhs"]], device=self.device)

    def _stage_to_host(self, bufs):
        """Right-hand sides from the GPU to the host (nothing to do on the CPU)."""
        if self.device.is_cuda:
            wp.copy(bufs["rhs_cpu"], bufs["rhs"])
            wp.synchronize_device(self.device)

    def _stage_solve(self, bufs):
        """Back-substitution with the factor made once (on the CPU)."""
        self._system.factor.solve_in_place(bufs["rhs_cpu"])

    def _stage_solve_cg(self, bufs):
        """Conjugate gradients on the device (one frame), the solution to the host."""
        m = self._system.n_free
        rhs = wp.array(ptr=bufs["rhs"].ptr, dtype=wp.vec3d, shape=(m,), device=self.device)
        self._cg.solve(rhs, self._cg_guess)
        wp.copy(bufs["rhs_cpu"], wp.array(ptr=self._cg_guess.ptr, dtype=wp.vec3d, shape=(m, 1),
                                          device=self.device))
        wp.synchronize_device(self.device)

    def _stage_scatter(self, bufs, out):
        """Solutions into vertex order, fixed vertices on their linear paths."""
        points = wp.array(out, dtype=wp.vec3d, device="cpu", copy=False)
        wp.launch(frame.scatter_solution_kernel, dim=(self.source.shape[0], bufs["times"].shape[0]),
                  inputs=[bufs["times_cpu"], bufs["rhs_cpu"], self._solution_row,
                          self._source_cpu, self._target_cpu],
                  outputs=[points], device="cpu")

    def __call__(self, t):
        """The frame at time ``t`` (finite; outside [0, 1] extrapolates).

        Returns
        -------
        (n, 3) float64 numpy array, a new array
        """
        t = check_time(t)
        out = np.empty((1,) + self.source.shape)
        self._frames(np.array([t]), self._single, out)
        return out[0]

    def batch(self, ts):
        """Frames for many times: per chunk of frames, one launch over frames x
        faces and one solve that reads the factor once for all of them.

        Parameters
        ----------
        ts : (k,) array_like of finite floats

        Returns
        -------
        (k, n, 3) float64 numpy array
        """
        times = check_times(ts)
        out = np.empty((times.size,) + self.source.shape)
        if times.size == 1 or self._cg is not None:
            for i in range(times.size):
                self._frames(times[i:i + 1], self._single, out[i:i + 1])
            return out
        bufs = self._chunk_buffers()
        step = bufs["times"].shape[0]
        for start in range(0, times.size, step):
            self._frames(times[start:start + step], bufs, out[start:start + step])
        return out

    def transforms(self, t):
        """The interpolated per-face transforms ``A_j(t)``, shape (f, 3, 3)."""
        t = check_time(t)
        d = self.device
        f = self.faces.shape[0]
        out = wp.empty((1, f), dtype=wp.mat33d, device=d)
        times = wp.array([t], dtype=wp.float64, device=d)
        wp.launch(frame.interpolated_transforms_kernel, dim=(1, f),
                  inputs=[times, self._axis, self._angle, self._stretch_basis, self._stretch_values],
                  outputs=[out], device=d)
        return out.numpy()[0]

    @property
    def rotation_angles(self):
        """Per-face rotation angle of the source-to-target map, radians, shape (f,);
        on the chosen branch (above pi where a face turns the long way round)."""
        return self._angle.numpy().copy()


def _leading_columns(array2d, k):
    """A view of the first k columns of an (m, K) Warp array."""
    return wp.array(ptr=array2d.ptr, dtype=array2d.dtype, shape=(array2d.shape[0], k),
                    strides=array2d.strides, device=array2d.device)


def extra_vertices(points, faces, device=None):
    """Each face's extra vertex, ``centroid + w * unit normal`` with ``w`` its
    mean edge length (the Warp kernel the fits use), shape (f, 3) float64.

    Parameters
    ----------
    points : (n, 3) array_like
    faces : (f, 3) array_like of int
    device : Warp device ("cpu", "cuda:0", None = Warp's default)
    """
    points = check_points(points)
    faces = check_faces(faces, points.shape[0])
    d = resolve_device(device)
    out = wp.empty(faces.shape[0], dtype=wp.vec3d, device=d)
    wp.launch(face_setup.extra_vertices_kernel, dim=faces.shape[0],
              inputs=[wp.array(points, dtype=wp.vec3d, device=d), wp.array(faces, dtype=wp.vec3i, device=d)],
              outputs=[out], device=d)
    return out.numpy()


def face_areas(points, faces):
    """Triangle areas, shape (f,), in the square of the points' unit."""
    a, b, c = points[faces[:, 0]], points[faces[:, 1]], points[faces[:, 2]]
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
