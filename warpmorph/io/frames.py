"""Writing morph frames to disk: one mesh file per frame, each written atomically.

Every file is first written under a temporary name in the destination
directory (``.<name>.<random>.tmp``), flushed to disk, then renamed over the
final name, so an interrupted run never leaves a half-written frame: a frame
file is either complete or absent. The vertex order and faces are exactly
those given.

Precision: every digit of a float64 frame is kept in OBJ (each coordinate
written as its shortest round-trip decimal, Python's ``repr``: reading the
file back gives the same float64 bit for bit, at any scale) and in PLY
(binary little-endian, ``property double``). GLB stores float32 (glTF has no
float64 vertex type): about 7 significant digits of each coordinate.
"""

import contextlib
import errno
import os
import re
import secrets
import shutil

import numpy as np
import trimesh

#: Frame file formats, by file extension.
FORMATS = ("obj", "ply", "glb")

_FRAME_NAME = re.compile(r"^frame_(\d{4,})\.(obj|ply|glb)$")
# what atomic_write_bytes names a frame while writing it: .frame_0003.obj.<random>.tmp
_FRAME_TEMP_NAME = re.compile(r"^\.frame_(\d{4,})\.(obj|ply|glb)\.[A-Za-z0-9_]+\.tmp$")


def check_format(file_format):
    """A lower-case format name from ``FORMATS`` (ValueError otherwise)."""
    fmt = str(file_format).lower().lstrip(".")
    if fmt not in FORMATS:
        raise ValueError(f"unknown mesh format {file_format!r}; choose one of {', '.join(FORMATS)}")
    return fmt


def encode_mesh(vertices, faces, file_format, comment=None):
    """The bytes of a mesh file.

    Parameters
    ----------
    vertices : (n, 3) array_like of float, positions (written as given, no unit change)
    faces : (f, 3) array_like of int
    file_format : "obj", "ply" or "glb"
    comment : str or None, header comment (OBJ only)

    Returns
    -------
    bytes
    """
    fmt = check_format(file_format)
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if fmt == "obj":
        return _encode_obj(vertices, faces, comment)
    if fmt == "ply":
        return _encode_ply(vertices, faces, comment)
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    return bytes(trimesh.exchange.gltf.export_glb(trimesh.Scene(mesh), include_normals=False))


def _encode_obj(vertices, faces, comment):
    """OBJ text: ``v`` lines with each coordinate's shortest round-trip decimal (``repr``), 1-based ``f`` lines."""
    lines = [] if comment is None else ["# " + " ".join(str(comment).split())]
    lines += ["v %r %r %r" % tuple(row) for row in vertices.tolist()]
    lines += ["f %d %d %d" % tuple(row) for row in (faces + 1).tolist()]
    lines.append("")
    return "\n".join(lines).encode("ascii")


