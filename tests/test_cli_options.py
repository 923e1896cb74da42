"""Every morph option through the command line: it reaches the library, and a
bad value gets exit status 2 and one line.

The frames the command writes (OBJ, 8 decimals) are compared with the library
called directly with the same option, on a pair where that option changes the
frames by far more than the file's precision.
"""

import os

import numpy as np
import pytest
import trimesh
from PIL import Image

import warpmorph as wm
from warpmorph import arap as arap_module
from warpmorph import keyframes as keyframes_module
from warpmorph import runtime, shapes
from warpmorph.cli import build
from warpmorph.cli import main as cli

OBJ_ATOL = 1e-7
TIMES = [0.0, 0.3, 0.5, 1.0]


def _write_obj(path, v, f):
    trimesh.Trimesh(v, f, process=False).export(path)
    return str(path)


def _load(path):
    mesh = trimesh.load(path, process=False, force="mesh", maintain_order=True)
    return np.asarray(mesh.vertices)


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    d = tmp_path_factory.mktemp("opt-meshes")
    v, f = shapes.bar(6, 2, 2)
    # bent and twisted past 180 degrees: anchor, weighting and rotation branches all matter here
    w = shapes.twist(shapes.bend(v, 1.0), np.radians(240))
    mid = shapes.bend(v, 0.8)
    return {"V": v, "W": w, "M": mid, "F": f, "src": _write_obj(d / "src.obj", v, f),
            "tgt": _write_obj(d / "tgt.obj", w, f), "mid": _write_obj(d / "mid.obj", mid, f), "dir": d}


def _run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _assert_error(code, err, *words):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("warpmorph: error: ")
    for w in words:
        assert w in lines[0], (w, lines[0])


def _frames(out, k):
    return np.stack([_load(out / f"frame_{i:04d}.obj") for i in range(k)])


def _morph_frames(capsys, meshes, out, *options, files=("src", "tgt"), times=TIMES):
    code, _, err = _run(capsys, "morph", *(meshes[n] for n in files), "--out", out, "--device", "cpu",
                        "--t", ",".join(str(t) for t in times), "-q", *options)
    assert code == 0, err
    return _frames(out, len(times))


@pytest.mark.parametrize(
    "options, kwargs",
    [
        (["--anchor", "57"], {"anchor": 57}),
        (["--area-weighted"], {"area_weighted": True}),
        (["--no-consistent-rotations"], {"consistent_rotations": False}),
        (["--anchor", "5", "--area-weighted", "--no-consistent-rotations"],
         {"anchor": 5, "area_weighted": True, "consistent_rotations": False}),
    ],
)
def test_arap_options_change_the_frames_as_the_library_does(meshes, tmp_path, capsys, options, kwargs):
    V, W, F = meshes["V"], meshes["W"], meshes["F"]
    got = _morph_frames(capsys, meshes, tmp_path / "o", *options)
    expected = wm.ARAPMorph(V, W, F, **kwargs).batch(TIMES)
    default = wm.ARAPMorph(V, W, F).batch(TIMES)
    np.testing.assert_allclose(got, expected, atol=OBJ_ATOL, rtol=0)
    assert np.abs(got - default).max() > 1e-3  # the option made a difference the file can show


def test_anchor_moves_on_its_straight_line(meshes, tmp_path, capsys):
    V, W = meshes["V"], meshes["W"]
    got = _morph_frames(capsys, meshes, tmp_path / "o", "--anchor", "57")
    for frame, t in zip(got, TIMES):
        np.testing.assert_allclose(frame[57], (1 - t) * V[57] + t * W[57], atol=OBJ_ATOL)


class _Recording(arap_module.ARAPMorph):
    made = []

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        _Recording.made.append(self)


@pytest.mark.parametrize("system", ["reduced", "full"])
def test_system_reaches_the_morph(meshes, tmp_path, capsys, monkeypatch, system):
    # the two systems agree to round-off, so the frames cannot tell them apart: look at the morph built
    monkeypatch.setattr(arap_module, "ARAPMorph", _Recording)
    monkeypatch.setattr(arap_module, "load_kernels", lambda device=None, refine=None: 0.0)
    _Recording.made.clear()
    got = _morph_frames(capsys, meshes, tmp_path / "o", "--system", system)
    assert [m.system for m in _Recording.made] == [system]
    V, W, F = meshes["V"], meshes["W"], meshes["F"]
    np.testing.assert_allclose(got, wm.ARAPMorph(V, W, F).batch(TIMES), atol=OBJ_ATOL, rtol=0)


