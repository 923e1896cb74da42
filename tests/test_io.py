"""Loading meshes: every indexed format keeps the file's vertices as they are
(no merging, no reordering); STL triangle soups are merged at coincident
corners with one map for both poses; load_pair says clearly when two files do
not conform."""

import re

import numpy as np
import pytest
import trimesh

import warpmorph as wm
from warpmorph import shapes

# (extension, trimesh export options)
INDEXED_FORMATS = [
    pytest.param("obj", {}, id="obj"),
    pytest.param("ply", {"encoding": "ascii"}, id="ply-ascii"),
    pytest.param("ply", {"encoding": "binary"}, id="ply-binary"),
    pytest.param("off", {}, id="off"),
    pytest.param("glb", {}, id="glb"),
]
STL_FORMATS = [
    pytest.param("stl", {}, id="stl-binary"),
    pytest.param("stl", {"file_type": "stl_ascii"}, id="stl-ascii"),
]


def _all(*patterns):
    """A regex that matches when every pattern occurs somewhere (any order)."""
    return "(?s)" + "".join(f"(?=.*(?:{p}))" for p in patterns)


def write(path, vertices, faces, options=None):
    trimesh.Trimesh(vertices, faces, process=False).export(str(path), **(options or {}))
    return path


def awkward_mesh(seed=0):
    """An icosphere(1) whose vertices trimesh would merge and reorder if it could:
    shuffled order, a seam of three duplicate-position vertices (each used by
    faces of its own), one vertex no face uses. Coordinates are multiples of
    1/64, exact in every format (float32 STL/GLB, decimal OBJ/OFF/PLY)."""
    v, f = shapes.icosphere(1)
    v = np.round(v * 64) / 64
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(v))  # new vertex i is old vertex perm[i]
    v, f = v[perm], np.argsort(perm)[f]
    n = len(v)
    dup = np.array([5, 7, 11])
    v = np.vstack([v, v[dup], [[2.0, 2.0, 2.0]]])
    f = f.copy()
    for k, d in enumerate(dup):
        for j in np.flatnonzero((f == d).any(axis=1))[:2]:
            f[j][f[j] == d] = n + k
    assert len(np.unique(v, axis=0)) < len(v)  # duplicates really present
    assert not np.all(np.diff(v[:, 0]) >= 0)  # not sorted
    return v, f


def deformed(v):
    """A conforming target: same order, smooth change, coordinates on the same 1/64 grid."""
    return np.round((v * np.array([1.25, 0.75, 1.0]) + np.array([0.5, 0.0, -1.0])) * 64) / 64


def soup(v, f):
    """The same surface as a triangle soup (3 own vertices per face), the only
    vertex layout an STL file can hold."""
    return v[f].reshape(-1, 3), np.arange(3 * len(f)).reshape(-1, 3)


@pytest.mark.parametrize("ext, options", INDEXED_FORMATS)
def test_round_trip_keeps_vertices_and_faces(tmp_path, ext, options):
    v, f = awkward_mesh()
    path = write(tmp_path / f"mesh.{ext}", v, f, options)
    loaded_v, loaded_f = wm.load_mesh(path)
    assert loaded_v.dtype == np.float64
    np.testing.assert_array_equal(loaded_v, v)
    np.testing.assert_array_equal(loaded_f, f)


def merged_by_hand(v, f):
    """The soup ``v, f`` with vertices at one position made one, numbered by first
    appearance: a plain dictionary walk, apart from the numpy code under test."""
    number = {}
    for p in v:
        number.setdefault(tuple(float(x) + 0.0 for x in p), len(number))
    labels = np.array([number[tuple(float(x) + 0.0 for x in p)] for p in v])
    return np.array(list(number), dtype=float).reshape(-1, 3), labels[f]


@pytest.mark.parametrize("ext, options", INDEXED_FORMATS)
def test_round_trip_of_a_triangle_soup(tmp_path, ext, options):
    v, f = awkward_mesh()
    v, f = soup(v, f[np.random.default_rng(1).permutation(len(f))])  # faces in no particular order
    path = write(tmp_path / f"soup.{ext}", v, f, options)
    loaded_v, loaded_f = wm.load_mesh(path)
    np.testing.assert_array_equal(loaded_v, v)
    np.testing.assert_array_equal(loaded_f, f)


