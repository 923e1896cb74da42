"""``warpmorph morph --method shells``: the frames of ARAPMorph(refine="shells"),
and its options refused without it."""

import numpy as np
import pytest
import trimesh

import warpmorph as wm
from warpmorph import shapes
from warpmorph.cli import main as cli


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    d = tmp_path_factory.mktemp("shells-cli")
    v, f = shapes.bar(6, 2, 2)
    w = shapes.bend(v, 1.5)
    paths = []
    for name, points in (("src", v), ("tgt", w)):
        paths.append(str(d / f"{name}.obj"))
        trimesh.Trimesh(points, f, process=False).export(paths[-1])
    return v, w, f, paths


def _load(path):
    return np.asarray(trimesh.load(path, process=False, force="mesh", maintain_order=True).vertices)


def test_method_shells_writes_the_refined_frames(pair, tmp_path, capsys):
    v, w, f, (src, tgt) = pair
    code = cli.main(["morph", src, tgt, "--out", str(tmp_path), "--device", "cpu", "--t", "0,0.4", "-q",
                     "--method", "shells", "--refine-iterations", "2", "--bending-weight", "0.2",
                     "--volume-weight", "0.05"])
    assert code == 0, capsys.readouterr().err
    expected = wm.ARAPMorph(v, w, f, device="cpu", refine="shells", refine_iterations=2, bending_weight=0.2,
                           volume_weight=0.05)(0.4)
    plain = wm.ARAPMorph(v, w, f, device="cpu")(0.4)
    frame = _load(tmp_path / "frame_0001.obj")
    assert np.abs(frame - expected).max() < 1e-6 < np.abs(frame - plain).max()
    assert np.abs(_load(tmp_path / "frame_0000.obj") - v).max() < 1e-7


@pytest.mark.parametrize("options", [["--refine-iterations", "2"], ["--bending-weight", "0.5", "--method", "linear"],
                                     ["--volume-weight", "0.1"]])
def test_refinement_options_need_method_shells(pair, tmp_path, capsys, options):
    _, _, _, (src, tgt) = pair
    code = cli.main(["morph", src, tgt, "--out", str(tmp_path), "--device", "cpu", "-q", *options])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "appl" in err[0] and "--method shells" in err[0], err


@pytest.mark.parametrize("option, value", [("--volume-weight", "-1"), ("--bending-weight", "-0.5"),
                                           ("--volume-weight", "1e200"), ("--refine-iterations", "101")])
def test_bad_refinement_values_name_the_flag(pair, tmp_path, capsys, option, value):
    _, _, _, (src, tgt) = pair
    code = cli.main(["morph", src, tgt, "--out", str(tmp_path), "--device", "cpu", "-q", "--method", "shells",
                     option, value])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and option in err[-1] and value in err[-1], err
    assert not any(tmp_path.iterdir())  # nothing written
