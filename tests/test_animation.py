"""One-file animations (warpmorph.io.animation): glb checked against the glTF 2.0
rules and decoded here independently of the writer, usd read back with pxr,
npz with numpy; atomic writes; bad input."""

import json
import os
import struct
import sys

import numpy as np
import pygltflib
import pytest

from warpmorph import LinearMorph, MeshError, shapes
from warpmorph.io.animation import ANIMATION_FORMATS, VertexNormals, animation_format, write_animation

F32 = np.float32

# glTF 2.0: component type -> numpy dtype; element type -> component count
COMPONENT_DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
TYPE_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


# -- meshes --------------------------------------------------------------------


def small_mesh():
    """An icosphere with 42 vertices and 80 faces."""
    return shapes.icosphere(1)


def random_frames(k, vertices, seed=0, scale=0.3):
    """k frames: the vertices moved by independent random offsets (frame 0 as well)."""
    rng = np.random.default_rng(seed)
    return vertices[None] + scale * rng.standard_normal((k,) + vertices.shape)


# -- an independent glb reader ----------------------------------------------------


def glb_chunks(data):
    """(json dict, binary chunk bytes) of a GLB file, checking its container rules."""
    magic, version, length = struct.unpack_from("<III", data, 0)
    assert magic == 0x46546C67 and version == 2
    assert length == len(data)
    json_length, json_type = struct.unpack_from("<II", data, 12)
    assert json_type == 0x4E4F534A and json_length % 4 == 0
    document = json.loads(data[20:20 + json_length].decode("utf-8"))
    offset = 20 + json_length
    bin_length, bin_type = struct.unpack_from("<II", data, offset)
    assert bin_type == 0x004E4942 and bin_length % 4 == 0
    binary = data[offset + 8:offset + 8 + bin_length]
    assert offset + 8 + bin_length == length, "nothing may follow the BIN chunk"
    assert (offset + 8) % 4 == 0, "the binary chunk's data starts 4-byte aligned"
    return document, binary


def view_bytes(document, binary, view_index):
    view = document["bufferViews"][view_index]
    start = view.get("byteOffset", 0)
    return binary[start:start + view["byteLength"]]


def accessor_array(document, binary, index):
    """An accessor's elements as a (count, components) array: zeros without a
    bufferView, then the sparse substitution (glTF 2.0, 3.6.2)."""
    acc = document["accessors"][index]
    dtype = COMPONENT_DTYPES[acc["componentType"]]
    width = TYPE_SIZES[acc["type"]]
    count = acc["count"]
    if "bufferView" in acc:
        raw = view_bytes(document, binary, acc["bufferView"])
        start = acc.get("byteOffset", 0)
        values = np.frombuffer(raw, dtype=dtype, count=count * width, offset=start).reshape(count, width).copy()
    else:
        assert "byteOffset" not in acc, "byteOffset needs a bufferView"
        values = np.zeros((count, width), dtype=dtype)
    sparse = acc.get("sparse")
    if sparse:
        m = sparse["count"]
        idx_dtype = COMPONENT_DTYPES[sparse["indices"]["componentType"]]
        assert idx_dtype in (np.uint8, np.uint16, np.uint32)
        idx = np.frombuffer(view_bytes(document, binary, sparse["indices"]["bufferView"]), dtype=idx_dtype,
                            count=m, offset=sparse["indices"].get("byteOffset", 0))
        assert np.all(np.diff(idx.astype(np.int64)) > 0), "sparse indices must increase strictly"
        assert idx.size == 0 or int(idx.max()) < count
        vals = np.frombuffer(view_bytes(document, binary, sparse["values"]["bufferView"]), dtype=dtype,
                             count=m * width, offset=sparse["values"].get("byteOffset", 0)).reshape(m, width)
        values[idx] = vals
        for part in ("indices", "values"):
            view = document["bufferViews"][sparse[part]["bufferView"]]
            assert "target" not in view and "byteStride" not in view
    return values


