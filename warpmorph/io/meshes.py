"""Reading meshes: indexed formats keep the file's vertex order; STL triangle
soups are merged at coincident corners, the same way in every pose."""

import codecs
import os

import numpy as np
import trimesh

from ..errors import MeshError
from ..mesh_checks import check_faces, check_pair, check_points
from .seams import coincident_labels, first_disagreement, merge_coincident, weld_pair

#: File extensions trimesh can read (OBJ, PLY, OFF, STL, GLB and more).
READABLE = tuple(sorted(trimesh.available_formats()))

#: Formats that store every triangle's corners apart (no shared vertices):
#: what they hold is a triangle soup, merged here at coincident corners.
UNINDEXED = ("stl",)


def is_unindexed(path):
    """True when ``path`` names a format that keeps no shared vertices (STL)."""
    return os.path.splitext(os.fspath(path))[1].lower().lstrip(".") in UNINDEXED


def load_mesh(path):
    """Vertices and faces of one mesh file.

    Indexed formats (OBJ, PLY, OFF, GLB, ...) come back exactly as in the
    file: no vertex merged, moved or dropped. An STL file is a triangle soup
    (three corners of its own per triangle); its corners at exactly the same
    position are merged into one vertex, numbered in order of first
    appearance (see :func:`merge_coincident`).

    Returns
    -------
    vertices : (n, 3) float64
    faces : (f, 3) int64

    Raises
    ------
    MeshError if the file is missing, unreadable or holds no triangles.
    """
    vertices, faces = read_mesh_file(path)
    if is_unindexed(path):
        check_points(vertices, os.fspath(path))  # NaN corners named before merging renumbers them
        labels = coincident_labels(vertices)
        vertices, faces = merge_coincident(vertices, faces, labels)
    return vertices, faces