@pytest.mark.parametrize("files", [("src", "tgt"), ("src", "mid", "tgt")])
def test_no_robust_reaches_every_morph(meshes, tmp_path, capsys, monkeypatch, files):
    # these bars have no treated faces, so the frames cannot tell: look at the morphs built
    monkeypatch.setattr(arap_module, "ARAPMorph", _Recording)
    monkeypatch.setattr(keyframes_module, "ARAPMorph", _Recording)
    monkeypatch.setattr(arap_module, "load_kernels", lambda device=None, refine=None: 0.0)
    _Recording.made.clear()
    _morph_frames(capsys, meshes, tmp_path / "o", "--no-robust", "--no-consistent-rotations", files=files)
    assert [(m.robust, m.consistent_rotations) for m in _Recording.made] == [(False, False)] * (len(files) - 1)


@pytest.mark.parametrize("timing", ["linear", "ease"])
@pytest.mark.parametrize("method", ["arap", "linear"])
def test_key_times_and_timing_reach_the_keyframe_morph(meshes, tmp_path, capsys, method, timing):
    P = [meshes["V"], meshes["M"], meshes["W"]]
    times = [-0.5, 0.4, 1.0, 2.2, 3.0, 4.0]
    got = _morph_frames(capsys, meshes, tmp_path / "o", "--times", "0,1,3", "--timing", timing,
                        "--method", method, files=("src", "mid", "tgt"), times=times)
    expected = wm.KeyframeMorph(P, meshes["F"], times=[0, 1, 3], timing=timing, method=method).batch(times)
    np.testing.assert_allclose(got, expected, atol=OBJ_ATOL, rtol=0)
    np.testing.assert_allclose(got[2], P[1], atol=OBJ_ATOL)  # key 1 at t = 1
    np.testing.assert_allclose(got[-1], P[2], atol=OBJ_ATOL)  # held after the last key
    if method == "linear":
        u = 0.6 if timing == "linear" else 6 * 0.6**5 - 15 * 0.6**4 + 10 * 0.6**3
        np.testing.assert_allclose(got[3], (1 - u) * P[1] + u * P[2], atol=OBJ_ATOL)


def test_frames_span_the_key_times(meshes, tmp_path, capsys):
    out = tmp_path / "o"
    code, _, err = _run(capsys, "morph", meshes["src"], meshes["mid"], meshes["tgt"], "--times", "0,1,3",
                        "--frames", "4", "--method", "linear", "--out", out, "-q")
    assert code == 0, err
    got = _frames(out, 4)  # t = 0, 1, 2, 3
    np.testing.assert_allclose(got[1], meshes["M"], atol=OBJ_ATOL)
    np.testing.assert_allclose(got[2], 0.5 * (meshes["M"] + meshes["W"]), atol=OBJ_ATOL)
    np.testing.assert_allclose(got[3], meshes["W"], atol=OBJ_ATOL)


def test_ease_on_two_files_is_an_eased_pair(meshes, tmp_path, capsys):
    got = _morph_frames(capsys, meshes, tmp_path / "o", "--timing", "ease", "--method", "linear", times=[0.25])
    s = 6 * 0.25**5 - 15 * 0.25**4 + 10 * 0.25**3
    np.testing.assert_allclose(got[0], (1 - s) * meshes["V"] + s * meshes["W"], atol=OBJ_ATOL)


def test_negative_times_are_values_not_options(meshes, tmp_path, capsys):
    V, W = meshes["V"], meshes["W"]
    got = _morph_frames(capsys, meshes, tmp_path / "o", "--method", "linear", times=[-0.5, 0.0, 1.0])
    np.testing.assert_allclose(got[0], 1.5 * V - 0.5 * W, atol=OBJ_ATOL)