def check_gltf_rules(document, binary, k, n, f):
    """The glTF 2.0 rules this kind of file touches, and its shape: one mesh,
    one primitive of n vertices and f triangles, k targets, one animation."""
    assert document["asset"]["version"] == "2.0"
    (buffer,) = document["buffers"]
    assert "uri" not in buffer
    assert len(binary) - 3 <= buffer["byteLength"] <= len(binary)
    for i, view in enumerate(document["bufferViews"]):
        start = view.get("byteOffset", 0)
        assert view["buffer"] == 0 and view["byteLength"] >= 1
        assert start % 4 == 0, f"bufferView {i} starts at {start}, not 4-byte aligned"
        assert start + view["byteLength"] <= buffer["byteLength"]
    for i, acc in enumerate(document["accessors"]):
        assert acc["componentType"] in COMPONENT_DTYPES and acc["type"] in TYPE_SIZES and acc["count"] >= 1
        size = np.dtype(COMPONENT_DTYPES[acc["componentType"]]).itemsize
        if "bufferView" in acc:
            view = document["bufferViews"][acc["bufferView"]]
            start = acc.get("byteOffset", 0)
            assert start % size == 0 and (view.get("byteOffset", 0) + start) % size == 0
            assert start + acc["count"] * TYPE_SIZES[acc["type"]] * size <= view["byteLength"], f"accessor {i}"
        if "min" in acc or "max" in acc:
            values = accessor_array(document, binary, i)
            assert acc["min"] == values.min(axis=0).tolist(), f"accessor {i}: min is not the data's"
            assert acc["max"] == values.max(axis=0).tolist(), f"accessor {i}: max is not the data's"

    (mesh,) = document["meshes"]
    (primitive,) = mesh["primitives"]
    assert primitive.get("mode", 4) == 4
    position = document["accessors"][primitive["attributes"]["POSITION"]]
    assert (position["componentType"], position["type"], position["count"]) == (5126, "VEC3", n)
    assert "min" in position and "max" in position
    indices = document["accessors"][primitive["indices"]]
    assert indices["type"] == "SCALAR" and indices["componentType"] in (5121, 5123, 5125)
    assert indices["count"] == 3 * f
    index_values = accessor_array(document, binary, primitive["indices"])
    assert int(index_values.max()) < n
    assert int(index_values.max()) < np.iinfo(COMPONENT_DTYPES[indices["componentType"]]).max  # restart value
    assert document["bufferViews"][indices["bufferView"]].get("target", 34963) == 34963

    targets = primitive["targets"]
    assert len(targets) == k and len(mesh["weights"]) == k
    assert len(mesh["extras"]["targetNames"]) == k
    for target in targets:
        acc = document["accessors"][target["POSITION"]]
        assert (acc["componentType"], acc["type"], acc["count"]) == (5126, "VEC3", n)
        assert "min" in acc and "max" in acc  # required for POSITION, targets included

    (animation,) = document["animations"]
    (channel,) = animation["channels"]
    assert channel["target"]["path"] == "weights"
    assert document["nodes"][channel["target"]["node"]]["mesh"] == 0
    sampler = animation["samplers"][channel["sampler"]]
    assert sampler.get("interpolation", "LINEAR") in ("LINEAR", "STEP")
    inp = document["accessors"][sampler["input"]]
    out = document["accessors"][sampler["output"]]
    assert (inp["componentType"], inp["type"]) == (5126, "SCALAR") and "min" in inp and "max" in inp
    assert (out["componentType"], out["type"]) == (5126, "SCALAR")
    assert out["count"] == inp["count"] * k, "one weight per target per key"
    key_times = accessor_array(document, binary, sampler["input"])[:, 0]
    assert np.all(np.diff(key_times) > 0)
    assert document["scenes"][document.get("scene", 0)]["nodes"] == [0]


def positions_at(document, binary, time):
    """The vertex positions a glTF player shows at ``time`` seconds: the
    sampler's weights at that time (LINEAR or STEP), base + sum of weighted
    targets, in float32 like a GPU."""
    (mesh,) = document["meshes"]
    (primitive,) = mesh["primitives"]
    sampler = document["animations"][0]["samplers"][0]
    key_times = accessor_array(document, binary, sampler["input"])[:, 0]
    k = len(primitive["targets"])
    weights = accessor_array(document, binary, sampler["output"])[:, 0].reshape(-1, k)
    i = int(np.clip(np.searchsorted(key_times, time, side="right") - 1, 0, len(key_times) - 1))
    w = weights[i].astype(F32)
    if sampler.get("interpolation", "LINEAR") == "LINEAR" and i + 1 < len(key_times) and time > key_times[i]:
        s = F32((time - key_times[i]) / (key_times[i + 1] - key_times[i]))
        w = (1 - s) * weights[i] + s * weights[i + 1]
    points = accessor_array(document, binary, primitive["attributes"]["POSITION"]).astype(F32)
    for j, target in enumerate(primitive["targets"]):
        if w[j] != 0:
            points = points + F32(w[j]) * accessor_array(document, binary, target["POSITION"])
    return points


