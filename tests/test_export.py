"""Frame files: formats, vertex order kept, atomic writes, output directories."""

import os

import numpy as np
import pytest
import trimesh

# OBJ keeps 8 decimals; PLY and GLB store float32
from warpmorph import shapes
from warpmorph.io import frames as export

TOLERANCE = {"obj": 1e-7, "ply": 1e-6, "glb": 1e-6}


def _load(path):
    mesh = trimesh.load(path, process=False, force="mesh", maintain_order=True)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


@pytest.fixture
def scrambled():
    """A bar with its vertices in a random order and two coincident vertices that must stay apart."""
    v, f = shapes.bar(3, 2, 2)
    rng = np.random.default_rng(7)
    perm = rng.permutation(v.shape[0])
    inverse = np.argsort(perm)
    v = v[perm] * 1.2345678
    f = inverse[f]
    # an extra triangle whose first corner sits exactly on vertex 0
    extra = np.array([v[0], v[0] + [0, 0, 1], v[0] + [0, 1, 0]])
    n = v.shape[0]
    return np.vstack([v, extra]), np.vstack([f, [[n, n + 1, n + 2]]])


@pytest.mark.parametrize("fmt", export.FORMATS)
def test_round_trip_keeps_vertex_order_and_faces(tmp_path, scrambled, fmt):
    v, f = scrambled
    path = tmp_path / f"mesh.{fmt}"
    export.write_mesh(path, v, f)
    back_v, back_f = _load(path)
    assert back_v.shape == v.shape
    assert np.array_equal(back_f, f)
    assert np.allclose(back_v, v, atol=TOLERANCE[fmt] * np.abs(v).max(), rtol=0)


def test_format_from_argument_or_extension(tmp_path, scrambled):
    v, f = scrambled
    export.write_mesh(tmp_path / "mesh.PLY", v, f)
    assert (tmp_path / "mesh.PLY").read_bytes().startswith(b"ply")
    export.write_mesh(tmp_path / "mesh.bin", v, f, file_format="glb")
    assert (tmp_path / "mesh.bin").read_bytes()[:4] == b"glTF"
    with pytest.raises(ValueError, match="unknown mesh format"):
        export.write_mesh(tmp_path / "mesh.stl", v, f)
    with pytest.raises(ValueError, match="obj, ply, glb"):
        export.check_format("fbx")


def test_write_frames_names_and_contents(tmp_path):
    v, f = shapes.bar(2, 1, 1)
    frames = [v + k for k in range(3)]
    paths = export.write_frames(tmp_path, frames, f, "obj", times=[0.0, 0.5, 1.0], start=10)
    assert [os.path.basename(p) for p in paths] == ["frame_0010.obj", "frame_0011.obj", "frame_0012.obj"]
    for k, p in enumerate(paths):
        back_v, back_f = _load(p)
        assert np.allclose(back_v, v + k, atol=1e-7)
        assert np.array_equal(back_f, f)
    assert "t = 0.5" in open(paths[1]).read().splitlines()[0]
    assert sorted(os.listdir(tmp_path)) == ["frame_0010.obj", "frame_0011.obj", "frame_0012.obj"]


def test_written_files_are_readable_by_others(tmp_path):
    old = os.umask(0o022)
    try:
        export.atomic_write_bytes(tmp_path / "a.bin", b"x")
    finally:
        os.umask(old)
    assert (os.stat(tmp_path / "a.bin").st_mode & 0o777) == 0o644


def _failing_writer(exc):
    def write_half(fh, data):
        fh.write(data[: len(data) // 2])
        fh.flush()
        raise exc

    return write_half


@pytest.mark.parametrize("exc", [OSError(28, "No space left on device"), KeyboardInterrupt()])
def test_interrupted_write_leaves_nothing(tmp_path, monkeypatch, exc):
    v, f = shapes.bar(4, 2, 2)
    monkeypatch.setattr(export, "_write_all", _failing_writer(exc))
    with pytest.raises(type(exc)):
        export.write_mesh(tmp_path / "frame_0000.obj", v, f)
    assert os.listdir(tmp_path) == []


def test_interrupted_overwrite_keeps_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "frame_0000.obj"
    path.write_bytes(b"old complete file")
    monkeypatch.setattr(export, "_write_all", _failing_writer(OSError("disk on fire")))
    with pytest.raises(OSError):
        export.atomic_write_bytes(path, b"new content that never lands")
    assert path.read_bytes() == b"old complete file"
    assert os.listdir(tmp_path) == ["frame_0000.obj"]


def test_interrupted_sequence_keeps_complete_frames_only(tmp_path, monkeypatch):
    v, f = shapes.bar(2, 1, 1)
    real = export._write_all
    calls = []

    def fail_third(fh, data):
        calls.append(1)
        if len(calls) == 3:
            _failing_writer(OSError("interrupted"))(fh, data)
        real(fh, data)

    monkeypatch.setattr(export, "_write_all", fail_third)
    with pytest.raises(OSError):
        export.write_frames(tmp_path, [v] * 5, f, "ply")
    assert sorted(os.listdir(tmp_path)) == ["frame_0000.ply", "frame_0001.ply"]
    for name in os.listdir(tmp_path):
        assert _load(tmp_path / name)[0].shape == v.shape


def test_prepare_directory(tmp_path):
    fresh = tmp_path / "a" / "b"
    export.prepare_directory(fresh)
    assert fresh.is_dir()

    (fresh / "frame_0000.obj").write_text("old")
    (fresh / "frame_0001.glb").write_text("old")
    (fresh / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="not empty"):
        export.prepare_directory(fresh)
    assert sorted(os.listdir(fresh)) == ["frame_0000.obj", "frame_0001.glb", "notes.txt"]
    export.prepare_directory(fresh, force=True)
    assert os.listdir(fresh) == ["notes.txt"]

    (tmp_path / "file").write_text("x")
    with pytest.raises(FileExistsError, match="not a directory"):
        export.prepare_directory(tmp_path / "file", force=True)