def _colour_pixels(path):
    im = np.asarray(Image.open(path).convert("RGB")).astype(int)
    blue = ((im[..., 2] - im[..., 0]) > 40).sum()  # linear
    orange = ((im[..., 0] - im[..., 2]) > 40).sum()  # ARAP
    return blue, orange, im.shape


@pytest.mark.parametrize("method", ["linear", "arap", "both"])
def test_render_method(meshes, tmp_path, capsys, method):
    path = tmp_path / "strip.png"
    code, _, err = _run(capsys, "render", meshes["src"], meshes["tgt"], "--out", path, "--size", 32,
                        "--t", "0,1", "--method", method, "--device", "cpu")
    assert code == 0, err
    blue, orange, _ = _colour_pixels(path)
    assert (blue > 50) == (method in ("linear", "both"))
    assert (orange > 50) == (method in ("arap", "both"))


# -- bad values -----------------------------------------------------------


@pytest.mark.parametrize(
    "args, words",
    [
        (["--anchor", "abc"], ["--anchor", "abc"]),
        (["--anchor", "-1"], ["--anchor", ">= 0"]),
        (["--anchor", "100000"], ["anchor 100000", "out of range"]),
        (["--system", "half"], ["--system", "half"]),
        (["--timing", "fast"], ["--timing", "fast"]),
        (["--times", "0,abc"], ["--times", "abc"]),
        (["--times", "0,1,2"], ["one time per pose", "2 poses, 3 times"]),
        (["--times", "1,0"], ["increase strictly"]),
        (["--method", "linear", "--anchor", "3"], ["--anchor", "ARAP", "--method linear"]),
        (["--method", "linear", "--area-weighted", "--system", "full"], ["--area-weighted, --system", "ARAP"]),
        (["--method", "linear", "--no-consistent-rotations"], ["--no-consistent-rotations"]),
        (["--method", "linear", "--no-robust"], ["--no-robust", "ARAP"]),
        (["--t", "0.5", "--frames", "3"], ["--frames", "not allowed with", "--t"]),
        (["--fps", "30"], ["--fps", "animation file"]),
        (["--fps", "0"], ["--fps", "> 0"]),
        (["--frames", "-3"], ["--frames", ">= 1", "-3"]),
        (["--format", "npz"], ["--format npz", ".npz"]),
        (["--format", "usd"], ["--format usd", ".usd"]),
    ],
)
def test_bad_morph_options(meshes, tmp_path, capsys, args, words):
    out = tmp_path / "never"
    code, _, err = _run(capsys, "morph", meshes["src"], meshes["tgt"], "--out", out, "--device", "cpu", *args)
    _assert_error(code, err, *words)
    assert not out.exists()


def test_animation_suffix_and_frame_format_disagree(meshes, tmp_path, capsys):
    out = tmp_path / "anim.glb"
    code, _, err = _run(capsys, "morph", meshes["src"], meshes["tgt"], "--out", out, "--format", "obj")
    _assert_error(code, err, "anim.glb", "glb animation file", "--format is obj", "directory")
    assert not out.exists()


@pytest.mark.parametrize(
    "args, words",
    [
        (["--method", "spline"], ["--method", "spline"]),
        (["--method", "linear", "--anchor", "2"], ["--anchor", "ARAP"]),
        (["--size", "100000"], ["--size", "<= 2048"]),
        (["--size", "2048", "--frames", "200"], ["200 times x 2 methods at --size 2048", "million pixels"]),
        (["--t", "0.5", "--frames", "3"], ["not allowed with"]),
    ],
)
def test_bad_render_options(meshes, tmp_path, capsys, args, words):
    out = tmp_path / "x.gif"
    code, _, err = _run(capsys, "render", meshes["src"], meshes["tgt"], "--out", out, *args)
    _assert_error(code, err, *words)
    assert not out.exists()


def test_render_size_budget_counts_the_methods(meshes, tmp_path, capsys, monkeypatch):
    # what is too much for two methods side by side fits for one: the check is up front, so stop the
    # work right after it with a bad --up
    args = ["render", meshes["src"], meshes["tgt"], "--out", tmp_path / "x.gif", "--size", "2048",
            "--frames", "12"]
    code, _, err = _run(capsys, *args)
    _assert_error(code, err, "million pixels")
    code, _, err = _run(capsys, *args, "--method", "arap", "--up", "w")
    _assert_error(code, err, "up")


