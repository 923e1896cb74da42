"""One-file animations: every frame of a morph in one glTF binary, USD stage or npz archive.

- **glb** (binary glTF 2.0, built with pygltflib): the first frame is the base
  mesh (``POSITION`` float32 and ``indices``), frame ``i`` is morph target
  ``i`` (``POSITION`` deltas from the base, float32), and one animation drives
  the morph weights: at time ``i / fps`` target ``i`` has weight 1 and every
  other weight is 0. The sampler is ``LINEAR``, so frame ``i`` plays exactly
  at ``i / fps`` and a player running at a higher rate blends the two
  neighbouring frames linearly in between (never more than two weights are
  non-zero at once). ``mesh.weights`` is all zero: a viewer that ignores the
  animation shows frame 0.
- **usd** (needs ``pip install "warpmorph[usd]"``, i.e. usd-core): one
  ``UsdGeom.Mesh`` at ``/Morph/Mesh`` with time-sampled ``points`` (float32)
  and ``extent`` at time codes ``0 .. k-1``, the stage's
  ``timeCodesPerSecond`` and ``framesPerSecond`` set to ``fps``, start and end
  time codes, up axis Y.
- **npz**: arrays ``frames`` (k, n, 3) float64, ``times`` (k,) float64 (the
  morph times ``t``), ``faces`` (f, 3) int32 and ``fps`` (a float64 scalar).

Every file is written under a temporary name in its folder and renamed when
complete (:func:`warpmorph.io.frames.atomic_output`), so a failed or interrupted
write leaves no file and no temporary file behind. The glb and npz writers
stream frame by frame; they hold no second copy of the frames.
"""

import os
import struct
import zipfile

import numpy as np
import pygltflib as gl

from ..mesh_checks import check_faces, check_times
from .frames import atomic_output

#: One-file animation formats.
ANIMATION_FORMATS = ("glb", "usd", "npz")

#: Animation file suffixes and the format each writes.
SUFFIX_FORMATS = {".glb": "glb", ".usd": "usd", ".usda": "usd", ".usdc": "usd", ".npz": "npz"}

_USD_MISSING = 'writing USD animations needs usd-core: pip install "warpmorph[usd]"'


