"""Input checks: every problem is a :class:`MeshError` naming the offending
vertices or faces."""

import numpy as np

from .errors import MeshError

#: A face whose frame ``[p_b - p_a, p_c - p_a, p_e - p_a]`` (the extra vertex
#: included, see DESIGN.md) has a (Frobenius) condition number above this, or has
#: zero area, is degenerate. Thin faces below it morph correctly (the robust
#: path gives them weights that fall with the square of their condition
#: number, ``warpmorph.setup.robust``); at 1e12 a frame's inverse still has about
#: four correct digits, and the thinness is no longer told apart from the
#: rounding of the coordinates.
MAX_FRAME_CONDITION = 1e12

#: Every morph accepts times with ``|t| <= MAX_ABS_TIME`` (key times of a
#: keyframe morph too). Up to here an ARAP frame is finite and matches the
#: numpy reference to about 2e-11 relative (measured on a rotated, stretched
#: icosphere); beyond it the rotation angle ``t * theta`` keeps fewer and
#: fewer correct digits (5e-8 at 1e9, 6 % at 1e15) and at about 1e307 the
#: frame overflows to NaN. A linear frame ``p + t (q - p)`` is finite here
#: for any coordinates below about 1e300.
MAX_ABS_TIME = 1e6

_MAX_LISTED = 10


def _listing(indices):
    indices = np.asarray(indices).ravel()
    shown = ", ".join(str(int(i)) for i in indices[:_MAX_LISTED])
    more = f" and {len(indices) - _MAX_LISTED} more" if len(indices) > _MAX_LISTED else ""
    return shown + more


def _as_array(values, name):
    """``np.asarray`` with a MeshError for ragged or otherwise unshaped input."""
    try:
        return np.asarray(values)
    except (ValueError, TypeError) as exc:
        raise MeshError(f"{name} is not a rectangular array of numbers ({exc})") from None