@pytest.mark.parametrize("ext, options", INDEXED_FORMATS)
def test_load_pair_round_trip(tmp_path, ext, options):
    v, f = awkward_mesh()
    w = deformed(v)
    a = write(tmp_path / f"a.{ext}", v, f, options)
    b = write(tmp_path / f"b.{ext}", w, f, options)
    src, tgt, faces = wm.load_pair(a, b)
    assert src.dtype == tgt.dtype == np.float64
    assert faces.dtype.kind == "i"
    np.testing.assert_array_equal(src, v)
    np.testing.assert_array_equal(tgt, w)
    np.testing.assert_array_equal(faces, f)
    # str paths work as well as pathlib ones, and the pair morphs
    src2, tgt2, faces2 = wm.load_pair(str(a), str(b))
    np.testing.assert_array_equal(src2, src)
    m = wm.ARAPMorph(src, tgt, faces, device="cpu")
    np.testing.assert_allclose(m(1.0), w, rtol=0, atol=1e-9 * np.ptp(w, axis=0).max())
    # the vertex no face uses follows its line exactly
    np.testing.assert_array_equal(m(0.5)[-1], 0.5 * v[-1] + 0.5 * w[-1])


@pytest.mark.parametrize("ext, options", INDEXED_FORMATS)
def test_load_pair_of_soups(tmp_path, ext, options):
    v, f = awkward_mesh()
    sv, sf = soup(v, f)
    sw, _ = soup(deformed(v), f)
    src, tgt, faces = wm.load_pair(write(tmp_path / f"a.{ext}", sv, sf, options),
                                   write(tmp_path / f"b.{ext}", sw, sf, options))
    np.testing.assert_array_equal(src, sv)
    np.testing.assert_array_equal(tgt, sw)
    np.testing.assert_array_equal(faces, sf)


# -- STL: triangle soups, merged at coincident corners ---------------------------------


@pytest.mark.parametrize("ext, options", STL_FORMATS)
def test_stl_is_merged_at_coincident_corners(tmp_path, ext, options):
    v, f = awkward_mesh()
    f = f[np.random.default_rng(1).permutation(len(f))]  # faces in no particular order
    path = write(tmp_path / f"mesh.{ext}", v, f, options)
    loaded_v, loaded_f = wm.load_mesh(path)
    expected_v, expected_f = merged_by_hand(*soup(v, f))
    np.testing.assert_array_equal(loaded_v, expected_v)
    np.testing.assert_array_equal(loaded_f, expected_f)
    # the same triangles, in file order, on one vertex per distinct position used
    np.testing.assert_array_equal(loaded_v[loaded_f], v[f])
    assert len(loaded_v) == len(np.unique(v[np.unique(f)], axis=0)) < len(v)


@pytest.mark.parametrize("ext, options", STL_FORMATS)
def test_stl_pair_is_merged_with_one_map_and_morphs_in_one_piece(tmp_path, ext, options):
    v, f = awkward_mesh()
    w = deformed(v)
    a = write(tmp_path / f"a.{ext}", v, f, options)
    b = write(tmp_path / f"b.{ext}", w, f, options)
    src, tgt, faces = wm.load_pair(a, b)
    expected_v, expected_f = merged_by_hand(*soup(v, f))
    np.testing.assert_array_equal(src, expected_v)
    np.testing.assert_array_equal(faces, expected_f)
    np.testing.assert_array_equal(tgt[faces], w[f])  # the target's corners, merged by the source's map
    m = wm.ARAPMorph(src, tgt, faces, device="cpu")
    assert m.n_components == 1  # an unmerged soup falls apart into one piece per triangle
    np.testing.assert_allclose(m(1.0), tgt, rtol=0, atol=1e-9 * np.ptp(w, axis=0).max())
    # the same pair through load_mesh, one file at a time, agrees
    for path, pose in ((a, src), (b, tgt)):
        one_v, one_f = wm.load_mesh(path)
        np.testing.assert_array_equal(one_v, pose)
        np.testing.assert_array_equal(one_f, faces)


