"""As-rigid-as-possible morphing (Alexa, Cohen-Or & Levin 2000) with Warp kernels."""

import contextlib
import threading
import time
import warnings

import numpy as np
import warp as wp

from .errors import InvertedFacesWarning, MeshError
from .frame import interpolation
from .frame import stages as frame_stages
from .frame.gather import build_gather_plan
from .frame.output import ReusedFrames, new_frames
from .frame.stages import FrameBuffers
from .kernels import face_setup
from .kernels import frame as frame_kernels
from .mesh_checks import (
    check_anchor,
    check_faces,
    check_flag,
    check_out,
    check_pair,
    check_points,
    check_time,
    check_times,
)
from .refine import shells
from .runtime import median_seconds, resolve_device
from .setup import edge_springs, rotation_branches
from .setup import robust as face_robust
from .setup.face_data import add_coefficient_rows, affine_fits, polar_decompositions
from .setup.normalise import normalisation
from .setup.system import AnchoredSystem, assemble_matrix, unknown_indices
from .setup.topology import component_anchors, face_components
from .solve import worker
from .solve.factor import NotPositiveDefinite
from .solve.solvers import SOLVERS, make_solver

SYSTEMS = ("reduced", "full")

#: The frames at t = 0 and t = 1 must land on the source and target within
#: this fraction of the bounding-box diagonal of each connected piece, checked
#: in the constructor.
END_TOLERANCE = 1e-8