@pytest.mark.parametrize(
    "args, words",
    [
        (["--t", "2"], ["--t", "[0, 1]"]),
        (["--t", "-0.5"], ["--t", "[0, 1]"]),
        (["--anchor", "100000"], ["anchor 100000"]),
        (["--system", "x"], ["--system"]),
    ],
)
def test_bad_info_options(meshes, capsys, args, words):
    code, out, err = _run(capsys, "info", meshes["src"], meshes["tgt"], *args)
    _assert_error(code, err, *words)


def test_info_takes_arap_options(meshes, capsys):
    rows = {}
    for options in ([], ["--no-consistent-rotations"]):
        code, out, err = _run(capsys, "info", meshes["src"], meshes["tgt"], "--device", "cpu", *options)
        assert code == 0, err
        rows[bool(options)] = next(ln.split() for ln in out.splitlines() if ln.strip().startswith("arap"))
    # the short arc of a 240 degree twist folds the middle: much larger edge errors
    assert float(rows[True][3]) > 3 * float(rows[False][3])


def test_info_names_a_directory(meshes, capsys):
    code, _, err = _run(capsys, "info", meshes["dir"], meshes["tgt"])
    _assert_error(code, err, str(meshes["dir"]), "is a directory")


def test_help_lists_every_option(capsys):
    expected = {
        "morph": ["--anchor", "--area-weighted", "--no-consistent-rotations", "--system", "--times", "--timing",
                  "--fps", "--format", ".glb", ".usd", ".npz"],
        "render": ["--method", "--anchor", "--times", "--timing", "--size", "2048"],
        "info": ["--anchor", "--area-weighted", "--no-consistent-rotations", "--system", "[0, 1]"],
    }
    for cmd, options in expected.items():
        code, out, _ = _run(capsys, cmd, "--help")
        assert code == 0
        for option in options:
            assert option in out, (cmd, option)


def test_force_removes_temporary_files_a_killed_run_left(meshes, tmp_path, capsys):
    out = tmp_path / "frames"
    out.mkdir()
    leftover = out / ".frame_0002.obj.k3j_x9ab.tmp"
    leftover.write_text("half a frame")
    (out / "notes.txt").write_text("mine")
    code, _, err = _run(capsys, "morph", meshes["src"], meshes["tgt"], "--out", out, "--frames", 2,
                        "--method", "linear")
    _assert_error(code, err, "not empty", "--force")
    code, _, err = _run(capsys, "morph", meshes["src"], meshes["tgt"], "--out", out, "--frames", 2,
                        "--method", "linear", "--force")
    assert code == 0, err
    assert sorted(os.listdir(out)) == ["frame_0000.obj", "frame_0001.obj", "notes.txt"]


def test_compiling_is_announced_and_not_counted(meshes, tmp_path, capsys, monkeypatch):
    real = arap_module.load_kernels
    monkeypatch.setattr(build, "COMPILE_NOTE_AFTER_S", 0.2)
    pause = 0.6

    def slow_first_load(device=None, refine=None):  # what a cold kernel cache looks like from the command
        import time

        time.sleep(pause)
        return pause + real(device, refine)

    monkeypatch.setattr(arap_module, "load_kernels", slow_first_load)
    code, out, err = _run(capsys, "morph", meshes["src"], meshes["tgt"], "--out", tmp_path / "o", "--frames", 2,
                          "--device", "cpu")
    assert code == 0, err
    assert "compiling kernels, once" in err and runtime.kernel_cache_dir() in err
    summary = out.strip().splitlines()[-1]
    assert "compiling kernels, once" in summary
    setup = float(summary.split("setup ")[1].split(" s")[0])
    assert setup < pause  # the set-up time leaves the compile out

    monkeypatch.setattr(arap_module, "load_kernels", real)
    code, out, err = _run(capsys, "morph", meshes["src"], meshes["tgt"], "--out", tmp_path / "p", "--frames", 2,
                          "--device", "cpu")
    assert code == 0 and err == "" and "compiling kernels" not in out