def test_stl_corner_order_within_each_file_is_what_counts(tmp_path):
    # a target whose triangles are listed in another order does not conform, even though
    # each file alone merges cleanly
    v, f = awkward_mesh()
    a = write(tmp_path / "a.stl", v, f)
    b = write(tmp_path / "b.stl", deformed(v), f[::-1])
    with pytest.raises(wm.MeshError, match=_all("conform", re.escape(str(a)), re.escape(str(b)))):
        wm.load_pair(a, b)


def test_mixed_formats_conform(tmp_path):
    v, f = awkward_mesh()
    w = deformed(v)
    src, tgt, faces = wm.load_pair(write(tmp_path / "a.obj", v, f), write(tmp_path / "b.glb", w, f))
    np.testing.assert_array_equal(src, v)
    np.testing.assert_array_equal(tgt, w)
    np.testing.assert_array_equal(faces, f)


# -- files that do not conform -------------------------------------------------------


@pytest.mark.parametrize("ext, options", INDEXED_FORMATS)
def test_different_vertex_counts(tmp_path, ext, options):
    v, f = awkward_mesh()
    a = write(tmp_path / f"a.{ext}", v, f, options)
    b = write(tmp_path / f"b.{ext}", np.vstack([deformed(v), [[9.0, 9.0, 9.0]]]), f, options)
    n = len(v)
    pattern = _all(re.escape(str(a)), re.escape(str(b)), rf"\b{n}\b", rf"\b{n + 1}\b", "conform")
    with pytest.raises(wm.MeshError, match=pattern):
        wm.load_pair(a, b)
    with pytest.raises(wm.MeshError, match=_all(rf"\b{n}\b", rf"\b{n + 1}\b", "conform")):
        wm.load_pair(b, a)


@pytest.mark.parametrize("ext, options", INDEXED_FORMATS)
def test_different_faces(tmp_path, ext, options):
    v, f = awkward_mesh()
    g = f.copy()
    g[17] = g[17, [1, 0, 2]]  # same triangle, other orientation
    g[63, 2] = 40 if g[63, 2] != 40 else 41
    a = write(tmp_path / f"a.{ext}", v, f, options)
    b = write(tmp_path / f"b.{ext}", deformed(v), g, options)
    with pytest.raises(wm.MeshError, match=_all(r"face 17\b", "conform", re.escape(str(a)), re.escape(str(b)))):
        wm.load_pair(a, b)


@pytest.mark.parametrize("ext, options", INDEXED_FORMATS)
def test_different_face_counts(tmp_path, ext, options):
    v, f = awkward_mesh()
    a = write(tmp_path / f"a.{ext}", v, f, options)
    b = write(tmp_path / f"b.{ext}", deformed(v), f[:-3], options)
    with pytest.raises(wm.MeshError, match=_all(rf"\b{len(f)}\b", rf"\b{len(f) - 3}\b", "faces", "conform")):
        wm.load_pair(a, b)


def test_indexed_mesh_and_an_stl_file_are_refused_together(tmp_path):
    v, f = awkward_mesh()
    a = write(tmp_path / "a.obj", v, f)
    b = write(tmp_path / "b.stl", v, f)  # STL keeps no shared vertices
    for pair in ((a, b), (b, a)):
        with pytest.raises(wm.MeshError, match=_all(re.escape(str(b)), "STL", "soup", "one format")):
            wm.load_pair(*pair)


def test_same_files_with_shuffled_vertices_do_not_conform(tmp_path):
    v, f = awkward_mesh()
    perm = np.random.default_rng(3).permutation(len(v))
    a = write(tmp_path / "a.ply", v, f)
    b = write(tmp_path / "b.ply", v[perm], np.argsort(perm)[f])
    with pytest.raises(wm.MeshError, match=_all(r"face \d+", "conform")):
        wm.load_pair(a, b)


# -- files that are not meshes -------------------------------------------------------


def test_missing_file(tmp_path):
    v, f = awkward_mesh()
    a = write(tmp_path / "a.obj", v, f)
    missing = tmp_path / "missing.obj"
    with pytest.raises(wm.MeshError, match=_all(re.escape(str(missing)), "no such file")):
        wm.load_pair(a, missing)
    with pytest.raises(wm.MeshError, match=re.escape(str(missing))):
        wm.load_pair(missing, a)
    with pytest.raises(wm.MeshError, match=re.escape(str(tmp_path))):
        wm.load_mesh(tmp_path)  # a directory