def close_in_float32(actual, expected):
    """Equal to float32 precision: within two float32 ulps of the largest coordinate."""
    tolerance = 2 * np.spacing(F32(np.abs(expected).max()))
    np.testing.assert_allclose(actual, expected, rtol=0, atol=tolerance)


# -- glb -------------------------------------------------------------------------


def test_vertex_normals_sum_area_weighted_face_normals_face_by_face():
    rng = np.random.default_rng(3)
    points = rng.standard_normal((7, 3))
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2], [4, 5, 6], [4, 6, 5]])  # 4-6: two faces that cancel
    expected = np.zeros((8, 3))
    for a, b, c in faces:
        expected[[a, b, c]] += np.cross(points[b] - points[a], points[c] - points[a])
    expected[4:] = (0.0, 0.0, 1.0)  # cancelled, and vertex 7 in no face
    expected[:4] /= np.linalg.norm(expected[:4], axis=1)[:, None]
    np.testing.assert_allclose(VertexNormals(faces, 8)(np.vstack([points, [[9.0, 9.0, 9.0]]])), expected,
                               rtol=0, atol=1e-12)


@pytest.mark.parametrize("k", [1, 2, 7])
def test_glb_follows_gltf_rules_and_plays_each_frame_at_its_time(tmp_path, k):
    vertices, faces = small_mesh()
    frames = random_frames(k, vertices)
    times = np.linspace(0, 1, k)
    fps = 12.0
    path = write_animation(tmp_path / "anim.glb", frames, faces, times, fps=fps)
    assert path == os.fspath(tmp_path / "anim.glb")
    document, binary = glb_chunks((tmp_path / "anim.glb").read_bytes())
    check_gltf_rules(document, binary, k, len(vertices), len(faces))
    key_times = accessor_array(document, binary, document["animations"][0]["samplers"][0]["input"])[:, 0]
    np.testing.assert_allclose(key_times, np.arange(k) / fps, rtol=1e-7)
    for i in range(k):
        close_in_float32(positions_at(document, binary, F32(i / fps)), frames[i])
    indices = accessor_array(document, binary, document["meshes"][0]["primitives"][0]["indices"])
    np.testing.assert_array_equal(indices.reshape(-1, 3), faces)


def test_glb_between_keys_blends_the_two_neighbouring_frames(tmp_path):
    vertices, faces = small_mesh()
    frames = random_frames(4, vertices, seed=3)
    write_animation(tmp_path / "a.glb", frames, faces, np.linspace(0, 1, 4), fps=10)
    document, binary = glb_chunks((tmp_path / "a.glb").read_bytes())
    close_in_float32(positions_at(document, binary, 0.15), 0.5 * (frames[1] + frames[2]))
    close_in_float32(positions_at(document, binary, 1.0), frames[3])  # past the end: the last frame


def test_glb_reads_back_with_pygltflib(tmp_path):
    vertices, faces = small_mesh()
    frames = random_frames(3, vertices, seed=1)
    write_animation(tmp_path / "a.glb", frames, faces, [0, 0.5, 1])
    gltf = pygltflib.GLTF2.load(tmp_path / "a.glb")
    blob = gltf.binary_blob()
    primitive = gltf.meshes[0].primitives[0]
    assert len(primitive.targets) == 3 and gltf.buffers[0].byteLength == len(blob)

    def read(index):
        acc = gltf.accessors[index]
        assert acc.sparse is None, "random frames move every vertex: dense storage"
        if acc.bufferView is None:
            return np.zeros((acc.count, 3), np.float32)
        view = gltf.bufferViews[acc.bufferView]
        return np.frombuffer(blob, np.float32, acc.count * 3, view.byteOffset + (acc.byteOffset or 0)).reshape(-1, 3)

    base = read(primitive.attributes.POSITION)
    for i, target in enumerate(primitive.targets):
        close_in_float32(base + read(target["POSITION"]), frames[i])