def _encode_ply(vertices, faces, comment):
    """Binary little-endian PLY, float64 (``double``) coordinates and int32 triangle lists."""
    header = ["ply", "format binary_little_endian 1.0"]
    if comment is not None:
        header.append("comment " + " ".join(str(comment).split()))
    header += [f"element vertex {len(vertices)}", "property double x", "property double y", "property double z",
               f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header", ""]
    rows = np.empty(len(faces), dtype=[("count", "u1"), ("corners", "<i4", 3)])
    rows["count"] = 3
    rows["corners"] = faces
    return "\n".join(header).encode("ascii") + vertices.astype("<f8").tobytes() + rows.tobytes()


def _umask():
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _write_all(fh, data):
    """The low-level write of ``data`` to an open binary file (one place, so tests can fail it)."""
    fh.write(data)


def atomic_write_bytes(path, data):
    """Write ``data`` to ``path`` all or nothing (see :func:`atomic_output`).

    Parameters
    ----------
    path : str or os.PathLike
    data : bytes
    """
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as fh:
            _write_all(fh, data)


@contextlib.contextmanager
def atomic_output(path, suffix=".tmp"):
    """A temporary file next to ``path`` that becomes ``path`` when the block ends cleanly.

    Write the whole file to the yielded path inside the ``with`` block (a
    writer that streams, or needs a path, as USD does). On a clean exit the
    file is fsync'd and renamed onto ``path`` (``os.replace``, atomic on POSIX
    and Windows); on any exception, interruption included, the temporary file
    is removed and ``path`` is left as it was.

    Parameters
    ----------
    path : str or os.PathLike, the final file
    suffix : str, end of the temporary name (for writers that pick a format
        from the extension)

    Yields
    ------
    str, the temporary path (an empty file, already created)

    Raises
    ------
    OSError with ``filename`` set to ``path`` (a full disk, no permission, a
    missing directory, ...), its ``errno`` kept: the message names the file
    that could not be written, not the temporary one.
    """
    path = os.fspath(path)
    try:
        with scratch_file(path, suffix) as tmp:
            yield tmp
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the usual permissions
            with open(tmp, "r+b") as fh:  # r+: Windows fsyncs only descriptors open for writing
                os.fsync(fh.fileno())
            os.replace(tmp, path)
    except OSError as exc:
        raise _naming(exc, path) from exc


@contextlib.contextmanager
def scratch_file(path, suffix=".tmp", folder=False):
    """A temporary file next to ``path`` (``.<name>.<random><suffix>``), removed
    when the block ends, however it ends (a file renamed away inside the block
    is simply gone); with ``folder=True`` an empty folder (mode 0700), removed
    with what it holds.

    The name is chosen before the file is made, so a stop signal that lands
    while it is being made (where ``tempfile.mkstemp`` would have made the file
    but not yet said its name) still finds it and removes it.

    Yields
    ------
    str, the temporary path (an empty file, mode 0600, or an empty folder)
    """
    directory, name = os.path.split(os.path.abspath(os.fspath(path)))
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_BINARY", 0)
    made = None  # the path this block may have made, from just before it is made
    try:
        for _ in range(100):
            candidate = os.path.join(directory, f".{name}.{secrets.token_hex(6)}{suffix}")
            made = candidate
            try:
                if folder:
                    os.mkdir(candidate, 0o700)
                else:
                    os.close(os.open(candidate, flags, 0o600))
                break
            except FileExistsError:  # another file has that name: not ours to remove
                made = None
        else:
            raise FileExistsError(errno.EEXIST, "no free temporary name", os.path.join(directory, f".{name}.*"))
        yield made
    finally:
        if made is not None:
            with contextlib.suppress(FileNotFoundError):
                if folder:
                    shutil.rmtree(made)
                else:
                    os.unlink(made)


def _naming(exc, path):
    """An OSError like ``exc`` (same type and errno) whose message names ``path``:
    ``[Errno 28] No space left on device: 'out/frame_0003.obj'``."""
    strerror = exc.strerror or str(exc) or type(exc).__name__
    try:
        return type(exc)(exc.errno, strerror, path)
    except TypeError:  # an OSError subclass with another constructor
        return OSError(exc.errno, strerror, path)


def write_mesh(path, vertices, faces, file_format=None, comment=None):
    """Write one mesh file atomically; the format from ``file_format`` or the extension.

    Parameters
    ----------
    path : str or os.PathLike
    vertices : (n, 3) array_like of float
    faces : (f, 3) array_like of int
    file_format : "obj", "ply", "glb" or None (from the extension of ``path``)
    comment : str or None, header comment (OBJ only)
    """
    path = os.fspath(path)
    fmt = check_format(file_format if file_format is not None else os.path.splitext(path)[1])
    atomic_write_bytes(path, encode_mesh(vertices, faces, fmt, comment))


def frame_name(index, file_format):
    """``frame_0007.obj`` for index 7 (at least four digits)."""
    return f"frame_{int(index):04d}.{check_format(file_format)}"


def existing_frames(directory):
    """Names of ``frame_NNNN.{obj,ply,glb}`` files in ``directory``, sorted."""
    try:
        names = os.listdir(directory)
    except FileNotFoundError:
        return []
    return sorted(n for n in names if _FRAME_NAME.match(n))


def leftover_temporary_frames(directory):
    """Names of temporary frame files (``.frame_NNNN.obj.XXXX.tmp``) that a
    killed run left in ``directory``, sorted."""
    try:
        names = os.listdir(directory)
    except FileNotFoundError:
        return []
    return sorted(n for n in names if _FRAME_TEMP_NAME.match(n))


def check_directory(directory, force=False):
    """Raise FileExistsError if ``directory`` may not receive frames (see :func:`prepare_directory`); no side effects."""
    directory = os.fspath(directory)
    if os.path.exists(directory) and not os.path.isdir(directory):
        raise FileExistsError(f"{directory} exists and is not a directory")
    if not force and os.path.isdir(directory) and os.listdir(directory):
        raise FileExistsError(f"{directory} is not empty; pass --force to write into it anyway")


def prepare_directory(directory, force=False):
    """Make ``directory`` ready for a fresh set of frames.

    Creates it (and its parents) when missing. A non-empty directory is
    refused unless ``force``; with ``force``, frame files of an earlier run
    (``frame_NNNN.obj|ply|glb``) and the temporary frame files a killed run
    left (``.frame_NNNN.obj.XXXX.tmp``) are removed, so the directory holds
    one animation, and any other file is left alone.

    Raises
    ------
    FileExistsError if ``directory`` is not empty and not ``force``, or is a file.
    """
    directory = os.fspath(directory)
    check_directory(directory, force)
    os.makedirs(directory, exist_ok=True)
    for name in existing_frames(directory) + leftover_temporary_frames(directory):
        os.unlink(os.path.join(directory, name))


def write_frames(directory, frames, faces, file_format="obj", times=None, start=0, on_frame=None):
    """Write frames as ``directory/frame_{i:04d}.<ext>``, each atomically.

    Parameters
    ----------
    directory : str or os.PathLike, existing directory
    frames : iterable of (n, 3) array_like, vertex positions per frame
    faces : (f, 3) array_like of int, written with every frame
    file_format : "obj", "ply" or "glb"
    times : sequence of float or None, each frame's ``t`` (OBJ header comment)
    start : int, index of the first frame's file name
    on_frame : callable(path) or None, called after each file is in place

    Returns
    -------
    list of str, the paths written
    """
    fmt = check_format(file_format)
    faces = np.asarray(faces)
    paths = []
    for k, vertices in enumerate(frames):
        index = start + k
        path = os.path.join(os.fspath(directory), frame_name(index, fmt))
        comment = None
        if times is not None:
            comment = f"warpmorph frame {index}, t = {float(times[k]):.6g}"
        write_mesh(path, vertices, faces, fmt, comment=comment)
        paths.append(path)
        if on_frame is not None:
            on_frame(path)
    return paths