@pytest.mark.parametrize(
    "name, content",
    [("garbage.obj", b"this is not a mesh\n"), ("empty.ply", b""), ("junk.glb", b"\x00\x01\x02junk" * 10),
     ("empty.off", b"OFF\n0 0 0\n"), ("empty.stl", b"")],
)
def test_unreadable_files(tmp_path, name, content):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(wm.MeshError, match=re.escape(str(path))):
        wm.load_mesh(path)


def test_point_cloud_has_no_faces(tmp_path):
    path = tmp_path / "cloud.ply"
    trimesh.PointCloud(np.random.default_rng(0).normal(size=(20, 3))).export(str(path))
    with pytest.raises(wm.MeshError, match=_all(re.escape(str(path)), "no triangle")):
        wm.load_mesh(path)


def test_loaded_pair_is_checked(tmp_path):
    # files that conform but hold a degenerate face: the usual MeshError, naming the face
    v, f = awkward_mesh()
    w = deformed(v)
    j = 30
    w[f[j, 2]] = 0.5 * (w[f[j, 0]] + w[f[j, 1]])  # corner onto the midpoint of the opposite edge
    a, b = write(tmp_path / "a.off", v, f), write(tmp_path / "b.off", w, f)
    with pytest.raises(wm.MeshError, match=_all("target", re.escape(str(b)), "zero-area|collinear", rf"\b{j}\b")):
        wm.load_pair(a, b)


# -- textured files (uv coordinates, normals): what meshes from the field carry ----------

# trimesh's OBJ loader cuts and renumbers the vertices of textured files and its PLY
# loader (with fix_texture) reorders them: load_mesh reads OBJ itself and passes
# fix_texture=False for PLY. These tests hold that in place.


@pytest.mark.parametrize(
    "ext",
    [
        "obj",
        "ply",
        "glb",
        "off",
    ],
)
@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # trimesh's uv guess for unused vertices
def test_round_trip_of_a_textured_mesh(tmp_path, ext):
    # the awkward mesh (shuffled, a seam of duplicates, an unused vertex last) plus an
    # unused vertex in the middle, with per-vertex uv coordinates
    v, f = awkward_mesh()
    v = np.vstack([v[:10], [[3.0, 3.0, 3.0]], v[10:]])
    f = np.where(f >= 10, f + 1, f)
    uv = np.round(np.random.default_rng(2).random((len(v), 2)) * 64) / 64
    mesh = trimesh.Trimesh(v, f, visual=trimesh.visual.TextureVisuals(uv=uv), process=False)
    path = tmp_path / f"textured.{ext}"
    mesh.export(str(path))
    loaded_v, loaded_f = wm.load_mesh(path)
    np.testing.assert_array_equal(loaded_v, v)
    np.testing.assert_array_equal(loaded_f, f)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # trimesh's uv guess for the unused vertex
@pytest.mark.parametrize("corner", ["{i}/{i}", "{i}//1", "{i}/{i}/1"], ids=["vt", "vn", "vt-vn"])
def test_obj_with_texture_and_normal_indices(tmp_path, corner):
    lines = ["v 0 0 0", "v 1 0 0", "v 0 1 0", "v 1 1 0", "v 5 5 5",
             "vt 0 0", "vt 1 0", "vt 0 1", "vt 1 1", "vn 0 0 1"]
    for face in ((1, 2, 3), (2, 4, 3)):
        lines.append("f " + " ".join(corner.format(i=i) for i in face))
    path = tmp_path / "hand.obj"
    path.write_text("\n".join(lines) + "\n")
    v, f = wm.load_mesh(path)
    np.testing.assert_array_equal(v, [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [5, 5, 5]])
    np.testing.assert_array_equal(f, [[0, 1, 2], [1, 3, 2]])


def test_obj_with_and_without_texture_conform(tmp_path):
    # same vertex list in both files; only the source carries texture coordinates
    v, f = awkward_mesh()
    uv = np.round(np.random.default_rng(2).random((len(v), 2)) * 64) / 64
    a = tmp_path / "a.obj"
    trimesh.Trimesh(v, f, visual=trimesh.visual.TextureVisuals(uv=uv), process=False).export(str(a))
    b = write(tmp_path / "b.obj", deformed(v), f)
    src, tgt, faces = wm.load_pair(a, b)
    np.testing.assert_array_equal(src, v)
    np.testing.assert_array_equal(tgt, deformed(v))