def animation_format(path, file_format=None):
    """The format a call of :func:`write_animation` would write, checked up front.

    Parameters
    ----------
    path : str or os.PathLike, the output file
    file_format : "glb", "usd", "npz" or None (from the suffix of ``path``:
        ``.glb``; ``.usd``, ``.usda``, ``.usdc``; ``.npz``)

    Returns
    -------
    str, one of ``ANIMATION_FORMATS``

    Raises
    ------
    ValueError for an unknown format or suffix (and for "usd" with a suffix
    other than .usd, .usda, .usdc); ImportError for "usd" when usd-core is
    not installed.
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
            raise ValueError(f"a USD file needs the suffix .usd, .usda or .usdc, got {os.fspath(path)!r}")
        _import_usd()
    return fmt


def write_animation(path, frames, faces, times, fps=24.0, file_format=None, on_frame=None):
    """Write the frames of a morph as one animation file, atomically.

    Parameters
    ----------
    path : str or os.PathLike, the output file (its folder must exist)
    frames : (k, n, 3) array_like of float, vertex positions of each frame, k >= 1
    faces : (f, 3) array_like of int, shared by every frame
    times : (k,) array_like of float, the morph time ``t`` of each frame
        (stored in npz files, used for nothing else)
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
    a ``times`` of the wrong length, ``fps`` not a positive finite number, an
    unknown format. ImportError for "usd" without usd-core.
    """
    fmt = animation_format(path, file_format)
    frames = _check_frames(frames, float32=fmt in ("glb", "usd"))
    k, n = frames.shape[:2]
    faces = check_faces(faces, n)
    times = check_times(times)
    if times.shape[0] != k:
        raise ValueError(f"need one time per frame: {k} frames, {times.shape[0]} times")
    fps = _check_fps(fps)
    writer = {"glb": _write_glb, "usd": _write_usd, "npz": _write_npz}[fmt]
    path = os.fspath(path)
    writer(path, frames, faces, times, fps, on_frame if on_frame is not None else (lambda i: None))
    return path


# -- checks ------------------------------------------------------------------


def _check_frames(frames, float32):
    """Frames as a (k, n, 3) float64 array (no copy when it already is one)."""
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
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    limit = float(np.finfo(np.float32).max)
    for i, frame in enumerate(arr):
        if not np.isfinite(frame).all():  # the whole-array test first: per-row reductions are slow
            bad = np.flatnonzero(~np.isfinite(frame).all(axis=1))
            raise ValueError(f"frame {i}: NaN or infinite coordinates at vertex {bad[0]} ({bad.size} vertices)")
        if float32 and np.abs(frame).max() > limit:
            big = np.flatnonzero((np.abs(frame) > limit).any(axis=1))
            raise ValueError(f"frame {i}: vertex {big[0]} lies beyond the float32 range this format stores")
    return arr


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


# -- glb -----------------------------------------------------------------------

_GLB_MAGIC = 0x46546C67  # "glTF"
_CHUNK_JSON = 0x4E4F534A  # "JSON"
_CHUNK_BIN = 0x004E4942  # "BIN\0"


def _pad4(size):
    return -size % 4


def _index_type(count):
    """The smallest unsigned glTF component type for indices below ``count``:
    (componentType, numpy dtype)."""
    if count <= 256:
        return gl.UNSIGNED_BYTE, np.uint8
    if count <= 65536:
        return gl.UNSIGNED_SHORT, np.uint16
    return gl.UNSIGNED_INT, np.uint32


class _BinaryLayout:
    """The binary chunk as a list of buffer views, each 4-byte aligned, whose
    bytes are produced only when the file is written."""

    def __init__(self):
        self.views = []  # pygltflib BufferView
        self.producers = []  # callable() -> bytes-like of the view's length
        self.size = 0

    def add(self, byte_length, producer, target=None):
        self.size += _pad4(self.size)
        self.views.append(gl.BufferView(buffer=0, byteOffset=self.size, byteLength=int(byte_length), target=target))
        self.producers.append(producer)
        self.size += int(byte_length)
        return len(self.views) - 1

    def write(self, fh, after_view=None):
        written = 0
        for i, (view, produce) in enumerate(zip(self.views, self.producers)):
            fh.write(b"\0" * (view.byteOffset - written))
            data = memoryview(produce()).cast("B")
            if data.nbytes != view.byteLength:
                raise AssertionError(f"buffer view {i}: {data.nbytes} bytes for a declared {view.byteLength}")
            fh.write(data)
            written = view.byteOffset + view.byteLength
            if after_view is not None:
                after_view(i)
        fh.write(b"\0" * _pad4(written))


def _sparse_or_dense(layout, count, value_size, changed, values, dense, target=None):
    """Accessor storage for ``count`` elements that are zero except at the
    sorted indices ``changed``: the smaller of sparse and dense.

    Parameters
    ----------
    layout : _BinaryLayout that receives the buffer views
    count : int, number of elements
    value_size : int, bytes per element
    changed : callable() -> (m,) int array, indices of the non-zero elements
        (called now to size the views, and again when the file is written)
    values : callable() -> (m, ...) array, their values
    dense : callable() -> (count, ...) array, every element
    target : bufferView target for dense storage (sparse views take none)

    Returns
    -------
    dict of Accessor keyword arguments: {} (all zero), a bufferView or a sparse
    """
    m = changed().size
    if m == 0:  # an accessor without a bufferView is all zeros (glTF 2.0, 3.6.2.3)
        return {}
    index_type, index_dtype = _index_type(count)
    index_size = np.dtype(index_dtype).itemsize
    sparse_size = m * index_size + _pad4(m * index_size) + m * value_size
    if sparse_size >= count * value_size:
        return {"bufferView": layout.add(count * value_size, dense, target)}
    indices_view = layout.add(m * index_size, lambda: changed().astype(index_dtype))
    values_view = layout.add(m * value_size, values)
    return {
        "sparse": gl.Sparse(
            count=m,
            indices=gl.AccessorSparseIndices(bufferView=indices_view, componentType=index_type),
            values=gl.AccessorSparseValues(bufferView=values_view),
        )
    }


def _write_glb(path, frames, faces, times, fps, on_frame):
    k, n = frames.shape[:2]
    base = frames[0].astype(np.float32)

    last_delta = {}

    def delta(i):
        # the viewer adds this float32 delta to the float32 base: the sum is
        # frame i to float32 precision
        if i not in last_delta:
            last_delta.clear()
            last_delta[i] = frames[i].astype(np.float32) - base
        return last_delta[i]

    def changed_vertices(i):
        d = delta(i)
        return np.flatnonzero((d[:, 0] != 0) | (d[:, 1] != 0) | (d[:, 2] != 0))

    layout = _BinaryLayout()
    accessors = []

    def accessor(**kwargs):
        if "bufferView" not in kwargs:
            kwargs["byteOffset"] = None  # pygltflib writes 0 by default, invalid without a bufferView
        accessors.append(gl.Accessor(**kwargs))
        return len(accessors) - 1

    def bounds(values):
        columns = np.ascontiguousarray(values.T)  # (3, n): reductions along rows are ten times faster
        return {"min": [float(v) for v in columns.min(axis=1)], "max": [float(v) for v in columns.max(axis=1)]}

    position = accessor(
        bufferView=layout.add(base.nbytes, lambda: base, gl.ARRAY_BUFFER),
        componentType=gl.FLOAT, count=n, type=gl.VEC3, **bounds(base),
    )
    # the type's largest value is reserved (primitive restart); no 8-bit
    # indices, which WebGPU and some players cannot draw
    index_type, index_dtype = _index_type(max(n + 1, 257))
    flat_faces = faces.astype(index_dtype).ravel()
    indices = accessor(
        bufferView=layout.add(flat_faces.nbytes, lambda: flat_faces, gl.ELEMENT_ARRAY_BUFFER),
        componentType=index_type, count=flat_faces.size, type=gl.SCALAR,
    )
    key_times = (np.arange(k) / fps).astype(np.float32)
    sampler_input = accessor(
        bufferView=layout.add(key_times.nbytes, lambda: key_times),
        componentType=gl.FLOAT, count=k, type=gl.SCALAR,
        min=[float(key_times[0])], max=[float(key_times[-1])],
    )
    # weights at key i: one-hot on target i, k x k values, stored sparse when smaller
    one_hot = np.arange(k) * (k + 1)
    sampler_output = accessor(
        componentType=gl.FLOAT, count=k * k, type=gl.SCALAR,
        **_sparse_or_dense(layout, k * k, 4, lambda: one_hot, lambda: np.ones(k, np.float32),
                           lambda: np.eye(k, dtype=np.float32)),
    )
    targets = []
    last_view_of_frame = {}  # buffer view -> the frame whose data it completes
    for i in range(k):
        d = delta(i)
        views_before = len(layout.views)
        storage = _sparse_or_dense(
            layout, n, 12,
            lambda i=i: changed_vertices(i),
            lambda i=i: delta(i)[changed_vertices(i)],
            lambda i=i: delta(i),
            gl.ARRAY_BUFFER,
        )
        if len(layout.views) > views_before:
            last_view_of_frame[len(layout.views) - 1] = i
        targets.append(gl.Attributes(POSITION=accessor(componentType=gl.FLOAT, count=n, type=gl.VEC3,
                                                       **storage, **bounds(d))))
    names = [f"frame_{i:04d}" for i in range(k)]
    binary_size = layout.size + _pad4(layout.size)
    document = gl.GLTF2(
        asset=gl.Asset(generator="warpmorph", version="2.0"),
        scene=0,
        scenes=[gl.Scene(nodes=[0])],
        nodes=[gl.Node(mesh=0, name="morph")],
        meshes=[gl.Mesh(
            name="morph",
            primitives=[gl.Primitive(attributes=gl.Attributes(POSITION=position), indices=indices,
                                     mode=gl.TRIANGLES, targets=targets)],
            weights=[0.0] * k,
            extras={"targetNames": names},  # shape key names in Blender, morph names in three.js
        )],
        animations=[gl.Animation(
            name="morph",
            samplers=[gl.AnimationSampler(input=sampler_input, output=sampler_output, interpolation=gl.ANIM_LINEAR)],
            channels=[gl.AnimationChannel(sampler=0, target=gl.AnimationChannelTarget(node=0, path=gl.WEIGHTS))],
        )],
        accessors=accessors,
        bufferViews=layout.views,
        buffers=[gl.Buffer(byteLength=binary_size)],
    )
    text = document.gltf_to_json(separators=(",", ":"), indent=None).encode("utf-8")
    text += b" " * _pad4(len(text))  # JSON chunks are padded with spaces
    total = 12 + 8 + len(text) + 8 + binary_size

    reported = 0  # frames 0 .. reported-1 passed to on_frame, in order

    def after_view(view):
        nonlocal reported
        frame = last_view_of_frame.get(view)
        if frame is not None:
            for i in range(reported, frame + 1):
                on_frame(i)
            reported = frame + 1

    with atomic_output(path) as tmp, open(tmp, "wb") as fh:
        fh.write(struct.pack("<III", _GLB_MAGIC, 2, total))
        fh.write(struct.pack("<II", len(text), _CHUNK_JSON))
        fh.write(text)
        fh.write(struct.pack("<II", binary_size, _CHUNK_BIN))
        layout.write(fh, after_view)
        for i in range(reported, k):  # trailing frames equal to frame 0 have no data of their own
            on_frame(i)


# -- usd -----------------------------------------------------------------------


def _import_usd():
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, Vt  # noqa: F401
    except ImportError:
        raise ImportError(_USD_MISSING) from None
    return Usd, UsdGeom, Vt


def _write_usd(path, frames, faces, times, fps, on_frame):
    Usd, UsdGeom, Vt = _import_usd()
    k = frames.shape[0]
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
    for i in range(k):
        frame = Vt.Vec3fArray.FromNumpy(frames[i].astype(np.float32))
        points.Set(frame, i)
        extent.Set(UsdGeom.PointBased.ComputeExtent(frame), i)
        on_frame(i)
    with atomic_output(path, suffix=os.path.splitext(path)[1]) as tmp:  # USD writes by the suffix
        if not stage.GetRootLayer().Export(tmp):
            raise OSError(f"usd-core could not write {path}")


# -- npz -----------------------------------------------------------------------


def _write_npz(path, frames, faces, times, fps, on_frame):
    """A plain (uncompressed) ``np.savez`` archive, written frame by frame."""
    with atomic_output(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED, allowZip64=True) as archive:
        for name, array in (("times", times), ("faces", faces), ("fps", np.float64(fps))):
            with archive.open(name + ".npy", "w") as fh:
                np.lib.format.write_array(fh, np.asarray(array), allow_pickle=False)
        header = {"descr": np.lib.format.dtype_to_descr(frames.dtype), "fortran_order": False,
                  "shape": frames.shape}
        with archive.open("frames.npy", "w", force_zip64=True) as fh:
            np.lib.format.write_array_header_2_0(fh, header)
            for i, frame in enumerate(frames):
                fh.write(memoryview(frame).cast("B"))
                on_frame(i)