class ARAPMorph:
    """As-rigid-as-possible interpolation between two conforming meshes.

    Each face's affine map ``A = R S`` (with one extra vertex per face) is
    interpolated as ``A(t) = R(t) ((1-t) I + t S)``, ``R(t)`` the rotation by
    ``t * theta`` about ``R``'s axis; one sparse least-squares solve glues the
    faces into a mesh. The system matrix is factorised once, here; a frame is
    a few kernel launches and one back-substitution.

    Parameters
    ----------
    source, target : (n, 3) array_like, vertex positions (any length unit,
        any scale: the work is done in coordinates normalised to the
        bounding box)
    faces : (f, 3) array_like of int, shared by both meshes
    anchor : int, vertex that moves on its linear path ``(1-t) p + t q``.
        Every other connected component is anchored at its lowest vertex;
        vertices no face uses follow their linear path.
    device : str or None, Warp device for the kernels and the solve ("cpu",
        "cuda:0"; None: Warp's default)
    system : "reduced" (default, extra vertices eliminated, ``n x n``) or
        "full" (the seed's literal ``(n + f) x (n + f)`` system); the
        vertices agree to round-off.
    area_weighted : bool, weight each face's term by its source area, so a
        finer and a coarser tessellation of one shape morph alike.
    consistent_rotations : bool, default True: choose each face's rotation
        branch (``theta`` or ``theta - 2 pi`` about its axis, or more turns) so
        that neighbouring faces agree, per connected component (see
        ``warpmorph.setup.rotation_branches``); False: every face takes the short
        arc, the seed's plain form.
    robust : bool, default True: faces whose map is no trustworthy rotation
        and stretch (folded over between the poses, or stretched beyond 12x)
        take the linear blend ``(1-t) I + t A_j`` of their map, at full weight,
        and a face too thin for the seed's term (frame condition number beyond
        1e3) has part of its weight measured on its edges
        (``warpmorph.setup.robust``, ``warpmorph.setup.edge_springs``); False:
        every face as the seed has it. ``robust=False, consistent_rotations=False``
        is the seed's method exactly (``warpmorph.reference.ReferenceARAP``).
    solver : one of ``warpmorph.solve.solvers.SOLVERS``: "auto" (default) takes
        "subtrees" on the CPU (the factor in the order that fills least, its
        substitution split over two threads by subtree; "sequential" is
        0.2's single-thread one) and "supernodal" on CUDA (the factor cut
        into supernodes, substituted level by level of the supernodal tree
        on the GPU); "cudss" (optional) on request;
        "cholmod" needs the optional cholespy (CPU). All are exact to round-off.
    refine : None (default) or "shells": each frame is then refined towards
        the blended edge lengths and dihedral angles of the poses
        (``warpmorph.refine.shells``; needs ``system="reduced"``)
    refine_iterations : int >= 1 or None (``shells.ITERATIONS``), damped
        Gauss-Newton steps per frame (the first of ``shells.CG_ITERATIONS[0]``
        conjugate-gradient iterations, each later one of ``[1]``)
    bending_weight : float >= 0 or None (``shells.BENDING_WEIGHT``), weight of
        the dihedral-angle term against the edge-length term
    volume_weight : float >= 0 or None (``shells.VOLUME_WEIGHT``), weight of
        the term that holds the capped enclosed volume to the poses' blend

    Attributes
    ----------
    n_vertices : int
    n_components : int, connected components that have faces
    anchors : (c,) int array, the anchor vertex of each component
    inverted_faces : (d,) int array, faces whose affine fit has det < 0
    folded_faces : (d,) int64 array, faces that fold over between the poses
        (``warpmorph.setup.robust.folded_faces``)
    robust_faces : (r,) int64 array, faces the robust path treats (folded or
        strongly stretched): their transform is the linear blend
        ``(1-t) I + t A_j`` (``warpmorph.setup.robust.face_trust``); empty
        with ``robust=False``
    face_weight : (f,) float64 in (0, 1], the share of each face's weight in
        the seed's term; the rest, ``1 - face_weight``, is measured on its edges
        (below 1 only on frames too thin for the seed's term; 1 with ``robust=False``)
    solver : warpmorph.solve.base.Solver, the factorised system
    setup_times : dict, seconds spent in each setup stage ("fits", "polar",
        "robust" unless ``robust=False``, "rotation_branches", "build_H", "factorize", "branch_check"
        when some face is put past 180 degrees, "check_ends", "refine_setup" with ``refine``)

    A morph may be used from several threads at once (each thread gets its
    own frame buffers), pickled and copied (the copy repeats the setup).
    """

    #: ``batch`` works through its times in chunks of at most this many frames,
    #: and of at most ``BATCH_CHUNK_BYTES`` of per-face shares, so its buffers
    #: stay bounded however many times it is given.
    BATCH_CHUNK = 16
    BATCH_CHUNK_BYTES = 256 * 2**20
    #: The same bound for the per-face shares on a CUDA device.
    CUDA_BATCH_CHUNK_BYTES = 2**30

    def __init__(self, source, target, faces, anchor=0, device=None, system="reduced", area_weighted=False,
                 consistent_rotations=True, solver="auto", robust=True, refine=None, refine_iterations=None,
                 bending_weight=None, volume_weight=None):
        self.source, self.target, self.faces = check_pair(source, target, faces)
        n = self.source.shape[0]
        self.anchor = check_anchor(anchor, n)
        if system not in SYSTEMS:
            raise ValueError(f"system must be one of {SYSTEMS}, got {system!r}")
        if solver == "cg":
            raise ValueError('solver="cg" was removed in warpmorph 0.2: the direct solve runs on the GPU '
                             f'("supernodal"); choose one of {SOLVERS}')
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
        refine_options = shells.check_options(refine, refine_iterations, bending_weight, system, volume_weight)
        self.system = system
        self.device = resolve_device(device)
        self.area_weighted = bool(area_weighted)
        self.consistent_rotations = bool(consistent_rotations)
        self.robust = bool(robust)
        self._arguments = dict(anchor=self.anchor, device=self.device.alias, system=system,
                               area_weighted=self.area_weighted, consistent_rotations=self.consistent_rotations,
                               solver=solver, robust=self.robust, refine=refine,
                               refine_iterations=refine_iterations, bending_weight=bending_weight,
                               volume_weight=volume_weight)
        self.n_vertices = n
        f = self.faces.shape[0]
        rows = 3 if system == "reduced" else 4
        d = self.device
        # the method is invariant to translation and uniform scale: work in the
        # bounding box's frame, so coordinates of any finite size factorise alike
        # (per piece where pieces lie far apart: setup/normalise.py)
        self._normal = normalisation(self.source, self.target, self.faces)
        self._offset, self._scale = self._normal.kernel_offset, self._normal.kernel_scale
        source_n, target_n = self._normal.apply(self.source), self._normal.apply(self.target)

        self.setup_times = {}
        with self._timed("fits"):
            affine, frame_inv = affine_fits(source_n, target_n, self.faces, d)
        with self._timed("polar"):
            self._faces = polar_decompositions(affine)
        pairs = self._pairs = rotation_branches.face_adjacency(self.faces)
        self.face_weight = np.ones(f)
        self.robust_faces = self.folded_faces = np.empty(0, dtype=np.int64)
        if self.robust:
            with self._timed("robust"):
                # faces whose map is no trustworthy rotation and stretch (folded,
                # extreme stretch) take the linear blend of their map at full weight
                trust = face_robust.face_trust(source_n, target_n, self.faces, self._faces.stretch_values.numpy(),
                                               pairs)
                self.face_weight = trust.weight
                self.robust_faces, self.folded_faces = trust.treated, trust.folded
                blended = np.zeros(f, dtype=bool)
                blended[trust.treated] = True
                if trust.treated.size:
                    angle, stretch = face_robust.blend_treated(self._faces.angle.numpy(), self._faces.stretch.numpy(),
                                                          affine.numpy(), trust.treated)
                    self._faces.angle = wp.array(angle, dtype=wp.float64, device=d)
                    self._faces.stretch = wp.array(stretch, dtype=wp.mat33d, device=d)
                    linear = np.zeros(f, dtype=np.int32)
                    linear[trust.treated] = 1
                    self._faces.linear_blend = wp.array(linear, dtype=wp.int32, device=d)
        short_arcs = None
        if self.consistent_rotations:
            with self._timed("rotation_branches"):
                short_axis, short_angle = self._faces.axis.numpy(), self._faces.angle.numpy()
                axis, angle = rotation_branches.consistent_rotations(
                    self.faces, short_axis, short_angle, treated=self.robust_faces, pairs=pairs
                )
                if (angle > np.pi).any():  # some face off its short arc: checked once H is factorised
                    short_arcs = (short_axis, short_angle, axis, angle)
                self._faces.axis = wp.array(axis, dtype=wp.vec3d, device=d)
                self._faces.angle = wp.array(angle, dtype=wp.float64, device=d)

        self.inverted_faces = np.flatnonzero(self._faces.det.numpy() < 0.0)
        if self.inverted_faces.size:
            warnings.warn(
                InvertedFacesWarning(
                    f"{self.inverted_faces.size} face(s) turn inside out between source and target "
                    f"(det A < 0), first: {self.inverted_faces[:10].tolist()}; the morph goes on"
                ),
                stacklevel=2,
            )

        with self._timed("build_H"):
            weight = self.face_weight * (face_areas(source_n, self.faces) if self.area_weighted else 1.0)
            add_coefficient_rows(self._faces, frame_inv, weight, rows)
            seed_coef = self._faces.coef.numpy().copy()  # numpy() shares memory on the CPU
            added = None
            if self.robust and (self.face_weight < 1.0).any():  # frames too thin for the seed's term alone
                thin = np.flatnonzero(self.face_weight < 1.0)
                area = face_areas(source_n, self.faces[thin]) if self.area_weighted else 1.0
                added = edge_springs.add_edge_rows(self._faces, source_n, target_n, self.faces, thin,
                                                   (1.0 - self.face_weight[thin]) * area, blended[thin])
            labels, self.n_components = face_components(self.faces, n)
            self.anchors = component_anchors(labels, self.n_components, self.anchor)
            size = n + (f if rows == 4 else 0)
            fixed = np.zeros(size, dtype=bool)
            fixed[:n] = labels < 0
            fixed[self.anchors] = True
            unknowns = unknown_indices(self.faces, n, rows)
            fixed_source = np.zeros((size, 3))
            fixed_target = np.zeros((size, 3))
            fixed_source[:n], fixed_target[:n] = source_n, target_n
            matrix = assemble_matrix(seed_coef, unknowns, size, None if (weight == 1.0).all() else weight, added)
            anchored = AnchoredSystem(matrix, fixed, fixed_source, fixed_target)
            del matrix
        with self._timed("factorize"):
            points = _unknown_points(source_n, self.faces, anchored.free)
            try:
                self.solver = make_solver(solver, anchored.free_block, d, points=points)
            except NotPositiveDefinite as exc:
                raise MeshError(f"the least-squares system cannot be factorised ({exc}): "
                                "the mesh has faces too thin to fit; area_weighted=True may help") from exc
        # faces in the order of the solver rows they touch, so that the gather
        # reads the per-face shares front to back
        order = _faces_in_row_order(unknowns, anchored.free_index, self.solver.position)
        self._faces = self._faces.reordered(order)
        self._face_rank = np.empty_like(order)
        self._face_rank[order] = np.arange(order.size)
        self._plan = build_gather_plan(anchored, unknowns[order], self.solver.position, n, d)
        self._source_dev = wp.array(self._normal.kernel_points(self.source), dtype=wp.vec3d, device=d)
        self._target_dev = wp.array(self._normal.kernel_points(self.target), dtype=wp.vec3d, device=d)
        self._rows = rows
        self._n_free = anchored.n_free
        self._local = threading.local()
        self._outputs = ReusedFrames()  # batch's new outputs: a dropped one's storage serves the next
        self._two_sets = True  # a CPU batch as two sets of frames, one a thread, where that pays (_frame_pair)
        self._threads = frame_stages.cpu_threads() if d.is_cpu else 1  # read once: the CPU loops' threads
        self._refiner = None
        self._largest_angle = float(np.abs(self._faces.angle.numpy()).max(initial=0.0))  # for batch's interpolation
        if short_arcs is not None:
            with self._timed("branch_check"):
                self._check_branches(*short_arcs)
        with self._timed("check_ends"):
            self._check_ends()
        if refine_options is not None:
            with self._timed("refine_setup"):
                self._refiner = shells.ShellRefiner(source_n, target_n, self._source_dev, self._target_dev,
                                                    self._scale, self._offset, self.faces,
                                                    shells.term_weights(self.face_weight, self.folded_faces),
                                                    anchored.free_block, anchored.free, self.solver,
                                                    device=d, **refine_options)
        if d.is_cpu:  # the first batch of this thread finds its chunk's buffers made and paged in
            self._buffers(self.BATCH_CHUNK).rhs.zero_()
            if self._threads == 2 and self._refiner is None:  # and the second thread's set (not refined)
                self._buffers(self.BATCH_CHUNK, second=True).rhs.zero_()

    @contextlib.contextmanager
    def _timed(self, stage):
        """Record the wall time of a setup stage in ``setup_times`` (seconds),
        the device synchronised at both ends."""
        wp.synchronize_device(self.device)
        start = time.perf_counter()
        yield
        wp.synchronize_device(self.device)
        self.setup_times[stage] = time.perf_counter() - start

    def set_rotations(self, axes, angles):
        """Replace each face's rotation of the source-to-target map (for
        experiments with rotation branches; ``bench/rotation_branches.py``).

        Frames computed afterwards turn face j by ``t * angles[j]`` about
        ``axes[j]``; nothing else changes (the system matrix does not depend
        on the rotations). Not safe while other threads compute frames.

        Parameters
        ----------
        axes : (f, 3) float, unit axes (any where the angle is 0), in the caller's face order
        angles : (f,) float, radians
        """
        f = self.faces.shape[0]
        axes = np.asarray(axes, dtype=np.float64)
        angles = np.asarray(angles, dtype=np.float64)
        if axes.shape != (f, 3) or angles.shape != (f,):
            raise ValueError(f"need axes of shape ({f}, 3) and angles of shape ({f},), "
                             f"got {axes.shape} and {angles.shape}")
        if not (np.isfinite(axes).all() and np.isfinite(angles).all()):
            raise ValueError("axes and angles must be finite")
        off_unit = np.flatnonzero((np.abs(np.linalg.norm(axes, axis=1) - 1.0) > 1e-6) & (angles != 0.0))
        if off_unit.size:  # 1e-6: axes normalised in float32 pass
            j = int(off_unit[0])
            raise ValueError(f"axes must be unit vectors: face {j}'s has length {np.linalg.norm(axes[j]):.9g} "
                             f"({off_unit.size} face(s) in all)")
        order = np.argsort(self._face_rank)
        self._faces.axis.assign(np.ascontiguousarray(axes[order]))
        self._faces.angle.assign(np.ascontiguousarray(angles[order]))
        self._largest_angle = float(np.abs(angles).max(initial=0.0))

    def _check_branches(self, short_axis, short_angle, axis, angle):
        """Keep the chosen rotation branches only in the regions whose frame
        at ``rotation_branches.CHECK_TIME`` they make better than the short arcs."""
        t = rotation_branches.CHECK_TIME
        frame_chosen = self(t)
        self.set_rotations(short_axis, short_angle)
        frame_short = self(t)
        off = (angle != short_angle) | (axis != short_axis).any(axis=1)  # a half turn may only flip its axis
        keep = rotation_branches.keep_branches(self.source, self.target, self.faces, frame_short, frame_chosen,
                                               off, t, self._pairs)
        self.set_rotations(np.where(keep[:, None], axis, short_axis), np.where(keep, angle, short_angle))

    def _check_ends(self):
        """The frames at t = 0 and 1 must be the source and the target: a solve
        that misses them is ill-conditioned, and every frame would be wrong."""
        ends = self.batch([0.0, 1.0], out=np.empty((2, self.n_vertices, 3)))  # not one for _outputs to keep
        for frame, pose, name in ((ends[0], self.source, "source"), (ends[1], self.target, "target")):
            miss = self._normal.end_misses(frame, pose)  # relative to each piece's own diagonal
            worst = np.argsort(miss)[::-1][:5]
            if not (miss[worst[0]] <= END_TOLERANCE):
                raise MeshError(
                    f"the morph does not reproduce the {name} (vertex {int(worst[0])} lands "
                    f"{miss[worst[0]]:.2g} of its piece's bounding-box diagonal away; also vertices "
                    f"{worst[1:].tolist()}): the least-squares system is too ill-conditioned, usually "
                    "because of nearly flat faces; area_weighted=True may help"
                )

    def release_outputs(self):
        """Let go of the memory this morph keeps from the last batch output
        you dropped (see ``batch``); arrays you still hold are not touched."""
        self._outputs.clear()

    # -- pickling: rebuilt from the inputs, so the copy repeats the setup -------

    def __reduce__(self):
        return _rebuild, (self.source, self.target, self.faces, self._arguments)

    # -- per-frame work ---------------------------------------------------

    def _buffers(self, k, second=False):
        """This thread's frame buffers for k frames, made once and reused; on
        the CPU a batch of 2 to BATCH_CHUNK frames uses (the start of) the
        buffers of a whole chunk, so they are sized once. ``second``: the set
        of the second CPU thread of a batch (``_frame_pair``), memory of its own."""
        cache = getattr(self._local, "buffers", None)
        if cache is None:
            cache = self._local.buffers = {}
        key = (k, second) if second else k
        buffers = cache.get(key)
        if buffers is None:
            chunk = self.BATCH_CHUNK
            if self.device.is_cpu and 1 < k < chunk:
                buffers = cache[key] = self._buffers(chunk, second).prefix(k)
            else:
                f = self.faces.shape[0]
                buffers = cache[key] = FrameBuffers(k, f, self._rows, self._n_free, self.n_vertices, self.device,
                                                    self._threads)
        return buffers

    def _chunk_size(self, times):
        """Frames per chunk for ``times``: the per-face shares of a chunk stay
        within the byte budget; on the CPU, times in [0, 1] need no shares
        buffer (the native loop adds each share to its row as it is made)."""
        if self.device.is_cpu and frame_stages.in_unit_range(times):
            return self.BATCH_CHUNK
        f = self.faces.shape[0]
        budget = self.CUDA_BATCH_CHUNK_BYTES if self.device.is_cuda else self.BATCH_CHUNK_BYTES
        return max(1, min(self.BATCH_CHUNK, budget // (24 * f * self._rows)))

    def _stages(self, buffers, points_out, threads=None):
        """Every stage of the frames in ``buffers``, written to ``points_out``
        ((k, n) vec3d on the device); no host synchronisation inside. On the
        CPU a frame whose solve chooses its threads by measurement takes one
        or two threads for all its stages together, whichever made whole
        frames faster lately (``FrameBuffers.frame_choice``)."""
        d = self.device
        if threads is None and self._takes_frame_choice(buffers):
            buffers.frame_choice.timed(lambda threads: self._stages(buffers, points_out, threads))
            return
        frame_stages.face_rhs(self._faces, self._plan, buffers, d, threads=threads)
        frame_stages.gather(self._plan, buffers, d)
        if threads is None:
            self.solver.solve(buffers.rhs)
        else:
            self.solver.solve(buffers.rhs, threads=threads)
        if self._refiner is not None:
            self._refiner.refine(buffers.times, buffers.rhs, points_out)
            return
        frame_stages.scatter(self._plan, buffers, self._source_dev, self._target_dev, self._scale,
                             self._offset, points_out, d)

    def _takes_frame_choice(self, buffers):
        """Whether the frame of ``buffers`` takes one or two threads for all its
        stages by ``buffers.frame_choice``: one CPU frame, two threads allowed,
        an adaptive solver, no refiner, its time in [0, 1]."""
        return (self.device.is_cpu and buffers.k == 1 and buffers.threads == 2 and self._refiner is None
                and getattr(self.solver, "adaptive", False) and buffers.times_in_unit_range())

    def _compute(self, times, points_out=None):
        """The frames of ``times`` ((k,) float64) in this thread's buffers,
        which it returns. On CUDA one graph launch into ``buffers.points``
        (hold ``_device_lock(device)``); on the CPU the stages, written to
        ``points_out`` ((k, n) vec3d)."""
        buffers = self._buffers(times.shape[0])
        buffers.times_view[:] = times
        if not self.device.is_cuda:
            worker.note_frame()
            self._stages(buffers, points_out)
            return buffers
        frame_stages.upload_times(buffers, self.device)
        # buffers of the refinement and scratch of the solver for k frames: made
        # here, never inside a graph capture (both are looked up once made)
        if self._refiner is not None:
            self._refiner.prepare(buffers.k)
        if hasattr(self.solver, "prepare"):
            self.solver.prepare(buffers.k)
        # e.g. cuDSS, where a solve of k frames may not be capturable
        captures = getattr(self.solver, "captures", None)
        if captures is not None and not captures(buffers.k):
            self._stages(buffers, buffers.points)
            return buffers
        key = self._graph_key()
        if buffers.graph is None or buffers.graph_key != key:
            with wp.ScopedCapture(device=self.device) as capture:
                self._stages(buffers, buffers.points)
            buffers.graph, buffers.graph_key = capture.graph, key
        wp.capture_launch(buffers.graph)
        return buffers

    def _graph_key(self):
        """What a captured frame graph bakes in beyond the arrays it reads: whether it refines, and the
        refinement's settings (the set-up's checks run frames, the ends as a 2-frame batch and the branch
        check's single frames, before the refiner exists: their graphs, replayed later, would skip the
        refinement); and the solver and its ``generation`` where it has one (cuDSS: its workspace may move
        with each new number of frames, and with each solve that could not be captured)."""
        refinement = None if self._refiner is None else self._refiner.graph_key()
        return self.solver, getattr(self.solver, "generation", 0), refinement

    def _frames(self, times, out):
        """Frames for ``times`` ((k,) float64, k at most a chunk) into ``out``
        ((k, n, 3) float64 numpy, C-contiguous)."""
        if self.device.is_cuda:
            points = wp.array(out, dtype=wp.vec3d, device="cpu", copy=False)
            with _device_lock(self.device):
                wp.copy(points, self._compute(times).points)
                wp.synchronize_device(self.device)
        else:
            self._compute(times, self._buffers(times.shape[0]).points_of(out))
        self._normal.restore(out)

    def __call__(self, t, out=None):
        """The frame at time ``t`` (finite; outside [0, 1] extrapolates).

        Parameters
        ----------
        t : float
        out : (n, 3) float64 C-contiguous numpy array or None; if given, the
            frame is written there and no memory is allocated

        Returns
        -------
        (n, 3) float64 numpy array: ``out``, or a new array
        """
        t = check_time(t)
        out = check_out(out, (self.n_vertices, 3))
        self._frames(np.array([t]), out[None])
        return out

    def batch(self, ts, out=None, interpolate=True):
        """Frames for many times: per chunk of frames, one launch over frames x
        faces and one solve that reads the factor once for all of them.

        Many times in [0, 1] (without ``refine``) are interpolated where that
        saves at least half the solves: frames solved at a few Chebyshev
        points in t, the rest of the times by the polynomial through them
        (``warpmorph.frame.interpolation``; K points for a bound of 1e-11 on
        each face's share, 12 to 15 on the project's meshes). One requested time is
        also solved and compared; past 1e-10 of the bounding box every frame
        is solved instead (beyond 1e-10: what the coordinates cannot hold far
        from the origin). Interpolated frames agree with ``morph(t)`` to
        round-off (5e-15 to 1.1e-13 of the bounding box on the project's meshes), not bitwise;
        times at a point, such as 0 and 1 where they bound the batch, are the
        solved frames.

        Parameters
        ----------
        ts : (k,) array_like of finite floats
        out : (k, n, 3) float64 C-contiguous numpy array or None
        interpolate : bool, False: every frame solved on its own (each
            bitwise the frame ``morph(t)`` gives)

        Returns
        -------
        (k, n, 3) float64 numpy array: ``out``, or a new array; from 4 MB to
            512 MB, once you have dropped an earlier one of the same shape
            (the array and all its views), it is that one's memory handed out
            again, already paged in (``warpmorph.frame.output.ReusedFrames``;
            the morph keeps at most one such block, until
            ``release_outputs()`` or the morph goes)
        """
        times = check_times(ts)
        shape = (times.size, self.n_vertices, 3)
        interpolate = check_flag(interpolate, "interpolate")
        out = self._outputs.new(shape) if out is None else check_out(out, shape)
        nodes = self._interpolation_nodes(times) if interpolate else None
        if nodes is None or not self._interpolated(times, nodes, out):
            self._solved(times, out)
        return out

    def _interpolation_nodes(self, times):
        """The Chebyshev nodes ((K,) float64) for a batch of ``times``, or None
        where it is solved frame by frame: a refinement (not smooth in t), a
        time outside [0, 1] (the stretch is clamped there), or too few times
        for the nodes to save half the solves."""
        if self._refiner is not None or times.size == 0 or not frame_stages.in_unit_range(times):
            return None
        start, end = float(times.min()), float(times.max())
        count = interpolation.node_count(self._largest_angle, end - start)
        if (count is None or end == start
                or np.unique(times).size < interpolation.TIMES_PER_SOLVED_FRAME * (count + 1)):
            return None
        return interpolation.chebyshev_nodes(start, end, count)

    def _interpolated(self, times, nodes, out):
        """The frames of ``times`` into ``out`` by interpolation through
        ``nodes``; False (``out`` then unspecified) where the check time's
        solved frame disagrees (see ``batch``)."""
        weights = interpolation.interpolation_weights(nodes, times)
        if not np.isfinite(weights).all():
            return False
        check = interpolation.check_index(nodes, times)
        solve_at = nodes if check is None else np.append(nodes, times[check])
        solved = self._solved(solve_at, self._node_frames(solve_at.size))
        count = nodes.size
        interpolation.combine(weights, solved[:count], out, self._threads if self.device.is_cpu else None, bare=check)
        if check is not None:
            # in differences from the first node's frame, as combined; beyond the tolerance, what the solved
            # frames' coordinates cannot hold far from the origin (their round-off, each node's and the check's)
            miss = self._normal.end_misses(out[check], solved[count] - solved[0])
            digits = self._normal.end_misses(solved[count] * interpolation.FRAME_ROUND_OFF, 0.0)
            if not (miss <= interpolation.CHECK_TOLERANCE + digits).all():
                return False
            out[times == times[check]] = solved[count]
        node = interpolation.node_of(nodes, times)
        out[node >= 0] = solved[node[node >= 0]]  # times at nodes: the solved frames themselves
        return True

    def _node_frames(self, count):
        """This thread's (count, n, 3) float64 array for the solved frames of an
        interpolated batch, kept (at its largest) between batches."""
        frames = getattr(self._local, "node_frames", None)
        if frames is None or frames.shape[0] < count:
            frames = self._local.node_frames = new_frames((count, self.n_vertices, 3))
        return frames[:count]

    def _solved(self, times, out):
        """Every frame of ``times`` ((k,) float64) solved, into ``out`` ((k, n, 3)
        float64 numpy, C-contiguous), which it returns."""
        step = self._chunk_size(times)
        if (self.device.is_cpu and self._refiner is None and self._two_sets
                and frame_stages.pair_pays(self.faces.shape[0], times, self._threads, step)):
            step *= 2  # two chunks at once, one a thread (this pays even with the other core busy: bench/NOTES.md)
            for start in range(0, times.size, step):
                self._frame_pair(times[start:start + step], out[start:start + step])
            return out
        for start in range(0, times.size, step):
            self._frames(times[start:start + step], out[start:start + step])
        return out

    def _frame_pair(self, times, out):
        """CPU frames for ``times`` ((k,) float64 in [0, 1], 2 <= k <= two
        chunks) into ``out`` ((k, n, 3) float64 numpy, C-contiguous) as two
        sets of frames, the first half and the rest, each through every stage
        on a thread of its own: nothing shared, so each frame is the one its
        own set alone would give (the thread-split solve's only where the
        solver has no ``solve_pair``)."""
        worker.note_frame()
        half = (times.shape[0] + 1) // 2
        first, second = self._buffers(half), self._buffers(times.shape[0] - half, second=True)
        first.times_view[:] = times[:half]
        second.times_view[:] = times[half:]
        points, points_b = first.points_of(out[:half]), second.points_of(out[half:])
        d = self.device
        frame_stages.face_rhs(self._faces, self._plan, first, d, second=second)
        solve_pair = getattr(self.solver, "solve_pair", None)
        if solve_pair is not None:
            solve_pair(first.rhs, second.rhs)
        else:
            self.solver.solve(first.rhs)
            self.solver.solve(second.rhs)
        frame_stages.scatter(self._plan, first, self._source_dev, self._target_dev, self._scale, self._offset,
                             points, d, second=second, points_b=points_b)
        self._normal.restore(out)

    def frame_on_device(self, t, out=None):
        """The frame at ``t`` as a Warp array on the morph's device, computed
        there end to end (on CUDA: one graph launch, no copy to the host).

        torch and JAX take it without a copy: ``torch.from_dlpack(frame)``,
        ``jax.dlpack.from_dlpack(frame)`` (shape (n, 3) float64).

        Parameters
        ----------
        t : float
        out : (n,) vec3d Warp array on the device, or None (a new array)

        Returns
        -------
        (n,) vec3d Warp array
        """
        t = check_time(t)
        n = self.n_vertices
        if out is None:
            out = wp.empty(n, dtype=wp.vec3d, device=self.device)
        elif not isinstance(out, wp.array):
            raise ValueError(f"out must be a ({n},) vec3d Warp array on {self.device}, got {type(out).__name__}")
        elif out.shape != (n,) or out.dtype != wp.vec3d or out.device != self.device or not out.is_contiguous:
            raise ValueError(f"out must be a contiguous ({n},) vec3d Warp array on {self.device}, got "
                             f"{'' if out.is_contiguous else 'a strided '}{out.shape} "
                             f"{wp.types.type_repr(out.dtype)} on {out.device}")
        if self.device.is_cuda:
            with _device_lock(self.device):
                wp.copy(out, self._compute(np.array([t])).points, count=n)
        else:
            self._compute(np.array([t]), wp.array(ptr=out.ptr, dtype=wp.vec3d, shape=(1, n), device=self.device))
        if self._normal.per_piece:  # pieces far apart: back to the caller's coordinates through the host
            out.assign(self._normal.restore(out.numpy().reshape(1, n, 3))[0])
        return out

    def time_stages(self, t=0.37, repeats=7):
        """Median wall time of each stage of one frame, in seconds (for
        benchmarks; kernels compiled first). The stages and the whole frame
        are timed in turn, ``repeats`` rounds, so that load on the machine
        hits them alike; on the CPU the stages take the threads the whole
        frame takes now (``FrameBuffers.frame_choice``).

        Returns
        -------
        dict: "face_rhs", "gather", "solve", "scatter", "whole" (``self(t)``),
        (on the CPU, for t in [0, 1], face_rhs includes the gather, which is
        then about 0)
        and on CUDA "whole_on_device" (the graph alone, frame kept on the device)
        """
        d = self.device
        out = np.empty((1, self.n_vertices, 3))
        self._frames(np.array([t]), out)
        buffers = self._buffers(1)
        points = buffers.points if d.is_cuda else wp.array(out, dtype=wp.vec3d, device="cpu", copy=False)
        threads = buffers.frame_choice.best() if self._takes_frame_choice(buffers) else None
        solve_options = {} if threads is None else {"threads": threads}
        fns = {
            "face_rhs": lambda: frame_stages.face_rhs(self._faces, self._plan, buffers, d, threads=threads),
            "gather": lambda: frame_stages.gather(self._plan, buffers, d),
            "solve": lambda: self.solver.solve(buffers.rhs, **solve_options),
            "scatter": lambda: frame_stages.scatter(self._plan, buffers, self._source_dev, self._target_dev,
                                                    self._scale, self._offset, points, d),
            "whole": lambda: self(t, out=out[0]),
        }
        runs = {name: [] for name in fns}
        for _ in range(repeats):
            for name, fn in fns.items():
                runs[name].append(median_seconds(fn, 1, d))
        stages = {name: float(np.median(r)) for name, r in runs.items()}
        if d.is_cuda:
            with _device_lock(d):
                stages["whole_on_device"] = median_seconds(lambda: self._compute(np.array([t])), repeats, d)
        return stages

    def transforms(self, t):
        """The interpolated per-face transforms ``A_j(t)``, shape (f, 3, 3)."""
        t = check_time(t)
        d = self.device
        f = self.faces.shape[0]
        out = wp.empty((1, f), dtype=wp.mat33d, device=d)
        times = wp.array([t], dtype=wp.float64, device=d)
        wp.launch(frame_kernels.interpolated_transforms_kernel, dim=(1, f),
                  inputs=[times, self._faces.axis, self._faces.angle, self._faces.stretch, self._faces.stretch_basis,
                          self._faces.stretch_values, self._faces.linear_blend],
                  outputs=[out], device=d)
        return out.numpy()[0][self._face_rank]

    @property
    def rotation_angles(self):
        """Per-face rotation angle of the source-to-target map, radians, shape (f,);
        on the chosen branch (above pi where a face turns the long way round)."""
        return self._faces.angle.numpy()[self._face_rank]

    @property
    def rotation_axes(self):
        """Per-face unit rotation axis of the source-to-target map, shape (f, 3)."""
        return self._faces.axis.numpy()[self._face_rank]


_DEVICE_LOCKS = {}
_DEVICE_LOCKS_GUARD = threading.Lock()


def _device_lock(device):
    """One lock per CUDA device, held while a frame is put on its stream: a
    graph captured from one thread would otherwise take in another thread's
    launches on the same stream. The GPU runs one stream's work in order
    anyway, so the lock costs no throughput."""
    with _DEVICE_LOCKS_GUARD:
        return _DEVICE_LOCKS.setdefault(device.alias, threading.Lock())


def _rebuild(source, target, faces, arguments):
    return ARAPMorph(source, target, faces, **arguments)


def _faces_in_row_order(unknowns, free_index, position):
    """Faces sorted by the lowest solver row among their unknowns (faces with
    none last), shape (f,)."""
    row = free_index[unknowns]
    # int64 explicitly: numpy >= 2.5 keeps int32 here and the int64 sentinel overflows it
    row = np.where(row >= 0, np.asarray(position, dtype=np.int64)[np.maximum(row, 0)], np.iinfo(np.int64).max)
    return np.argsort(row.min(axis=1), kind="stable")


def _unknown_points(points, faces, free):
    """A position for each free unknown: the vertex's own, or for an extra
    vertex (unknown n + j) its face's centroid; shape (len(free), 3)."""
    return np.concatenate([points, points[faces].mean(axis=1)])[free]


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


# A tetrahedron and a turned, stretched copy: the smallest morph that runs every kernel.
_TETRAHEDRON = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
_TETRAHEDRON_FACES = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
_QUARTER_TURN = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def load_kernels(device=None, refine=None):
    """Compile (the first time) or load from the cache every kernel a morph runs, now.

    Warp compiles a kernel module when it is first launched: seconds on a
    CPU, once, then it loads from the kernel cache (see ``warpmorph.runtime.init_warp``) in
    milliseconds. Call this first to keep that cost out of timings; it morphs
    a tetrahedron on ``device``, one frame and a batch of two, and, with
    ``refine="shells"``, one refined frame.

    Parameters
    ----------
    device : str or None, Warp device ("cpu", "cuda:0", None = Warp's default)
    refine : None or "shells": also the refinement's kernels

    Returns
    -------
    float, seconds taken
    """
    start = time.perf_counter()
    target = _TETRAHEDRON @ _QUARTER_TURN.T * np.array([1.5, 1.0, 0.8])
    morph = ARAPMorph(_TETRAHEDRON, target, _TETRAHEDRON_FACES, device=device)
    morph(0.5)
    morph.batch([0.25, 0.75])
    if refine is not None:
        ARAPMorph(_TETRAHEDRON, target, _TETRAHEDRON_FACES, device=device, refine=refine)(0.5)
    return time.perf_counter() - start
