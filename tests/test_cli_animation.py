"""``warpmorph morph --out FILE.glb|.usd|.npz``: one animation file, through the command line.

The file formats themselves are tested in test_animation.py; here: the
``--out`` / ``--format`` rule, that ``--fps`` and the frames reach the file,
and what is refused.
"""

import os

import numpy as np
import pytest
import trimesh

import warpmorph as wm
from warpmorph import shapes
from warpmorph.cli import main as cli

pytest.importorskip("warpmorph.io.animation")

TIMES = [0.0, 0.25, 0.5, 0.75, 1.0]


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    d = tmp_path_factory.mktemp("anim-meshes")
    v, f = shapes.bar(6, 2, 2)
    w, mid = shapes.bend(v, 1.5), shapes.twist(v, 0.8)
    out = {"V": v, "W": w, "M": mid, "F": f}
    for name, pts in (("src", v), ("tgt", w), ("mid", mid)):
        trimesh.Trimesh(pts, f, process=False).export(d / f"{name}.obj")
        out[name] = str(d / f"{name}.obj")
    # the command morphs what the files hold (8 decimals): compare with the library on the same numbers
    out["V"], out["W"], _ = wm.load_pair(out["src"], out["tgt"])
    out["M"] = wm.load_pair(out["src"], out["mid"])[1]
    return out


def _run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _assert_error(code, err, *words):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("warpmorph: error: "), err
    for w in words:
        assert w in lines[0], (w, lines[0])


def test_npz_holds_the_library_frames(meshes, tmp_path, capsys):
    path = tmp_path / "anim.npz"
    code, out, err = _run(capsys, "morph", meshes["src"], meshes["tgt"], "--out", path, "--frames", 5,
                          "--fps", 30, "--device", "cpu", "--area-weighted")
    assert code == 0, err
    assert f"wrote {path}: 5 frames, npz, 30 fps" in out
    data = np.load(path)
    expected = wm.ARAPMorph(meshes["V"], meshes["W"], meshes["F"], area_weighted=True).batch(TIMES)
    np.testing.assert_allclose(data["frames"], expected, atol=1e-12, rtol=0)
    np.testing.assert_allclose(data["times"], TIMES)
    np.testing.assert_array_equal(data["faces"], meshes["F"])
    assert float(data["fps"]) == 30.0
    assert os.listdir(tmp_path) == ["anim.npz"]  # no temporary file left


def test_key_sequence_into_npz(meshes, tmp_path, capsys):
    path = tmp_path / "keys.npz"
    code, _, err = _run(capsys, "morph", meshes["src"], meshes["mid"], meshes["tgt"], "--times", "0,1,3",
                        "--timing", "ease", "--t", "0,0.5,1,2,3", "--out", path, "--device", "cpu")
    assert code == 0, err
    P = [meshes["V"], meshes["M"], meshes["W"]]
    expected = wm.KeyframeMorph(P, meshes["F"], times=[0, 1, 3], timing="ease").batch([0, 0.5, 1, 2, 3])
    np.testing.assert_allclose(np.load(path)["frames"], expected, atol=1e-12, rtol=0)


def test_glb_plays_at_fps(meshes, tmp_path, capsys):
    pygltflib = pytest.importorskip("pygltflib")
    path = tmp_path / "anim.glb"
    code, out, err = _run(capsys, "morph", meshes["src"], meshes["tgt"], "--out", path, "--frames", 5,
                          "--fps", 10, "--format", "glb", "--method", "linear")
    assert code == 0, err
    gltf = pygltflib.GLTF2.load(str(path))
    primitive = gltf.meshes[0].primitives[0]
    assert len(primitive.targets) >= 4  # one morph target per frame after the first at least
    sampler = gltf.animations[0].samplers[0]
    assert gltf.accessors[sampler.input].max[0] == pytest.approx(4 / 10)  # last frame at (k - 1) / fps
    base = gltf.accessors[primitive.attributes.POSITION]
    np.testing.assert_allclose(base.min, meshes["V"].min(axis=0), atol=1e-6)  # frame 0 is the source


def test_usd_time_samples(meshes, tmp_path, capsys):
    pytest.importorskip("pxr", reason="usd-core not installed")
    from pxr import Usd, UsdGeom

    path = tmp_path / "anim.usda"
    code, _, err = _run(capsys, "morph", meshes["src"], meshes["tgt"], "--out", path, "--frames", 3,
                        "--fps", 12, "--method", "linear")
    assert code == 0, err
    stage = Usd.Stage.Open(str(path))
    assert stage.GetTimeCodesPerSecond() == 12
    mesh = next(UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    points = np.asarray(mesh.GetPointsAttr().Get(2), dtype=np.float64)
    np.testing.assert_allclose(points, meshes["W"], atol=1e-5)


def test_usd_without_usd_core_is_one_line(meshes, tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "pxr", None)  # what an install without usd-core sees: ImportError
    path = tmp_path / "anim.usd"
    code, out, err = _run(capsys, "morph", meshes["src"], meshes["tgt"], "--out", path, "--frames", 2,
                          "--method", "linear")
    _assert_error(code, err, "usd-core", 'pip install "warpmorph[usd]"')
    assert not path.exists() and os.listdir(tmp_path) == []


def test_existing_file_needs_force(meshes, tmp_path, capsys):
    path = tmp_path / "anim.npz"
    path.write_bytes(b"an older file")
    args = ["morph", meshes["src"], meshes["tgt"], "--out", path, "--frames", 2, "--method", "linear"]
    code, _, err = _run(capsys, *args)
    _assert_error(code, err, "exists", "--force")
    assert path.read_bytes() == b"an older file"
    code, _, err = _run(capsys, *args, "--force")
    assert code == 0, err
    assert np.load(path)["frames"].shape == (2,) + meshes["V"].shape


@pytest.mark.parametrize(
    "out, args, words",
    [
        ("anim.glb", ["--format", "ply"], ["glb animation file", "--format is ply", "give --out a directory"]),
        ("anim.npz", ["--format", "usd"], ["npz animation file", "--format is usd", ".usd"]),
        ("frames", ["--format", "npz"], ["--format npz writes one animation file", ".npz"]),
        ("frames", ["--fps", "30"], ["--fps applies to an animation file"]),
        ("anim.glb", ["--fps", "-3"], ["--fps"]),
    ],
)
def test_out_and_format_must_agree(meshes, tmp_path, capsys, out, args, words):
    code, _, err = _run(capsys, "morph", meshes["src"], meshes["tgt"], "--out", tmp_path / out, *args)
    _assert_error(code, err, *words)
    assert os.listdir(tmp_path) == []


def test_a_directory_named_like_an_animation(meshes, tmp_path, capsys):
    folder = tmp_path / "looks.glb"
    folder.mkdir()
    code, _, err = _run(capsys, "morph", meshes["src"], meshes["tgt"], "--out", folder, "--method", "linear")
    _assert_error(code, err, "is a directory")