def test_glb_stores_partly_still_frames_sparse_and_exactly(tmp_path):
    vertices, faces = shapes.bar(24, 3, 3)  # 308 vertices: sparse indices need 2 bytes
    n = len(vertices)
    moving = np.arange(0, n, 10)
    frames = np.repeat(vertices[None], 5, axis=0)
    frames[1:, moving] += np.linspace(0.1, 0.4, 4)[:, None, None]
    frames[3] = vertices  # a frame equal to the first: no data at all
    write_animation(tmp_path / "sparse.glb", frames, faces, np.linspace(0, 1, 5))
    write_animation(tmp_path / "dense.glb", random_frames(5, vertices), faces, np.linspace(0, 1, 5))
    data = (tmp_path / "sparse.glb").read_bytes()
    document, binary = glb_chunks(data)
    check_gltf_rules(document, binary, 5, n, len(faces))
    targets = [document["accessors"][t["POSITION"]] for t in document["meshes"][0]["primitives"][0]["targets"]]
    assert ["sparse" in acc for acc in targets] == [False, True, True, False, True]
    assert [acc["sparse"]["count"] for acc in targets if "sparse" in acc] == [moving.size] * 3
    assert all("bufferView" not in acc for acc in targets)
    for i in range(5):
        close_in_float32(positions_at(document, binary, F32(i / 24)), frames[i])
    # every POSITION target of the dense file moves all n vertices (12 bytes each); the
    # sparse file stores 2-byte indices (padded to 4) and 12-byte values of the
    # m moving vertices for three targets, nothing for the still frame 3
    m = moving.size
    dense_document, _ = glb_chunks((tmp_path / "dense.glb").read_bytes())
    assert position_target_bytes(dense_document) == 4 * 12 * n  # frame 0 is the base: no data
    assert position_target_bytes(document) == 3 * (2 * m + (-2 * m % 4) + 12 * m)


def position_target_bytes(document):
    """Bytes of the buffer views that the POSITION accessors of the targets use (padded to 4)."""
    views = []
    for target in document["meshes"][0]["primitives"][0]["targets"]:
        acc = document["accessors"][target["POSITION"]]
        views += [acc["bufferView"]] if "bufferView" in acc else []
        if "sparse" in acc:
            views += [acc["sparse"]["indices"]["bufferView"], acc["sparse"]["values"]["bufferView"]]
    lengths = [document["bufferViews"][v]["byteLength"] for v in views]
    return sum(length + (-length % 4) for length in lengths)


def test_glb_uses_32_bit_indices_past_65535_vertices(tmp_path):
    n = 70_000
    vertices = np.zeros((n, 3))
    vertices[:, 0] = np.arange(n)
    vertices[-3:] = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
    faces = np.array([[n - 3, n - 2, n - 1], [0, 1, n - 1]])
    frames = np.stack([vertices, vertices + 1.0])
    write_animation(tmp_path / "big.glb", frames, faces, [0, 1])
    document, binary = glb_chunks((tmp_path / "big.glb").read_bytes())
    check_gltf_rules(document, binary, 2, n, 2)
    assert document["accessors"][document["meshes"][0]["primitives"][0]["indices"]]["componentType"] == 5125
    close_in_float32(positions_at(document, binary, F32(1 / 24)), frames[1])


# -- usd -------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".usd", ".usda", ".usdc"])
def test_usd_mesh_has_one_points_sample_per_frame(tmp_path, suffix):
    pytest.importorskip("pxr", reason='usd-core is not installed (pip install "warpmorph[usd]")')
    from pxr import Usd, UsdGeom

    vertices, faces = small_mesh()
    frames = random_frames(4, vertices, seed=2)
    path = tmp_path / f"anim{suffix}"
    write_animation(path, frames, faces, np.linspace(0, 1, 4), fps=30)
    stage = Usd.Stage.Open(str(path))
    assert stage.GetTimeCodesPerSecond() == 30 and stage.GetFramesPerSecond() == 30
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0, 3)
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    meshes = [prim for prim in stage.Traverse() if prim.IsA(UsdGeom.Mesh)]
    assert len(meshes) == 1
    mesh = UsdGeom.Mesh(meshes[0])
    np.testing.assert_array_equal(np.array(mesh.GetFaceVertexCountsAttr().Get()), np.full(len(faces), 3))
    np.testing.assert_array_equal(np.array(mesh.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3), faces)
    points = mesh.GetPointsAttr()
    assert list(points.GetTimeSamples()) == [0, 1, 2, 3]
    for i in range(4):
        np.testing.assert_array_equal(np.array(points.Get(i)), frames[i].astype(F32))
        extent = np.array(mesh.GetExtentAttr().Get(i))
        np.testing.assert_array_equal(extent, [frames[i].astype(F32).min(0), frames[i].astype(F32).max(0)])


def test_usd_without_usd_core_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pxr", None)  # import pxr now raises ImportError
    vertices, faces = small_mesh()
    with pytest.raises(ImportError, match=r'pip install "warpmorph\[usd\]"'):
        write_animation(tmp_path / "a.usd", random_frames(2, vertices), faces, [0, 1])
    with pytest.raises(ImportError, match="usd-core"):
        animation_format("a.usdc")
    assert os.listdir(tmp_path) == []