def check_points(points, name="points"):
    """Vertex positions as a new ``(n, 3)`` float64 array, finite.

    Parameters
    ----------
    points : (n, 3) array_like of real numbers
    name : str, used in error messages ("source", "target")
    """
    arr = _as_array(points, name)
    if arr.dtype == object or arr.dtype.kind not in "fiu":
        raise MeshError(f"{name}: vertex coordinates must be real numbers, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise MeshError(f"{name}: vertices must have shape (n, 3), got {arr.shape}")
    arr = np.array(arr, dtype=np.float64, order="C", copy=True)  # later changes by the caller don't reach us
    bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
    if bad.size:
        raise MeshError(f"{name}: NaN or infinite coordinates at vertex {_listing(bad)}")
    return arr


def check_faces(faces, n_vertices):
    """Faces as a new ``(f, 3)`` int32 array of valid, distinct vertex indices."""
    arr = _as_array(faces, "faces")
    if arr.dtype == object or arr.dtype.kind not in "iu":
        raise MeshError(f"faces must be an integer array, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise MeshError(f"faces must have shape (f, 3) (triangles), got {arr.shape}")
    if arr.shape[0] == 0:
        raise MeshError("the mesh has no faces")
    out_of_range = np.flatnonzero(((arr < 0) | (arr >= n_vertices)).any(axis=1))
    if out_of_range.size:
        j = out_of_range[0]
        raise MeshError(
            f"face {_listing(out_of_range)}: vertex index out of range [0, {n_vertices}) "
            f"(face {j} is {arr[j].tolist()})"
        )
    arr = np.array(arr, dtype=np.int32, order="C", copy=True)
    repeated = np.flatnonzero((arr[:, 0] == arr[:, 1]) | (arr[:, 1] == arr[:, 2]) | (arr[:, 0] == arr[:, 2]))
    if repeated.size:
        j = repeated[0]
        raise MeshError(f"face {_listing(repeated)}: repeats a vertex (face {j} is {arr[j].tolist()})")
    return arr


def check_nondegenerate(points, faces, name="points"):
    """Raise a MeshError naming ``name`` and the faces when any face of
    ``points`` has zero area or collinear corners (see :func:`degenerate_faces`).

    Parameters
    ----------
    points : (n, 3) float64, checked vertex positions
    faces : (f, 3) int, checked faces
    name : str, the mesh in error messages ("source", "key 2")
    """
    bad = degenerate_faces(points, faces)
    if bad.size:
        raise MeshError(f"{name}: zero-area, collinear or too thin (frame condition number above "
                        f"{MAX_FRAME_CONDITION:g}) face {_listing(bad)}")


def degenerate_faces(points, faces):
    """Indices of faces with zero area or a frame too ill-conditioned to invert, shape (d,).

    The frame's Frobenius condition number ``|P|_F |P^-1|_F`` (``P^-1`` from
    cofactors) grows as the inverse of the face's thinness (doubled area over
    longest edge squared); see ``MAX_FRAME_CONDITION``. The test is scale-free:
    each face's edges are divided by their largest coordinate difference
    first, so a mesh scaled by 1e-150 or 1e150 has the same degenerate faces
    as the mesh itself (no underflow or overflow of the squared lengths).
    """
    a, b, c = points[faces[:, 0]], points[faces[:, 1]], points[faces[:, 2]]
    scale = np.max([np.abs(e).max(axis=1) for e in (b - a, c - b, a - c)], axis=0)
    scale = np.where(scale > 0, scale, 1.0)[:, None]  # all corners on one point: edges stay 0
    e1, e2 = (b - a) / scale, (c - a) / scale
    normal = np.cross(e1, e2)
    doubled_area = np.linalg.norm(normal, axis=1)
    flat = ~(doubled_area > 0.0)
    mean_edge = (np.linalg.norm(e1, axis=1) + np.linalg.norm(e2, axis=1) + np.linalg.norm(e2 - e1, axis=1)) / 3.0
    e3 = (e1 + e2) / 3.0 + (mean_edge / np.where(flat, 1.0, doubled_area))[:, None] * normal
    cofactors = np.stack([np.cross(e2, e3), np.cross(e3, e1), normal], axis=1)
    det = np.abs(np.einsum("fk,fk->f", e1, cofactors[:, 0]))
    norm = np.sqrt(np.einsum("fk,fk->f", e1, e1) + np.einsum("fk,fk->f", e2, e2) + np.einsum("fk,fk->f", e3, e3))
    inverse_norm = np.sqrt(np.einsum("fij,fij->f", cofactors, cofactors))
    well_conditioned = norm * inverse_norm < MAX_FRAME_CONDITION * det
    return np.flatnonzero(flat | ~well_conditioned)


def check_pair(source, target, faces, names=("source", "target")):
    """Check a conforming pair and return it as float64, float64, int32 arrays.

    Parameters
    ----------
    source, target : (n, 3) array_like, vertex positions
    faces : (f, 3) array_like of int, shared by both meshes
    names : (str, str), what error messages call the two meshes
        (a keyframe morph passes "key 1", "key 2")

    Raises
    ------
    MeshError
        for any problem, naming the faces or vertices concerned.
    """
    source_name, target_name = names
    source = check_points(source, source_name)
    target = check_points(target, target_name)
    if source.shape != target.shape:
        raise MeshError(
            f"{source_name} has {source.shape[0]} vertices but {target_name} has {target.shape[0]}: "
            "the meshes do not conform"
        )
    faces = check_faces(faces, source.shape[0])
    check_nondegenerate(source, faces, source_name)
    check_nondegenerate(target, faces, target_name)
    return source, target, faces


def check_anchor(anchor, n_vertices):
    """A vertex index in range, as int."""
    if isinstance(anchor, (bool, np.bool_)) or not isinstance(anchor, (int, np.integer)):
        raise MeshError(f"anchor must be a vertex index (int), got {anchor!r}")
    if not 0 <= anchor < n_vertices:
        raise MeshError(f"anchor {anchor} is out of range [0, {n_vertices})")
    return int(anchor)


def _out_of_range(value):
    value = float(value)
    return ValueError(
        f"t = {value!r} is outside the accepted range [-{MAX_ABS_TIME:g}, {MAX_ABS_TIME:g}] "
        "(|t| <= warpmorph.mesh_checks.MAX_ABS_TIME)"
    )


def check_flag(value, name):
    """``value`` as a bool where it is one (Python's or numpy's); ValueError naming ``name`` otherwise."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ValueError(f"{name} must be True or False, got {value!r}")


def check_times(ts):
    """Times as a 1-D float64 array of finite numbers with ``|t| <= MAX_ABS_TIME``
    (ValueError otherwise, naming the first bad position)."""
    try:
        arr = np.asarray(ts)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"t must be a sequence of numbers ({exc})") from None
    if arr.dtype == object or arr.dtype.kind not in "fiu":
        raise ValueError(f"t must be real numbers, got dtype {arr.dtype}")
    arr = np.atleast_1d(arr.astype(np.float64))
    if arr.ndim != 1:
        raise ValueError(f"t must be a number or a 1-D sequence of numbers, got shape {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise ValueError(f"t must be finite, got {arr[bad[0]]} at position {bad[0]}")
    far = np.flatnonzero(np.abs(arr) > MAX_ABS_TIME)
    if far.size:
        raise ValueError(f"{_out_of_range(arr[far[0]])} at position {far[0]}")
    return arr


def check_time(t):
    """One finite time with ``|t| <= MAX_ABS_TIME``, as float (ValueError otherwise)."""
    if type(t) in _PLAIN_TIMES and -MAX_ABS_TIME <= t <= MAX_ABS_TIME:  # NaN fails the comparison
        return float(t)  # no numpy calls: 25-30 us of a 0.7 ms frame where its code had left the caches
    if isinstance(t, (bool, np.bool_, str, bytes)):
        raise ValueError(f"t must be a real number, got {t!r}")
    if np.ndim(t) != 0:
        raise ValueError(f"t must be a single number, got shape {np.shape(t)}")
    if np.iscomplexobj(t):
        raise ValueError(f"t must be a real number, got {t!r}")
    try:
        value = float(t)
    except (TypeError, ValueError):
        raise ValueError(f"t must be a real number, got {t!r}") from None
    except OverflowError:  # an int beyond any float
        raise ValueError(f"t is outside the accepted range [-{MAX_ABS_TIME:g}, {MAX_ABS_TIME:g}] "
                         "(|t| <= warpmorph.mesh_checks.MAX_ABS_TIME)") from None
    if not np.isfinite(value):
        raise ValueError(f"t must be finite, got {value}")
    if abs(value) > MAX_ABS_TIME:
        raise _out_of_range(value)
    return value


_PLAIN_TIMES = (float, int, np.float64)
_FLOAT64 = np.dtype(np.float64)


def check_out(out, shape):
    """A caller's output array for frames of ``shape``, or a new one.

    Parameters
    ----------
    out : numpy array or None; must be float64, C-contiguous, writeable, of ``shape``
    shape : tuple of int

    Returns
    -------
    numpy array of ``shape``
    """
    if out is None:
        return np.empty(shape)
    if type(out) is np.ndarray and out.dtype is _FLOAT64 and out.shape == tuple(shape):
        flags = out.flags
        if flags.c_contiguous and flags.writeable:
            return out
    if not isinstance(out, np.ndarray):
        raise ValueError(f"out must be a numpy array of shape {shape} and dtype float64, got {type(out).__name__}")
    problems = []
    if out.shape != tuple(shape):
        problems.append(f"shape {out.shape}, need {tuple(shape)}")
    if out.dtype != np.float64:
        problems.append(f"dtype {out.dtype}, need float64")
    if not out.flags.c_contiguous:
        problems.append("not C-contiguous")
    if not out.flags.writeable:
        problems.append("read-only")
    if problems:
        raise ValueError("out does not fit the frames: " + "; ".join(problems))
    return out