# -- OBJ features of files from the field ---------------------------------------------

_SQUARE_AND_TAIL = ["v 0 0 0", "v 1 0 0", "v 0 1 0", "v 1 1 0", "v 2 0 0"]
_SQUARE_AND_TAIL_FACES = [[3, 1, 2], [0, 1, 2], [1, 4, 3]]


def test_obj_with_materials(tmp_path):
    path = tmp_path / "materials.obj"
    path.write_text("\n".join(_SQUARE_AND_TAIL + ["usemtl a", "f 4 2 3", "usemtl b", "f 1 2 3",
                                                   "usemtl a", "f 2 5 4"]) + "\n")
    v, f = wm.load_mesh(path)
    np.testing.assert_array_equal(v, [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 0, 0]])
    np.testing.assert_array_equal(f, _SQUARE_AND_TAIL_FACES)


def test_obj_with_objects_and_groups(tmp_path):
    path = tmp_path / "objects.obj"
    path.write_text("\n".join(["o first"] + _SQUARE_AND_TAIL[:4] + ["g top", "f 4 2 3", "f 1 2 3", "o second",
                                                                     _SQUARE_AND_TAIL[4], "f 2 5 4"]) + "\n")
    v, f = wm.load_mesh(path)
    np.testing.assert_array_equal(v, [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 0, 0]])
    np.testing.assert_array_equal(f, _SQUARE_AND_TAIL_FACES)


def test_obj_with_relative_indices(tmp_path):
    path = tmp_path / "relative.obj"
    path.write_text("\n".join(_SQUARE_AND_TAIL[:4] + ["f -1 -3 -2", "f 1 2 3", _SQUARE_AND_TAIL[4],
                                                      "f -4 -1 -2"]) + "\n")
    v, f = wm.load_mesh(path)
    np.testing.assert_array_equal(f, _SQUARE_AND_TAIL_FACES)


def test_degenerate_faces_can_be_allowed(tmp_path):
    # what `warpmorph info` uses to report degenerate faces instead of failing
    v, f = awkward_mesh()
    w = deformed(v)
    w[f[30, 2]] = 0.5 * (w[f[30, 0]] + w[f[30, 1]])
    src, tgt, faces = wm.load_pair(write(tmp_path / "a.ply", v, f), write(tmp_path / "b.ply", w, f),
                                   allow_degenerate=True)
    np.testing.assert_array_equal(tgt, w)
    np.testing.assert_array_equal(faces, f)


def test_coincident_labels():
    from warpmorph.io.seams import coincident_labels

    v = np.array([[1.0, 2, 3], [0.0, -0.0, 1], [1.0, 2, 3], [-0.0, 0.0, 1], [1.0, 2, 3 + 1e-15], [5.0, 5, 5]])
    # numbered by first appearance; -0.0 and 0.0 are one place; a difference of 1e-15 is not
    np.testing.assert_array_equal(coincident_labels(v), [0, 1, 0, 1, 2, 3])
    np.testing.assert_array_equal(coincident_labels(v[::-1]), [0, 1, 2, 3, 2, 3])


def test_load_poses_reads_every_file_against_the_first(tmp_path):
    from warpmorph.io.meshes import load_poses

    v, f = shapes.bar(3, 1, 1)
    poses = [v, shapes.bend(v, 0.5), shapes.bend(v, 1.0)]
    paths = [write(tmp_path / f"p{i}.obj", p, f) for i, p in enumerate(poses)]
    got, faces = load_poses(paths)
    assert len(got) == 3 and np.array_equal(faces, f)
    for read, written in zip(got, poses):
        np.testing.assert_allclose(read, written, atol=1e-6)
    with pytest.raises(ValueError, match="at least two mesh files"):
        load_poses(paths[:1])
    other = write(tmp_path / "other.obj", *shapes.bar(4, 1, 1))
    with pytest.raises(wm.MeshError, match="other.obj"):
        load_poses([paths[0], paths[1], other])
