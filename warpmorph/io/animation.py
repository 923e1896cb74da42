"""One-file animations: every frame of a morph in one glTF binary, USD stage or npz archive.

- **glb** (binary glTF 2.0): the first frame is the base mesh (``POSITION``
  and ``NORMAL`` float32, ``indices``), frame ``i`` is morph target ``i``
  (``POSITION`` and ``NORMAL`` deltas from the base, float32; a target is
  stored sparse where that is smaller), and one animation drives the morph
  weights: at time ``i / fps`` target ``i`` has weight 1 and every other
  weight is 0. The sampler is ``LINEAR``, so frame ``i`` plays exactly at
  ``i / fps`` and a player running at a higher rate blends the two
  neighbouring frames linearly in between (never more than two weights are
  non-zero at once). ``mesh.weights`` is all zero: a viewer that ignores the
  animation shows frame 0. Normals are area-weighted vertex normals of each
  frame, so viewers shade it smooth. Coordinates are float32 (glTF has no
  float64 vertex type): about 7 significant digits. A glb file holds at most
  4 GiB; more than 256 targets raise :class:`ManyTargetsWarning`.
- **usd** (needs ``pip install "warpmorph[usd]"``, i.e. usd-core): one
  ``UsdGeom.Mesh`` at ``/Morph/Mesh`` with time-sampled ``points`` (float32)
  and ``extent`` at time codes ``0 .. k-1``, the stage's
  ``timeCodesPerSecond`` and ``framesPerSecond`` set to ``fps``, start and end
  time codes, up axis Y. ``.usdz``: the same stage (as usdc) in a USDZ package.
- **npz**: arrays ``frames`` (k, n, 3) float64, ``times`` (k,) float64 (the
  morph times ``t``), ``faces`` (f, 3) int32 and ``fps`` (a float64 scalar).

Frames stream: given a morph, the frames are computed and written a chunk
at a time, so memory does not grow with the number of frames (glb and npz:
a few chunks of frames and about a kilobyte of glTF JSON a frame; usd-core
keeps every frame's float32 points until the stage is saved, 12 bytes a
vertex a frame, bounded by :data:`MAX_USD_BYTES`). Every size is checked
before any frame is computed.

Every file is written under a temporary name in its folder and renamed when
complete (:func:`warpmorph.io.frames.atomic_output`), so a failed or interrupted
write leaves no file and no temporary file behind.
"""

import json
import os
import shutil
import struct
import warnings
import zipfile

import numpy as np
import scipy.sparse

from ..mesh_checks import check_faces, check_times
from .frames import atomic_output, scratch_file

#: One-file animation formats.
ANIMATION_FORMATS = ("glb", "usd", "npz")

#: Animation file suffixes and the format each writes.
SUFFIX_FORMATS = {".glb": "glb", ".usd": "usd", ".usda": "usd", ".usdc": "usd", ".usdz": "usd", ".npz": "npz"}

_USD_MISSING = 'writing USD animations needs usd-core: pip install "warpmorph[usd]"'

#: The largest glb file: its header stores the length in 32 bits.
MAX_GLB_BYTES = 2**32 - 1
#: usd-core holds every frame's float32 points in memory until it saves the stage.
MAX_USD_BYTES = 2 * 2**30
#: Viewers (three.js, Babylon.js, ...) warn about or drop morph targets beyond this many.
MANY_TARGETS = 256
#: Frames computed and encoded at a time when frames come from a morph.
CHUNK_FRAMES = 16


class ManyTargetsWarning(UserWarning):
    """A glb with more than :data:`MANY_TARGETS` morph targets: many viewers warn or drop some."""