# -- npz -------------------------------------------------------------------------


def test_npz_holds_frames_times_faces_and_fps(tmp_path):
    vertices, faces = small_mesh()
    frames = random_frames(5, vertices, seed=4)
    times = np.array([0.0, 0.1, 0.5, 0.9, 1.0])
    write_animation(tmp_path / "a.npz", frames, faces, times, fps=60)
    with np.load(tmp_path / "a.npz", allow_pickle=False) as data:
        assert sorted(data.files) == ["faces", "fps", "frames", "times"]
        assert data["frames"].dtype == np.float64 and data["frames"].shape == (5, len(vertices), 3)
        np.testing.assert_array_equal(data["frames"], frames)
        np.testing.assert_array_equal(data["times"], times)
        np.testing.assert_array_equal(data["faces"], faces)
        assert data["fps"].shape == () and float(data["fps"]) == 60.0


def test_frames_from_a_morph_round_trip_through_every_format(tmp_path):
    vertices, faces = shapes.bar(6, 2, 2)
    morph = LinearMorph(vertices, shapes.bend(vertices, 1.0), faces)
    times = np.linspace(0, 1, 6)
    frames = morph.batch(times)
    write_animation(tmp_path / "a.npz", frames, faces, times)
    with np.load(tmp_path / "a.npz") as data:
        np.testing.assert_array_equal(data["frames"][2], morph(times[2]))
    write_animation(tmp_path / "a.glb", frames, faces, times, fps=24)
    document, binary = glb_chunks((tmp_path / "a.glb").read_bytes())
    close_in_float32(positions_at(document, binary, F32(2 / 24)), morph(times[2]))


# -- every format: progress, atomicity, format choice -----------------------------------


def formats_here():
    names = ["glb", "npz"]
    try:
        import pxr  # noqa: F401

        names.append("usd")
    except ImportError:
        pass
    return names


@pytest.mark.parametrize("fmt", formats_here())
def test_on_frame_sees_every_frame_in_order(tmp_path, fmt):
    vertices, faces = small_mesh()
    frames = np.repeat(vertices[None], 5, axis=0)
    frames[2] += 0.1  # frames 0, 1, 3, 4 equal frame 0: no glb data of their own
    seen = []
    write_animation(tmp_path / f"a.{fmt}", frames, faces, np.linspace(0, 1, 5), on_frame=seen.append)
    assert seen == [0, 1, 2, 3, 4]


@pytest.mark.parametrize("fmt", formats_here())
def test_a_failing_write_leaves_no_file_and_no_temporary_file(tmp_path, fmt):
    vertices, faces = small_mesh()
    path = tmp_path / f"a.{fmt}"

    def fail(i):
        if i == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_animation(path, random_frames(4, vertices), faces, np.linspace(0, 1, 4), on_frame=fail)
    assert os.listdir(tmp_path) == []
    path.write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt):
        write_animation(path, random_frames(4, vertices), faces, np.linspace(0, 1, 4), on_frame=fail)
    assert os.listdir(tmp_path) == [path.name] and path.read_bytes() == b"old"


def test_format_comes_from_the_suffix_or_the_argument(tmp_path):
    assert animation_format("x.GLB") == "glb" and animation_format("x.npz") == "npz"
    assert animation_format("x.bin", file_format="npz") == "npz"
    assert set(ANIMATION_FORMATS) == {"glb", "usd", "npz"}
    vertices, faces = small_mesh()
    write_animation(tmp_path / "frames.data", random_frames(2, vertices), faces, [0, 1], file_format="glb")
    assert (tmp_path / "frames.data").read_bytes()[:4] == b"glTF"


# -- bad input ---------------------------------------------------------------------


def bad_call(tmp_path, **changes):
    vertices, faces = small_mesh()
    args = {"path": tmp_path / "a.glb", "frames": random_frames(3, vertices), "faces": faces,
            "times": [0, 0.5, 1], "fps": 24.0}
    args.update(changes)
    return args


