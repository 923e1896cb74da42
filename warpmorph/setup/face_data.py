"""Per-face arrays made once by the setup kernels: the fits, their polar
decompositions and the least-squares coefficient rows."""

from dataclasses import dataclass

import numpy as np
import warp as wp

from ..kernels import face_setup


@dataclass
class FaceTransforms:
    """What a frame needs of each face, on the kernels' device (f faces,
    ``rows`` = 3 for the reduced system, 4 for the full one).

    Attributes
    ----------
    axis : (f,) vec3d, unit rotation axis of ``R_j``
    angle : (f,) float64, rotation angle of ``R_j``, radians (on the chosen branch)
    stretch : (f,) mat33d, symmetric ``S_j``, ``A_j = R_j S_j``
    stretch_basis : (f,) mat33d, ``V``: ``S_j = V diag(sigma) V^T``
    stretch_values : (f,) vec3d, ``sigma`` (negative on an inverted face)
    det : (f,) float64, ``det A_j``
    linear_blend : (f,) int32, 1 on faces that take ``(1-t) I + t A_j`` at every t
        (the robust path's treated faces: their ``angle`` is 0, ``stretch`` is ``A_j``)
    coef : (f, rows) vec3d, ``w_j c_k``, the face's coefficient rows times its weight
        (they sum to zero over a face's rows: its fit ignores a translation)
    stretched_coef : (f, rows) vec3d, ``w_j S_j c_k``
    coef_tail, stretched_coef_tail : (f, rows - 1) vec3d, the same without
        the first row, contiguous (the CPU face loop's: ``tail_rows``), or None
    """

    axis: wp.array
    angle: wp.array
    stretch: wp.array
    stretch_basis: wp.array
    stretch_values: wp.array
    det: wp.array
    linear_blend: wp.array = None
    coef: wp.array = None
    stretched_coef: wp.array = None
    coef_tail: wp.array = None
    stretched_coef_tail: wp.array = None

    def tail_rows(self):
        """``coef_tail`` and ``stretched_coef_tail``, made on first use from
        ``coef`` and ``stretched_coef`` (which must not change after that):
        the CPU face loop reads these and makes the first row's share as minus
        the sum of the others."""
        if self.coef_tail is None:
            self.coef_tail, self.stretched_coef_tail = (
                wp.array(np.ascontiguousarray(a.numpy()[:, 1:]), dtype=wp.vec3d, device=a.device)
                for a in (self.coef, self.stretched_coef))
        return self.coef_tail, self.stretched_coef_tail

    def reordered(self, order):
        """The same faces in the order ``order`` ((f,) int: new face i is old face order[i])."""
        fields = {}
        for name, value in vars(self).items():
            fields[name] = None if value is None else wp.array(value.numpy()[order], dtype=value.dtype,
                                                               device=value.device)
        return FaceTransforms(**fields)


def affine_fits(source, target, faces, device):
    """Each face's affine fit ``A_j = Q_j P_j^-1``.

    Parameters
    ----------
    source, target : (n, 3) float64, vertex positions
    faces : (f, 3) int
    device : Warp device

    Returns
    -------
    affine, frame_inv : (f,) mat33d Warp arrays, ``A_j`` and ``P_j^-1``
    """
    f = faces.shape[0]
    d = device
    frame_inv = wp.empty(f, dtype=wp.mat33d, device=d)
    affine = wp.empty(f, dtype=wp.mat33d, device=d)
    wp.launch(face_setup.affine_fit_kernel, dim=f,
              inputs=[wp.array(source, dtype=wp.vec3d, device=d), wp.array(target, dtype=wp.vec3d, device=d),
                      wp.array(faces, dtype=wp.vec3i, device=d)],
              outputs=[frame_inv, affine], device=d)
    return affine, frame_inv


def polar_decompositions(affine):
    """``A_j = R_j S_j`` for each face: FaceTransforms without coefficient rows."""
    f = affine.shape[0]
    d = affine.device
    out = FaceTransforms(*(wp.empty(f, dtype=t, device=d)
                           for t in (wp.vec3d, wp.float64, wp.mat33d, wp.mat33d, wp.vec3d, wp.float64)),
                         linear_blend=wp.zeros(f, dtype=wp.int32, device=d))
    wp.launch(face_setup.polar_decomposition_kernel, dim=f, inputs=[affine],
              outputs=[out.axis, out.angle, out.stretch, out.stretch_basis, out.stretch_values, out.det], device=d)
    return out


def add_coefficient_rows(transforms, frame_inv, weight, rows):
    """Fill ``transforms.coef`` and ``stretched_coef`` for face weights
    ``weight`` ((f,) float64 numpy) and ``rows`` (3: reduced, 4: full)."""
    f = frame_inv.shape[0]
    d = frame_inv.device
    transforms.coef = wp.empty((f, rows), dtype=wp.vec3d, device=d)
    transforms.stretched_coef = wp.empty((f, rows), dtype=wp.vec3d, device=d)
    wp.launch(face_setup.coefficient_rows_kernel, dim=f,
              inputs=[frame_inv, transforms.stretch, wp.array(np.asarray(weight, dtype=np.float64),
                                                               dtype=wp.float64, device=d), int(rows == 3)],
              outputs=[transforms.coef, transforms.stretched_coef], device=d)