def animation_format(path, file_format=None):
    """The format a call of :func:`write_animation` would write, checked up front.

    Parameters
    ----------
    path : str or os.PathLike, the output file
    file_format : "glb", "usd", "npz" or None (from the suffix of ``path``:
        ``.glb``; ``.usd``, ``.usda``, ``.usdc``, ``.usdz``; ``.npz``)

    Returns
    -------
    str, one of ``ANIMATION_FORMATS``

    Raises
    ------
    ValueError for an unknown format or suffix (and for "usd" with a suffix
    other than .usd, .usda, .usdc, .usdz); ImportError for "usd" when usd-core
    is not installed.
    """
    if file_format is None:
        suffix = os.path.splitext(os.fspath(path))[1].lower()
        if suffix not in SUFFIX_FORMATS:
            raise ValueError(
                f"cannot tell the animation format of {os.fspath(path)!r} from its suffix {suffix!r}; "
                f"use one of {', '.join(SUFFIX_FORMATS)} or pass file_format ({', '.join(ANIMATION_FORMATS)})"
            )
        fmt = SUFFIX_FORMATS[suffix]
    else:
        fmt = str(file_format).lower().lstrip(".")
        if fmt not in ANIMATION_FORMATS:
            raise ValueError(f"unknown animation format {file_format!r}; choose one of {', '.join(ANIMATION_FORMATS)}")
    if fmt == "usd":
        suffix = os.path.splitext(os.fspath(path))[1].lower()
        if SUFFIX_FORMATS.get(suffix) != "usd":
            # USD picks the reader of a layer by its file name
            raise ValueError(f"a USD file needs the suffix .usd, .usda, .usdc or .usdz, got {os.fspath(path)!r}")
        _import_usd()
    return fmt


def write_animation(path, frames, faces, times, fps=24.0, file_format=None, on_frame=None):
    """Write the frames of a morph as one animation file, atomically.

    Parameters
    ----------
    path : str or os.PathLike, the output file (its folder must exist)
    frames : (k, n, 3) array_like of float, vertex positions of each frame,
        k >= 1; or a morph (anything with ``batch(ts)`` and ``n_vertices``,
        :class:`warpmorph.Morph`): its frames at ``times`` are computed
        :data:`CHUNK_FRAMES` at a time while the file is written
    faces : (f, 3) array_like of int, shared by every frame
    times : (k,) array_like of float, the morph time ``t`` of each frame
        (stored in npz files; the times a morph is asked for)
    fps : float > 0, frames per second: frame ``i`` plays at ``i / fps`` seconds
    file_format : "glb", "usd", "npz" or None (from the suffix, see :func:`animation_format`)
    on_frame : callable(i) or None, called after frame ``i`` is encoded (for a progress bar)

    Returns
    -------
    str, the path written

    Raises
    ------
    ValueError (``MeshError`` for faces) naming what is wrong: no frames,
    ragged or misshapen frames, NaN or infinite coordinates (which frame,
    which vertex), coordinates beyond float32 (glb, usd), faces out of range,
    a ``times`` of the wrong length, ``fps`` not a positive finite number (or
    key times ``i / fps`` that float32 cannot tell apart, glb), a file larger
    than the format or the disk can hold (before any frame is computed), an
    unknown format. ImportError for "usd" without usd-core.
    """
    fmt = animation_format(path, file_format)
    times = check_times(times)
    source = _FrameSource(frames, times, float32=fmt in ("glb", "usd"))
    faces = check_faces(faces, source.n)
    fps = _check_fps(fps)
    path = os.fspath(path)
    check_animation_size(path, fmt, source.k, source.n, faces.shape[0], fps)
    writer = {"glb": _write_glb, "usd": _write_usd, "npz": _write_npz}[fmt]
    writer(path, source, faces, times, fps, on_frame if on_frame is not None else (lambda i: None))
    return path


# -- checks ------------------------------------------------------------------


class _FrameSource:
    """The frames of an animation, handed out chunk by chunk and checked on the way.

    Attributes
    ----------
    k, n : int, frames and vertices
    """

    def __init__(self, frames, times, float32):
        self.float32 = float32
        self.times = times
        if hasattr(frames, "batch") and hasattr(frames, "n_vertices") and not isinstance(frames, np.ndarray):
            self.morph, self.array = frames, None
            self.k, self.n = times.shape[0], int(frames.n_vertices)
            if self.k == 0:
                raise ValueError("times is empty: an animation needs at least one frame")
        else:
            self.morph, self.array = None, _check_frames_shape(frames)
            self.k, self.n = self.array.shape[:2]
            if times.shape[0] != self.k:
                raise ValueError(f"need one time per frame: {self.k} frames, {times.shape[0]} times")

    def chunks(self, size=CHUNK_FRAMES):
        """(start, (m, n, 3) float64 frames) for consecutive chunks, each checked."""
        for start in range(0, self.k, size):
            if self.morph is not None:
                chunk = np.ascontiguousarray(self.morph.batch(self.times[start:start + size]), dtype=np.float64)
                if chunk.shape != (min(size, self.k - start), self.n, 3):
                    raise ValueError(f"the morph gave frames of shape {chunk.shape}, need "
                                     f"({min(size, self.k - start)}, {self.n}, 3)")
            else:
                chunk = np.ascontiguousarray(self.array[start:start + size], dtype=np.float64)
            _check_values(chunk, start, self.float32)
            yield start, chunk