@pytest.mark.parametrize("changes, error, message", [
    ({"frames": np.empty((0, 42, 3))}, ValueError, "at least one frame"),
    ({"frames": [np.zeros((42, 3)), np.zeros((41, 3))]}, ValueError, "same shape"),
    ({"frames": np.zeros((3, 42))}, ValueError, r"shape \(k, n, 3\)"),
    ({"frames": np.full((3, 42, 3), "a")}, ValueError, "real numbers"),
    ({"faces": [[0, 1, 42]]}, MeshError, "out of range"),
    ({"faces": [[0, 1, 2, 3]]}, MeshError, r"shape \(f, 3\)"),
    ({"faces": [[0.0, 1.0, 2.0]]}, MeshError, "integer"),
    ({"times": [0, 1]}, ValueError, "one time per frame"),
    ({"times": [0, np.nan, 1]}, ValueError, "finite"),
    ({"fps": 0}, ValueError, "fps"),
    ({"fps": -24}, ValueError, "fps"),
    ({"fps": float("nan")}, ValueError, "fps"),
    ({"fps": float("inf")}, ValueError, "fps"),
    ({"fps": True}, ValueError, "fps"),
    ({"fps": "24"}, ValueError, "fps"),
    ({"path": "anim.obj"}, ValueError, r"\.glb.*\.usd.*\.npz"),
    ({"path": "anim"}, ValueError, "suffix"),
    ({"file_format": "fbx"}, ValueError, "glb, usd, npz"),
    ({"path": "anim.bin", "file_format": "usd"}, ValueError, r"\.usd, \.usda, \.usdc or \.usdz"),
])
def test_bad_input_is_a_clear_error_and_writes_nothing(tmp_path, changes, error, message):
    with pytest.raises(error, match=message):
        write_animation(**bad_call(tmp_path, **changes))
    assert os.listdir(tmp_path) == []


def test_nan_names_the_frame_and_the_vertex(tmp_path):
    vertices, faces = small_mesh()
    frames = random_frames(3, vertices)
    frames[1, 7, 2] = np.nan
    for fmt in ("glb", "npz"):
        with pytest.raises(ValueError, match="frame 1: NaN or infinite coordinates at vertex 7"):
            write_animation(tmp_path / f"a.{fmt}", frames, faces, [0, 0.5, 1])
    frames[1, 7, 2] = 1e39  # finite in float64, infinite in float32
    with pytest.raises(ValueError, match="frame 1: vertex 7 lies beyond the float32 range"):
        write_animation(tmp_path / "a.glb", frames, faces, [0, 0.5, 1])
    write_animation(tmp_path / "a.npz", frames, faces, [0, 0.5, 1])  # npz keeps float64
    assert os.listdir(tmp_path) == ["a.npz"]


def test_a_missing_folder_is_an_os_error_naming_it(tmp_path):
    vertices, faces = small_mesh()
    with pytest.raises(FileNotFoundError, match="No such file or directory"):
        write_animation(tmp_path / "no" / "a.glb", random_frames(2, vertices), faces, [0, 1])


# -- the Khronos glTF validator, where it is installed -------------------------------

VALIDATE_JS = """
const validator = require('gltf-validator'); const fs = require('fs');
(async () => {
  const reports = [];
  for (const f of process.argv.slice(1)) {
    const r = await validator.validateBytes(new Uint8Array(fs.readFileSync(f)));
    reports.push({file: f, errors: r.issues.numErrors, warnings: r.issues.numWarnings, messages: r.issues.messages});
  }
  console.log(JSON.stringify(reports));
})();
"""


def khronos_validator():
    """The ``node`` command when it can load the npm package gltf-validator
    (e.g. ``npm install gltf-validator`` and NODE_PATH=.../node_modules), else None."""
    import shutil
    import subprocess

    node = shutil.which("node")
    if node is None:
        return None
    found = subprocess.run([node, "-e", "require.resolve('gltf-validator')"], capture_output=True)
    return node if found.returncode == 0 else None


def test_khronos_validator_finds_no_error_or_warning(tmp_path):
    import subprocess

    node = khronos_validator()
    if node is None:
        pytest.skip("the Khronos glTF validator is not installed (node and the npm package gltf-validator)")
    vertices, faces = small_mesh()
    still = np.repeat(vertices[None], 4, axis=0)
    still[1:, ::5] += 0.2
    files = []
    for name, frames in (("one", random_frames(1, vertices)), ("dense", random_frames(6, vertices)),
                         ("sparse", still)):
        files.append(str(tmp_path / f"{name}.glb"))
        write_animation(files[-1], frames, faces, np.linspace(0, 1, len(frames)))
    result = subprocess.run([node, "-e", VALIDATE_JS, *files], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    for report in json.loads(result.stdout):
        assert (report["errors"], report["warnings"]) == (0, 0), report
