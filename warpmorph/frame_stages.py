"""The stages of a frame, each a kernel launch over arrays made once:

    t -> A_j(t) c_k for every face (face_rhs) -> g(t) (gather) -> solve -> scatter

A :class:`FrameBuffers` holds one set of per-frame arrays for ``k`` frames at
once. On CUDA the stages of a buffer set are captured once in a CUDA graph
and replayed; the time goes in through a pinned host array that the graph
copies.
"""

import warp as wp

from .kernels import frame as frame_kernels


class FrameBuffers:
    """Per-frame arrays for ``k`` frames.

    Attributes
    ----------
    times_host : (k,) float64 on the CPU (pinned when the kernels run on CUDA)
    times : (k,) float64 on the kernels' device (``times_host`` itself on the CPU)
    contrib : (f * rows, k) vec3d, each face's shares ``A_j(t) c_k``
    rhs : (m, k) vec3d, ``g(t)``, then the solution, in the solver's order
    points : (k, n) vec3d on the device, the frames (CUDA only; on the CPU
        the scatter writes into the caller's array)
    graph : the captured CUDA graph of all stages, or None
    """

    def __init__(self, k, n_faces, rows, n_free, n_vertices, device):
        on_gpu = device.is_cuda
        self.k = k
        self.times_host = wp.empty(k, dtype=wp.float64, device="cpu", pinned=on_gpu)
        self.times = wp.empty(k, dtype=wp.float64, device=device) if on_gpu else self.times_host
        self.contrib = wp.empty((n_faces * rows, k), dtype=wp.vec3d, device=device)
        self.rhs = wp.empty((n_free, k), dtype=wp.vec3d, device=device)
        self.points = wp.empty((k, n_vertices), dtype=wp.vec3d, device=device) if on_gpu else None
        self.graph = None


def upload_times(buffers, device):
    """Copy the pinned host times to the device (on CUDA)."""
    if device.is_cuda:
        wp.copy(buffers.times, buffers.times_host)


def face_rhs(faces, buffers, device):
    """``A_j(t) c_k`` for each face and frame."""
    wp.launch(frame_kernels.face_rhs_kernel, dim=(faces.coef.shape[0], buffers.k),
              inputs=[buffers.times, faces.axis, faces.angle, faces.coef, faces.stretched_coef,
                      faces.stretch_basis, faces.stretch_values, faces.linear_blend],
              outputs=[buffers.contrib], device=device)


def gather(plan, buffers, device):
    """``g(t)``: each solver row sums its faces' shares, less the anchors' pull."""
    wp.launch(frame_kernels.gather_rhs_kernel, dim=(buffers.rhs.shape[0], buffers.k),
              inputs=[buffers.times, buffers.contrib, plan.slot_offsets, plan.slots,
                      plan.anchor_rhs_source, plan.anchor_rhs_target],
              outputs=[buffers.rhs], device=device)


def scatter(plan, buffers, source, target, scale, offset, points_out, device):
    """Solutions into vertex order and the caller's coordinates, fixed
    vertices on their linear paths; ``points_out`` (k, n) vec3d on ``device``."""
    wp.launch(frame_kernels.scatter_solution_kernel, dim=(points_out.shape[1], buffers.k),
              inputs=[buffers.times, buffers.rhs, plan.solution_row, source, target,
                      wp.float64(scale), wp.vec3d(*offset)],
              outputs=[points_out], device=device)