def _check_frames_shape(frames):
    """Frames as an array of shape (k, n, 3), real numbers (not yet converted or scanned)."""
    try:
        arr = np.asarray(frames)
    except ValueError as exc:  # ragged nested lists
        raise ValueError(f"frames must be a (k, n, 3) array: every frame the same shape ({exc})") from None
    if arr.dtype == object or arr.dtype.kind not in "fiu":
        raise ValueError(f"frames must be a (k, n, 3) array of real numbers, got dtype {arr.dtype}")
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"frames must have shape (k, n, 3), got {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError("frames is empty: an animation needs at least one frame")
    if arr.shape[1] == 0:
        raise ValueError("frames have no vertices")
    return arr


def _check_values(chunk, start, float32):
    limit = float(np.finfo(np.float32).max)
    for i, frame in enumerate(chunk, start=start):
        if not np.isfinite(frame).all():  # the whole-array test first: per-row reductions are slow
            bad = np.flatnonzero(~np.isfinite(frame).all(axis=1))
            raise ValueError(f"frame {i}: NaN or infinite coordinates at vertex {bad[0]} ({bad.size} vertices)")
        if float32 and np.abs(frame).max() > limit:
            big = np.flatnonzero((np.abs(frame) > limit).any(axis=1))
            raise ValueError(f"frame {i}: vertex {big[0]} lies beyond the float32 range this format stores")