def read_mesh_file(path):
    """Vertices and faces of one mesh file as stored, nothing merged (an STL
    file gives its soup: three vertices per triangle).

    Returns
    -------
    vertices : (n, 3) float64
    faces : (f, 3) int64

    Raises
    ------
    MeshError if the file is missing, unreadable or holds no triangles.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise MeshError(f"{path}: no such file")
    if os.path.isdir(path):
        raise MeshError(f"{path}: is a directory, not a mesh file")
    if not os.path.isfile(path):
        raise MeshError(f"{path}: not a regular file")
    if path.lower().endswith(".obj"):
        # trimesh splits OBJ files by material and re-indexes textured ones;
        # a morph needs the file's own vertex list, so OBJ is read here.
        return read_obj(path)
    if path.lower().endswith(".off"):
        # trimesh reads a truncated OFF (or one whose header claims more faces) without a word
        return read_off(path)
    if path.lower().endswith(".stl"):
        _check_stl(path)
    options = {"fix_texture": False} if path.lower().endswith(".ply") else {}
    try:
        loaded = trimesh.load(path, process=False, force="mesh", maintain_order=True, **options)
    except ImportError as exc:
        # trimesh reaches for optional modules (charset_normalizer, ...) on files it cannot parse
        raise MeshError(f"{path}: cannot read as a mesh (damaged or unsupported file; trimesh "
                        f"needed the missing module {exc.name!r} to go on)") from None
    except Exception as exc:  # trimesh raises many types for bad files
        raise MeshError(f"{path}: cannot read as a mesh ({type(exc).__name__}: {exc})") from None
    vertices = np.asarray(getattr(loaded, "vertices", np.empty((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(loaded, "faces", np.empty((0, 3))), dtype=np.int64)
    if vertices.size == 0 or faces.size == 0:
        raise MeshError(f"{path}: holds no triangle mesh")
    return vertices, faces


_STL_HEADER = 84  # 80 bytes of header text, then the triangle count (uint32)
_STL_TRIANGLE = 50  # normal, three corners (12 float32) and a 2-byte attribute


def _check_stl(path):
    """MeshError unless ``path`` is a whole binary STL (its size matches the
    triangle count in its header) or ASCII text that starts with ``solid``.

    trimesh reads a binary STL whose size does not match as ASCII, and fails
    on the bytes with an unrelated message: this says what is wrong instead.
    """
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        head = fh.read(1024)
    count = int.from_bytes(head[80:84], "little") if len(head) >= _STL_HEADER else None
    if count is not None and _STL_HEADER + _STL_TRIANGLE * count == size:
        return
    if head.lstrip()[:5].lower() == b"solid" and _is_utf8_text(head):
        return
    if count is None:
        raise MeshError(f"{path}: not an STL file ({size} bytes: shorter than a binary STL header, "
                        "and not ASCII STL text)")
    raise MeshError(
        f"{path}: damaged or truncated STL file: its binary header announces {count} triangles "
        f"({_STL_HEADER + _STL_TRIANGLE * count} bytes) but the file has {size} bytes, "
        "and it is not ASCII STL text"
    )


def _is_utf8_text(head):
    """Whether the leading bytes of a file decode as UTF-8 (a character cut at the end allowed)."""
    try:
        codecs.getincrementaldecoder("utf-8")().decode(head, final=False)
    except UnicodeDecodeError:
        return False
    return True


def read_obj(path):
    """Vertices and triangles of a Wavefront OBJ file, exactly in file order.

    ``v`` lines give the vertices (extra numbers such as colours are ignored),
    ``f`` lines the faces: ``v``, ``v/vt``, ``v//vn`` and ``v/vt/vn`` forms,
    indices counted from 1, negative indices counted back from the vertices
    read so far, polygons split into a fan of triangles from their first
    corner. Everything else (textures, normals, groups, materials) is
    ignored. A UTF-8 byte-order mark at the start is skipped.

    Returns
    -------
    vertices : (n, 3) float64
    faces : (f, 3) int64

    Raises
    ------
    MeshError naming the file and line of a malformed entry.
    """
    vertices, faces = [], []  # faces 1-based while reading
    face_starts, face_line_numbers = [], []  # where each f line's triangles begin, for messages
    try:
        with open(path, encoding="utf-8-sig", errors="replace") as fh:
            for number, line in enumerate(fh, start=1):
                parts = line.split("#", 1)[0].split()  # a comment may end any line
                if not parts:
                    continue
                if parts[0] == "v":
                    try:
                        vertices.append((float(parts[1]), float(parts[2]), float(parts[3])))
                    except (ValueError, IndexError):
                        raise _bad_vertex(path, number, parts) from None
                elif parts[0] == "f":
                    try:
                        corners = [int(token.split("/", 1)[0]) for token in parts[1:]]
                    except ValueError:
                        raise _bad_corner(path, number, parts) from None
                    if len(corners) < 3:
                        raise MeshError(f"{path}, line {number}: a face needs at least three corners")
                    if max(abs(c) for c in corners) > _MAX_INDEX:
                        big = max(corners, key=abs)
                        raise MeshError(f"{path}, line {number}: vertex index {big} is beyond any vertex "
                                        f"count (at most {_MAX_INDEX})")
                    if min(corners) <= 0:
                        corners = [_absolute_index(path, number, c, len(vertices)) for c in corners]
                    face_starts.append(len(faces))
                    face_line_numbers.append(number)
                    first = corners[0]
                    faces.extend((first, corners[i], corners[i + 1]) for i in range(1, len(corners) - 1))
    except UnicodeError as exc:
        raise MeshError(f"{path}: cannot read as text ({exc})") from None
    if not vertices or not faces:
        raise MeshError(f"{path}: holds no triangle mesh")
    faces = np.array(faces, dtype=np.int64) - 1
    beyond = np.flatnonzero((faces >= len(vertices)).any(axis=1))
    if beyond.size:
        j = beyond[0]
        number = face_line_numbers[np.searchsorted(face_starts, j, side="right") - 1]
        raise MeshError(
            f"{path}, line {number}: vertex index {int(faces[j].max()) + 1} is beyond the "
            f"{len(vertices)} vertices of the file"
        )
    return np.array(vertices, dtype=np.float64), faces


#: Largest vertex index a mesh file may hold (an int64 array keeps it).
_MAX_INDEX = 2**62


def read_off(path):
    """Vertices and triangles of an ASCII OFF file (also COFF, NOFF, CNOFF: the
    numbers after x y z on a vertex line, and colours after a face, are
    ignored), in file order; polygons split into a fan from their first corner,
    ``#`` comments skipped.

    Returns
    -------
    vertices : (n, 3) float64
    faces : (f, 3) int64

    Raises
    ------
    MeshError naming the file and line: a header whose counts the file does not
    hold (truncated), a malformed vertex or face, an index out of range.
    """
    try:
        with open(path, encoding="utf-8-sig", errors="replace") as fh:
            lines = [(number, parts) for number, parts in
                     ((number, line.split("#", 1)[0].split()) for number, line in enumerate(fh, start=1)) if parts]
    except UnicodeError as exc:
        raise MeshError(f"{path}: cannot read as text ({exc})") from None
    if not lines or not lines[0][1][0].upper().endswith("OFF"):
        raise MeshError(f"{path}: not an OFF file (no OFF header)")
    header = lines[0][1][1:]
    if header[:1] == ["BINARY"] or (header and not header[0].lstrip("-").isdigit()):
        raise MeshError(f"{path}: only ASCII OFF files are read (header {' '.join(lines[0][1])!r})")
    body = lines[1:]
    if len(header) < 2:
        if not body:
            raise MeshError(f"{path}: truncated OFF file: no vertex and face counts")
        header, body = body[0][1], body[1:]
    try:
        n_vertices, n_faces = int(header[0]), int(header[1])
    except (ValueError, IndexError):
        raise MeshError(f"{path}: the OFF header needs the vertex and face counts, got {' '.join(header)!r}") from None
    if n_vertices < 0 or n_faces < 0:
        raise MeshError(f"{path}: negative counts in the OFF header ({n_vertices} vertices, {n_faces} faces)")
    if n_vertices + n_faces > len(body):
        held_vertices = min(n_vertices, len(body))
        raise MeshError(
            f"{path}: truncated OFF file: its header announces {n_vertices} vertices and {n_faces} faces, "
            f"but only {held_vertices} vertices and {len(body) - held_vertices} faces follow"
        )
    vertices = np.empty((n_vertices, 3))
    for k, (number, parts) in enumerate(body[:n_vertices]):
        try:
            vertices[k] = [float(x) for x in parts[:3]]
        except ValueError:
            raise _bad_vertex(path, number, ["v"] + parts) from None
        if len(parts) < 3:
            raise _bad_vertex(path, number, ["v"] + parts)
    faces = []
    for number, parts in body[n_vertices:n_vertices + n_faces]:
        try:
            count = int(parts[0])
            corners = [int(x) for x in parts[1:1 + count]]
        except ValueError:
            raise MeshError(f"{path}, line {number}: a face is a corner count and that many vertex indices") from None
        if count < 3 or len(corners) < count:
            raise MeshError(f"{path}, line {number}: a face needs a count of at least 3 and that many indices")
        bad = [c for c in corners if not 0 <= c < n_vertices]
        if bad:
            raise MeshError(f"{path}, line {number}: vertex index {bad[0]} is out of range [0, {n_vertices})")
        faces.extend((corners[0], corners[i], corners[i + 1]) for i in range(1, count - 1))
    if not n_vertices or not faces:
        raise MeshError(f"{path}: holds no triangle mesh")
    return vertices, np.array(faces, dtype=np.int64)


def _bad_vertex(path, number, parts):
    if len(parts) < 4:
        return MeshError(f"{path}, line {number}: a vertex needs three coordinates")
    for token in parts[1:4]:
        try:
            float(token)
        except ValueError:
            return MeshError(f"{path}, line {number}: {token!r} is not a number")
    return MeshError(f"{path}, line {number}: cannot read the vertex")  # not reached


def _bad_corner(path, number, parts):
    for token in parts[1:]:
        try:
            int(token.split("/", 1)[0])
        except ValueError:
            return MeshError(f"{path}, line {number}: face corner {token!r} does not start with a vertex index")
    return MeshError(f"{path}, line {number}: cannot read the face")  # not reached


def _absolute_index(path, number, index, n_read):
    """The 1-based index of a face corner: positive as given, negative counted
    back from the ``n_read`` vertices read so far; 0 is refused."""
    if index > 0:
        return index
    if index == 0:
        raise MeshError(f"{path}, line {number}: vertex index 0 in a face (OBJ counts vertices from 1)")
    if -index > n_read:
        raise MeshError(
            f"{path}, line {number}: relative vertex index {index} reaches before the first vertex "
            f"(only {n_read} vertices read so far)"
        )
    return n_read + index + 1


def _corner_of(faces, vertex):
    j, k = np.argwhere(faces == vertex)[0]
    return f"triangle {j} corner {k}"


def _merge_soups(source_path, target_path, src, tgt, faces):
    """Merge two conforming triangle soups with one map, or say why they cannot be."""
    source_labels, target_labels = coincident_labels(src), coincident_labels(tgt)
    disagreement = first_disagreement(source_labels, target_labels)
    if disagreement is not None:
        i, j, source_joins = disagreement
        here, there = (source_path, target_path) if source_joins else (target_path, source_path)
        raise MeshError(
            f"{source_path} and {target_path} are STL triangle soups, whose corners at the same place are "
            f"merged into one vertex; but {_corner_of(faces, j)} and {_corner_of(faces, i)} are at one "
            f"place in {here} and apart in {there}, so the two files would give different meshes: "
            "the meshes do not conform (save them in an indexed format such as OBJ or PLY)"
        )
    src, merged_faces = merge_coincident(src, faces, source_labels)
    tgt, _ = merge_coincident(tgt, faces, source_labels)
    return src, tgt, merged_faces


def load_pair(source_path, target_path, allow_degenerate=False, weld=False):
    """Read two conforming meshes (same faces, same vertex order).

    Two STL files (triangle soups) must hold their triangles in the same order
    with corners that coincide in both files alike; they are merged with the
    same map (:func:`load_mesh`).

    Parameters
    ----------
    source_path, target_path : str or os.PathLike
    allow_degenerate : bool, return meshes with zero-area or collinear faces
        too (``warpmorph info`` reports them); by default they are refused,
        since no morph can use them
    weld : bool, merge the vertices at one place that the faces keep apart
        (seams, triangle soups, flat-shaded exports; see
        :func:`warpmorph.io.seams.weld_pair`), with one map for both poses, as
        STL files always are; ``weld_pair`` keeps the map back to the file's
        vertex order

    Returns
    -------
    source : (n, 3) float64
    target : (n, 3) float64
    faces : (f, 3) int32, from the source file

    Raises
    ------
    MeshError naming the first difference when the files do not conform.
    """
    src, src_faces = read_mesh_file(source_path)
    tgt, tgt_faces = read_mesh_file(target_path)
    if is_unindexed(source_path) != is_unindexed(target_path):
        soup, indexed = (source_path, target_path) if is_unindexed(source_path) else (target_path, source_path)
        raise MeshError(
            f"{soup} is an STL triangle soup (no shared vertices) and {indexed} an indexed mesh: their "
            "vertices cannot be matched; save both in one format (OBJ or PLY keep the vertex order)"
        )
    if src.shape[0] != tgt.shape[0]:
        raise MeshError(
            f"{source_path} has {src.shape[0]} vertices but {target_path} has {tgt.shape[0]}: "
            "the meshes do not conform"
        )
    if src_faces.shape != tgt_faces.shape:
        raise MeshError(
            f"{source_path} has {src_faces.shape[0]} faces but {target_path} has {tgt_faces.shape[0]}: "
            "the meshes do not conform"
        )
    differ = np.flatnonzero((src_faces != tgt_faces).any(axis=1))
    if differ.size:
        j = differ[0]
        raise MeshError(
            f"face {j} differs: {src_faces[j].tolist()} in {source_path}, {tgt_faces[j].tolist()} in "
            f"{target_path} ({differ.size} faces differ): the meshes do not conform"
        )
    names = (f"source {source_path}", f"target {target_path}")
    if is_unindexed(source_path):
        src = check_points(src, names[0])
        tgt = check_points(tgt, names[1])
        src, tgt, src_faces = _merge_soups(source_path, target_path, src, tgt, src_faces)
    elif weld:
        welded = weld_pair(check_points(src, names[0]), check_points(tgt, names[1]), src_faces, names=names)
        src, tgt, src_faces = welded.source, welded.target, welded.faces
    if allow_degenerate:
        return check_points(src, names[0]), check_points(tgt, names[1]), check_faces(src_faces, src.shape[0])
    return check_pair(src, tgt, src_faces, names=names)


def load_poses(paths):
    """Read two or more conforming mesh files: a source and the poses that follow it.

    Each file is read against the first (:func:`load_pair`), so every pose has
    the first file's faces and vertex order.

    Parameters
    ----------
    paths : sequence of str or os.PathLike, at least two

    Returns
    -------
    poses : list of (n, 3) float64, one per file
    faces : (f, 3) int32, from the first file

    Raises
    ------
    ValueError for fewer than two paths; MeshError as :func:`load_pair`.
    """
    if len(paths) < 2:
        raise ValueError(f"need at least two mesh files (SRC TGT), got {len(paths)}")
    poses = []
    faces = None
    for other in paths[1:]:
        src, tgt, faces = load_pair(paths[0], other)
        if not poses:
            poses.append(src)
        poses.append(tgt)
    return poses, faces