def _check_fps(fps):
    if isinstance(fps, (bool, np.bool_, str, bytes)) or np.ndim(fps) != 0 or np.iscomplexobj(fps):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    try:
        value = float(fps)
    except (TypeError, ValueError):
        raise ValueError(f"fps must be a positive number, got {fps!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"fps must be a positive finite number, got {value}")
    return value


def _key_times(k, fps):
    """Key times ``i / fps`` in float32, strictly increasing and finite (ValueError otherwise)."""
    with np.errstate(over="ignore"):
        key_times = (np.arange(k) / fps).astype(np.float32)
    if not np.isfinite(key_times).all():
        raise ValueError(f"fps {fps:g} is too low for {k} frames: frame {k - 1} would play at "
                         f"{(k - 1) / fps:g} s, beyond the float32 times a glb stores")
    steps = np.flatnonzero(np.diff(key_times) <= 0)
    if steps.size:
        i = int(steps[0]) + 1
        raise ValueError(f"fps {fps:g} is too high for the float32 times a glb stores: frame {i} at {i / fps:g} s "
                         f"rounds to the time of frame {i - 1}")
    return key_times


def glb_upper_bytes(k, n, f):
    """An upper bound on the size of a glb of k frames, n vertices and f faces, in bytes
    (every target stored whole; the JSON at its longest)."""
    binary = 24 * n + 12 * f + 4 * k + 8 * k + 24 * n * k + 16 * (2 * k + 8)
    return 28 + _json_upper_bytes(k, n) + binary


def check_animation_size(path, fmt, k, n, f, fps=24.0):
    """Refuse, before anything is computed, an animation no file or disk can hold.

    Raises
    ------
    ValueError naming the limit: the 4 GiB of a glb file (``MAX_GLB_BYTES``),
    the memory usd-core keeps (``MAX_USD_BYTES``), the free space on the disk,
    or (glb) key times that float32 cannot tell apart.
    """
    if fmt == "glb":
        _key_times(k, fps)
        size = glb_upper_bytes(k, n, f)
        if size > MAX_GLB_BYTES:
            most = max(1, (MAX_GLB_BYTES - glb_upper_bytes(0, n, f)) // (24 * n + 2048))
            raise ValueError(
                f"{k} frames of {n} vertices make a glb of up to {size / 2**30:.1f} GiB (float32 positions and "
                f"normals, 24 bytes a vertex a frame), more than the 4 GiB a glb file can hold: write at most "
                f"about {most} frames, or an npz or usd file"
            )
    elif fmt == "usd":
        size = 12 * n * k
        if size > MAX_USD_BYTES:
            raise ValueError(
                f"{k} frames of {n} vertices are {size / 2**30:.1f} GiB of float32 points, which usd-core keeps in "
                f"memory until the stage is saved; more than the {MAX_USD_BYTES / 2**30:.0f} GiB "
                "(warpmorph.io.animation.MAX_USD_BYTES) it may take: write fewer frames, or an npz file"
            )
    else:
        size = 24 * n * k + 12 * f + 8 * k + 1024
    directory = os.path.dirname(os.path.abspath(os.fspath(path)))
    try:
        free = shutil.disk_usage(directory).free
    except OSError:
        return  # a missing folder is reported when the file is opened
    if size > free:
        raise ValueError(f"{k} frames of {n} vertices make a {fmt} file of up to {size / 1e9:.2f} GB, and the disk "
                         f"of {directory} has {free / 1e9:.2f} GB free")


# -- glb -----------------------------------------------------------------------

_GLB_MAGIC = 0x46546C67  # "glTF"
_CHUNK_JSON = 0x4E4F534A  # "JSON"
_CHUNK_BIN = 0x004E4942  # "BIN\0"
_FLOAT, _UNSIGNED_BYTE, _UNSIGNED_SHORT, _UNSIGNED_INT = 5126, 5121, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
#: Placeholders at their longest, for the bound on the JSON's length: a float's
#: repr takes at most 24 characters, a byte offset below 2**32 at most 10 digits.
_LONGEST_FLOAT = -1.2345678901234567e-300
_LONGEST_OFFSET = 4294967295


def _pad4(size):
    return -size % 4


def _index_type(count):
    """The smallest unsigned glTF component type for indices below ``count``:
    (componentType, numpy dtype)."""
    if count <= 256:
        return _UNSIGNED_BYTE, np.uint8
    if count <= 65536:
        return _UNSIGNED_SHORT, np.uint16
    return _UNSIGNED_INT, np.uint32


class VertexNormals:
    """Unit vertex normals of one face list: the sum of the area-weighted normals of
    the faces at each vertex, for many frames (the face-to-vertex sums are a sparse
    matrix made once).

    Parameters
    ----------
    faces : (f, 3) int
    n_vertices : int
    """

    def __init__(self, faces, n_vertices):
        f = faces.shape[0]
        self._corners = [np.ascontiguousarray(faces[:, c]) for c in range(3)]
        self._sums = scipy.sparse.csr_matrix((np.ones(3 * f), (faces.ravel(), np.repeat(np.arange(f), 3))),
                                             shape=(n_vertices, f))

    def __call__(self, points):
        """points (n, 3) float64 -> (n, 3) float64 unit normals; (0, 0, 1) where the
        sum is zero (no face, or faces that cancel)."""
        x, y, z = np.ascontiguousarray(points.T)  # component rows: gathers and products on contiguous arrays
        i, j, k = self._corners
        ux, uy, uz = x[j] - x[i], y[j] - y[i], z[j] - z[i]
        vx, vy, vz = x[k] - x[i], y[k] - y[i], z[k] - z[i]
        face_normals = np.stack([uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx], axis=1)  # twice the area
        normals = self._sums @ face_normals
        length = np.sqrt(np.einsum("ij,ij->i", normals, normals))
        flat = ~(length > 0)
        normals[flat] = (0.0, 0.0, 1.0)
        length[flat] = 1.0
        return normals / length[:, None]


class _JSONList:
    """The elements of a JSON list as one comma-separated text (no Python object per
    element: a few hundred bytes a frame)."""

    def __init__(self):
        self.text, self.count = bytearray(), 0

    def append(self, element):
        self.text += (b"," if self.count else b"") + _encode_json(element)
        self.count += 1


class _Binary:
    """The BIN chunk, written as it is made: buffer views, each 4-byte aligned, kept
    as JSON text."""

    def __init__(self, fh):
        self.fh, self.size, self.views = fh, 0, _JSONList()

    def add(self, data, target=None):
        """Append ``data`` (array or bytes) as a new buffer view; returns its index."""
        pad = _pad4(self.size)
        self.fh.write(b"\0" * pad)
        self.size += pad
        data = memoryview(np.ascontiguousarray(data)).cast("B")
        view = {"buffer": 0, "byteOffset": self.size, "byteLength": data.nbytes}
        if target is not None:
            view["target"] = target
        self.fh.write(data)
        self.size += data.nbytes
        self.views.append(view)
        return self.views.count - 1


def _bounds(values):
    columns = np.ascontiguousarray(values.T)  # (3, n): reductions along rows are ten times faster
    return {"min": [float(v) for v in columns.min(axis=1)], "max": [float(v) for v in columns.max(axis=1)]}


def _delta_accessor(binary, delta, with_bounds):
    """A morph target accessor for the float32 ``delta`` (n, 3): no data where it is all
    zero, sparse where that is smaller, else dense."""
    n = delta.shape[0]
    accessor = {"componentType": _FLOAT, "count": n, "type": "VEC3"}
    changed = np.flatnonzero((delta[:, 0] != 0) | (delta[:, 1] != 0) | (delta[:, 2] != 0))
    m = changed.size
    index_type, index_dtype = _index_type(n)
    index_size = np.dtype(index_dtype).itemsize
    if m == 0:
        pass  # an accessor without a bufferView is all zeros (glTF 2.0, 3.6.2.3)
    elif m * index_size + _pad4(m * index_size) + 12 * m < 12 * n:
        accessor["sparse"] = {
            "count": m,
            "indices": {"bufferView": binary.add(changed.astype(index_dtype)), "componentType": index_type},
            "values": {"bufferView": binary.add(delta[changed])},
        }
    else:
        accessor["bufferView"] = binary.add(delta, _ARRAY_BUFFER)
    if with_bounds:
        accessor.update(_bounds(delta))
    return accessor


#: Where the long lists go in the JSON text: written piece by piece, never held whole.
_LISTS = ("accessors", "bufferViews", "targets", "targetNames")


def _document_frame(k, binary_size):
    """The glTF JSON of a morph animation of k frames, with placeholders for the
    lists in ``_LISTS``; accessors 0..4 are the base position, normal, indices,
    key times and weights, then two per target (position, normal)."""
    return {
        "asset": {"generator": "warpmorph", "version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "morph"}],
        "meshes": [{
            "name": "morph",
            "primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1}, "indices": 2, "mode": 4,
                            "targets": ["@targets"]}],
            "weights": [0.0] * k,
            "extras": {"targetNames": ["@targetNames"]},  # Blender shape keys, three.js morph names
        }],
        "animations": [{
            "name": "morph",
            "samplers": [{"input": 3, "output": 4, "interpolation": "LINEAR"}],
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
        }],
        "accessors": ["@accessors"],
        "bufferViews": ["@bufferViews"],
        "buffers": [{"byteLength": binary_size}],
    }


def _encode_json(value):
    return json.dumps(value, separators=(",", ":")).encode("utf-8")


def _target_text(i):
    return b'{"POSITION":%d,"NORMAL":%d}' % (5 + 2 * i, 6 + 2 * i)


def _name_text(i):
    return b'"frame_%04d"' % i


def _json_pieces(k, binary_size, lists):
    """The JSON text in pieces: ``lists`` maps each name of ``_LISTS`` to a
    :class:`_JSONList` or an iterable of encoded elements."""
    text = _encode_json(_document_frame(k, binary_size))
    for name in sorted(_LISTS, key=lambda name: text.index(b'"@%s"' % name.encode())):
        before, text = text.split(b'"@%s"' % name.encode(), 1)
        yield before
        if isinstance(lists[name], _JSONList):
            yield lists[name].text
            continue
        for j, element in enumerate(lists[name]):
            yield (b"," if j else b"") + element
    yield text


def _json_upper_bytes(k, n):
    """The longest the JSON of k frames of n vertices can be: every number at its
    longest, every target sparse (two views of its own, longer than one dense view)."""
    bounds = {"min": [_LONGEST_FLOAT] * 3, "max": [_LONGEST_FLOAT] * 3}
    view = _encode_json({"buffer": 0, "byteOffset": _LONGEST_OFFSET, "byteLength": _LONGEST_OFFSET,
                         "target": _ELEMENT_ARRAY_BUFFER})
    last_view = 8 + 4 * k
    sparse = {"count": _LONGEST_OFFSET, "indices": {"bufferView": last_view, "componentType": _UNSIGNED_INT},
              "values": {"bufferView": last_view}}
    accessor = _encode_json({"bufferView": last_view, "componentType": _FLOAT, "count": _LONGEST_OFFSET,
                             "type": "VEC3", "sparse": sparse, **bounds})
    fixed = len(_encode_json(_document_frame(k, _LONGEST_OFFSET))) + 5 * (len(accessor) + 1) + 5 * (len(view) + 1)
    per_frame = 2 * (len(accessor) + 1) + 4 * (len(view) + 1) + len(_target_text(k)) + len(_name_text(k)) + 2
    return fixed + k * per_frame + 64


def _write_glb(path, source, faces, times, fps, on_frame):
    k, n = source.k, source.n
    if k > MANY_TARGETS:
        warnings.warn(ManyTargetsWarning(
            f"{k} morph targets: many glTF viewers (three.js, Babylon.js, ...) warn about or drop morph targets "
            f"beyond {MANY_TARGETS}"), stacklevel=3)
    key_times = _key_times(k, fps)
    reserved = _json_upper_bytes(k, n)
    reserved += _pad4(reserved)
    accessors = _JSONList()
    with atomic_output(path) as tmp, open(tmp, "w+b") as fh:
        fh.seek(12 + 8 + reserved + 8)  # header and JSON chunk written last, once the sizes are known
        binary = _Binary(fh)
        chunks = source.chunks()
        _, first = next(chunks)
        base = first[0].astype(np.float32)
        vertex_normals = VertexNormals(faces, n)
        base_normals = vertex_normals(first[0]).astype(np.float32)
        head = [{"bufferView": binary.add(base, _ARRAY_BUFFER), "componentType": _FLOAT, "count": n,
                 "type": "VEC3", **_bounds(base)},
                {"bufferView": binary.add(base_normals, _ARRAY_BUFFER), "componentType": _FLOAT, "count": n,
                 "type": "VEC3"}]
        # the type's largest value is reserved (primitive restart); no 8-bit indices, which WebGPU and some
        # players cannot draw
        index_type, index_dtype = _index_type(max(n + 1, 257))
        flat_faces = faces.astype(index_dtype).ravel()
        head.append({"bufferView": binary.add(flat_faces, _ELEMENT_ARRAY_BUFFER), "componentType": index_type,
                     "count": flat_faces.size, "type": "SCALAR"})
        head.append({"bufferView": binary.add(key_times), "componentType": _FLOAT, "count": k, "type": "SCALAR",
                     "min": [float(key_times[0])], "max": [float(key_times[-1])]})
        # weights at key i: one-hot on target i, k x k values, stored sparse (k indices and k ones)
        weight_type, weight_dtype = _index_type(k * k)
        weights = {"componentType": _FLOAT, "count": k * k, "type": "SCALAR"}
        if k * k * 4 <= k * (np.dtype(weight_dtype).itemsize + 4) + 4:
            weights["bufferView"] = binary.add(np.eye(k, dtype=np.float32))
        else:
            weights["sparse"] = {
                "count": k,
                "indices": {"bufferView": binary.add((np.arange(k) * (k + 1)).astype(weight_dtype)),
                            "componentType": weight_type},
                "values": {"bufferView": binary.add(np.ones(k, np.float32))},
            }
        head.append(weights)
        for accessor in head:
            accessors.append(accessor)
        for start, chunk in _with_first(first, chunks):
            for i, frame in enumerate(chunk, start=start):
                # the viewer adds the float32 delta to the float32 base: the sum is frame i to float32 precision
                accessors.append(_delta_accessor(binary, frame.astype(np.float32) - base, True))
                normals = vertex_normals(frame).astype(np.float32)
                accessors.append(_delta_accessor(binary, normals - base_normals, False))
                on_frame(i)
        fh.write(b"\0" * _pad4(binary.size))
        binary_size = binary.size + _pad4(binary.size)
        fh.seek(20)
        lists = {"accessors": accessors, "bufferViews": binary.views, "targets": map(_target_text, range(k)),
                 "targetNames": map(_name_text, range(k))}
        written = 0
        for piece in _json_pieces(k, binary_size, lists):
            fh.write(piece)
            written += len(piece)
        if written > reserved:
            raise AssertionError(f"glTF JSON of {written} bytes over its bound of {reserved}")  # not reached
        fh.write(b" " * (reserved - written))  # JSON chunks are padded with spaces
        total = 12 + 8 + reserved + 8 + binary_size
        fh.seek(0)
        fh.write(struct.pack("<III", _GLB_MAGIC, 2, total))
        fh.write(struct.pack("<II", reserved, _CHUNK_JSON))
        fh.seek(20 + reserved)
        fh.write(struct.pack("<II", binary_size, _CHUNK_BIN))


def _with_first(first, chunks):
    yield 0, first
    yield from chunks


# -- usd -----------------------------------------------------------------------


def _import_usd():
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, Vt  # noqa: F401
    except ImportError:
        raise ImportError(_USD_MISSING) from None
    return Usd, UsdGeom, Vt


def _write_usd(path, source, faces, times, fps, on_frame):
    Usd, UsdGeom, Vt = _import_usd()
    k = source.k
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(k - 1)
    root = UsdGeom.Xform.Define(stage, "/Morph")
    stage.SetDefaultPrim(root.GetPrim())
    mesh = UsdGeom.Mesh.Define(stage, "/Morph/Mesh")
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)  # a triangle mesh, not a subdivision cage
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(faces.shape[0], 3, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(faces.astype(np.int32).ravel()))
    points = mesh.CreatePointsAttr()
    extent = mesh.CreateExtentAttr()
    for start, chunk in source.chunks():
        for i, frame in enumerate(chunk, start=start):
            frame = Vt.Vec3fArray.FromNumpy(frame.astype(np.float32))
            points.Set(frame, i)
            extent.Set(UsdGeom.PointBased.ComputeExtent(frame), i)
            on_frame(i)
    suffix = os.path.splitext(path)[1].lower()
    if suffix != ".usdz":
        with atomic_output(path, suffix=suffix) as tmp:  # USD writes by the suffix
            if not stage.GetRootLayer().Export(tmp):
                raise OSError(f"usd-core could not write {path}")
        return
    from pxr import Sdf, UsdUtils

    # a package: the stage as usdc, zipped (with the alignment USDZ asks for) by usd-core
    # the root layer's file name is the package's first entry, which viewers show: the package's own stem
    with atomic_output(path, suffix=".usdz") as tmp, scratch_file(path, suffix=".d", folder=True) as folder:
        layer = os.path.join(folder, os.path.splitext(os.path.basename(path))[0] + ".usdc")
        if not stage.GetRootLayer().Export(layer):
            raise OSError(f"usd-core could not write {path}")
        os.unlink(tmp)  # usd-core writes the package afresh
        if not UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(layer), tmp):
            raise OSError(f"usd-core could not write the package {path}")


# -- npz -----------------------------------------------------------------------


def _write_npz(path, source, faces, times, fps, on_frame):
    """A plain (uncompressed) ``np.savez`` archive, written frame by frame."""
    with atomic_output(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED, allowZip64=True) as archive:
        for name, array in (("times", times), ("faces", faces), ("fps", np.float64(fps))):
            with archive.open(name + ".npy", "w") as fh:
                np.lib.format.write_array(fh, np.asarray(array), allow_pickle=False)
        header = {"descr": np.lib.format.dtype_to_descr(np.dtype(np.float64)), "fortran_order": False,
                  "shape": (source.k, source.n, 3)}
        with archive.open("frames.npy", "w", force_zip64=True) as fh:
            np.lib.format.write_array_header_2_0(fh, header)
            for start, chunk in source.chunks():
                for i, frame in enumerate(chunk, start=start):
                    fh.write(memoryview(frame).cast("B"))
                    on_frame(i)
