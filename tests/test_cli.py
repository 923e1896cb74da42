"""The warpmorph command end to end, in temporary directories, on a small bent bar."""

import os
import subprocess
import sys

import numpy as np
import pytest
import trimesh
from PIL import Image

from warpmorph import shapes
from warpmorph.cli import demo
from warpmorph.cli import main as cli
from warpmorph.io import frames as export

BACKGROUND = (250, 250, 250)


def _write_obj(path, v, f):
    # written with trimesh directly, not with warpmorph's own exporter
    trimesh.Trimesh(v, f, process=False).export(path)
    return str(path)


def _load(path):
    mesh = trimesh.load(path, process=False, force="mesh", maintain_order=True)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    d = tmp_path_factory.mktemp("meshes")
    v, f = shapes.bar(6, 2, 2)
    bent = shapes.bend(v, 1.5)
    twisted = shapes.twist(v, 1.0)
    return {
        "src": _write_obj(d / "src.obj", v, f),
        "tgt": _write_obj(d / "tgt.obj", bent, f),
        "mid": _write_obj(d / "mid.obj", twisted, f),
        "V": v, "W": bent, "T": twisted, "F": f,
        "other": _write_obj(d / "other.obj", *shapes.bar(5, 2, 2)),
        "garbage": str(_text(d / "garbage.obj", "this is not a mesh\n")),
        "dir": d,
    }


def _text(path, content):
    path.write_text(content)
    return path


def _run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _assert_error(code, err, *words):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("warpmorph: error: ")
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0]


def _frames(out_dir):
    return sorted(n for n in os.listdir(out_dir))


# -- morph ----------------------------------------------------------------


@pytest.mark.parametrize("fmt,atol", [("obj", 1e-7), ("ply", 1e-5), ("glb", 1e-5)])
def test_morph_writes_every_frame(pair, tmp_path, capsys, fmt, atol):
    out = tmp_path / "frames"
    code, stdout, err = _run(capsys, "morph", pair["src"], pair["tgt"], "--frames", 5, "--out", out,
                             "--format", fmt, "--device", "cpu")
    assert code == 0, err
    assert err == ""  # not a terminal: no progress bar
    assert "wrote 5 frames" in stdout
    assert _frames(out) == [f"frame_{i:04d}.{fmt}" for i in range(5)]
    for name in _frames(out):
        v, f = _load(out / name)
        assert v.shape == pair["V"].shape
        assert np.array_equal(f, pair["F"])
    assert np.allclose(_load(out / f"frame_0000.{fmt}")[0], pair["V"], atol=atol)
    assert np.allclose(_load(out / f"frame_0004.{fmt}")[0], pair["W"], atol=atol)


def test_morph_linear_midpoint_and_explicit_times(pair, tmp_path, capsys):
    out = tmp_path / "lin"
    code, _, err = _run(capsys, "morph", pair["src"], pair["tgt"], "--method", "linear",
                        "--t", "0.25,0.5", "--out", out, "-q")
    assert code == 0, err
    assert _frames(out) == ["frame_0000.obj", "frame_0001.obj"]
    V, W = pair["V"], pair["W"]
    assert np.allclose(_load(out / "frame_0000.obj")[0], 0.75 * V + 0.25 * W, atol=1e-7)
    assert np.allclose(_load(out / "frame_0001.obj")[0], 0.5 * (V + W), atol=1e-7)


def test_arap_frames_keep_edges_better_than_linear(pair, tmp_path, capsys):
    from warpmorph.quality import edge_length_error

    errs = {}
    for method in ("linear", "arap"):
        out = tmp_path / method
        assert _run(capsys, "morph", pair["src"], pair["tgt"], "--method", method, "--t", "0.5",
                    "--out", out, "--device", "cpu")[0] == 0
        frame = _load(out / "frame_0000.obj")[0]
        errs[method] = edge_length_error(frame, pair["V"], pair["W"], pair["F"], 0.5).mean()
    # a near-isometric bend: ARAP keeps lengths, the straight-line blend shortens the bar's inside
    assert errs["arap"] < 0.01 < errs["linear"]


def test_one_frame_is_the_source(pair, tmp_path, capsys):
    out = tmp_path / "one"
    assert _run(capsys, "morph", pair["src"], pair["tgt"], "--frames", 1, "--out", out)[0] == 0
    assert _frames(out) == ["frame_0000.obj"]
    assert np.allclose(_load(out / "frame_0000.obj")[0], pair["V"], atol=1e-7)


def test_morph_refuses_a_non_empty_directory_unless_forced(pair, tmp_path, capsys):
    out = tmp_path / "busy"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    (out / "frame_0009.obj").write_text("stale")
    code, _, err = _run(capsys, "morph", pair["src"], pair["tgt"], "--frames", 2, "--out", out)
    _assert_error(code, err, "not empty", "--force")
    assert _frames(out) == ["frame_0009.obj", "keep.txt"]
    code, _, err = _run(capsys, "morph", pair["src"], pair["tgt"], "--frames", 2, "--out", out, "--force")
    assert code == 0, err
    assert _frames(out) == ["frame_0000.obj", "frame_0001.obj", "keep.txt"]


def test_progress_bar_on_a_terminal_only(pair, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    code, _, err = _run(capsys, "morph", pair["src"], pair["tgt"], "--frames", 3, "--out", tmp_path / "a")
    assert code == 0 and "frame" in err
    code, out, err = _run(capsys, "morph", pair["src"], pair["tgt"], "--frames", 3, "--out", tmp_path / "b", "-q")
    assert code == 0 and err == "" and out == ""


def test_three_files_go_through_the_middle_key(pair, tmp_path, capsys):
    V, T, W = pair["V"], pair["T"], pair["W"]
    out = tmp_path / "lin3"
    code, _, err = _run(capsys, "morph", pair["src"], pair["mid"], pair["tgt"], "--method", "linear",
                        "--t", "0,0.25,0.5,1", "--out", out)
    assert code == 0, err
    expected = [V, 0.5 * (V + T), T, W]
    for k, e in enumerate(expected):
        assert np.allclose(_load(out / f"frame_{k:04d}.obj")[0], e, atol=1e-7)

    out = tmp_path / "arap3"
    code, _, err = _run(capsys, "morph", pair["src"], pair["mid"], pair["tgt"], "--frames", 3,
                        "--out", out, "--device", "cpu")
    assert code == 0, err
    for k, e in enumerate([V, T, W]):
        assert np.allclose(_load(out / f"frame_{k:04d}.obj")[0], e, atol=1e-6)


def _fail_on_third_write(monkeypatch, exc):
    real = export._write_all
    calls = []

    def writer(fh, data):
        calls.append(1)
        if len(calls) == 3:
            fh.write(data[: len(data) // 3])
            fh.flush()
            raise exc
        real(fh, data)

    monkeypatch.setattr(export, "_write_all", writer)


@pytest.mark.parametrize("exc,status", [(OSError(28, "No space left on device"), 2), (KeyboardInterrupt(), 130)])
def test_interrupted_morph_leaves_no_partial_frame(pair, tmp_path, capsys, monkeypatch, exc, status):
    out = tmp_path / "cut"
    _fail_on_third_write(monkeypatch, exc)
    code, _, err = _run(capsys, "morph", pair["src"], pair["tgt"], "--frames", 6, "--out", out)
    assert code == status
    assert err.strip().splitlines()[-1].startswith("warpmorph:")
    assert "Traceback" not in err
    assert _frames(out) == ["frame_0000.obj", "frame_0001.obj"]  # complete ones only, no temp file
    for name in _frames(out):
        assert _load(out / name)[0].shape == pair["V"].shape


# -- errors ---------------------------------------------------------------


@pytest.mark.parametrize(
    "args,words",
    [
        (["{src}", "{dir}/missing.obj"], ["missing.obj", "no such file"]),
        (["{src}", "{garbage}"], ["garbage.obj"]),
        (["{src}", "{other}"], ["vertices", "do not conform"]),
        (["{src}"], ["at least two"]),
        (["{src}", "{tgt}", "--frames", "0"], ["--frames", ">= 1"]),
        (["{src}", "{tgt}", "--frames", "many"], ["--frames", "many"]),
        (["{src}", "{tgt}", "--t", "0.1,abc"], ["--t", "abc"]),
        (["{src}", "{tgt}", "--t", "0.5,inf"], ["--t", "finite"]),
        (["{src}", "{tgt}", "--t", ""], ["--t"]),
        (["{src}", "{tgt}", "--format", "stl"], ["--format", "stl"]),
        (["{src}", "{tgt}", "--device", "tpu:7"], ["device", "tpu:7"]),
    ],
)
def test_morph_errors_are_one_line(pair, tmp_path, capsys, args, words):
    argv = [a.format(**pair) for a in args]
    code, _, err = _run(capsys, "morph", *argv, "--out", tmp_path / "never")
    _assert_error(code, err, *words)
    assert not (tmp_path / "never").exists()


def test_errors_as_a_subprocess(pair, tmp_path):
    # run away from the source tree, so "-m warpmorph" is the installed package
    env = dict(os.environ)
    missing = str(tmp_path / "missing.obj")
    run = subprocess.run([sys.executable, "-m", "warpmorph", "morph", pair["src"], missing, "--out",
                          str(tmp_path / "o")], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    assert run.returncode == 2
    assert run.stderr.strip() == f"warpmorph: error: {missing}: no such file"
    assert run.stdout == ""

    run = subprocess.run([sys.executable, "-m", "warpmorph", "info", pair["src"], pair["other"], "--debug"],
                         capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    assert run.returncode == 2
    assert "Traceback" in run.stderr and "MeshError" in run.stderr
    assert run.stderr.strip().splitlines()[-1].startswith("warpmorph: error: ")


def test_help_and_version(capsys):
    import warpmorph

    code, out, _ = _run(capsys, "--version")
    assert code == 0 and out.strip() == f"warpmorph {warpmorph.__version__}"
    code, out, _ = _run(capsys, "--help")
    assert code == 0
    for cmd in ("morph", "render", "demo", "info"):
        assert cmd in out
    for cmd, options in {
        "morph": ["--frames", "--out", "--method", "--format", "--device", "--t", "--force", "--quiet", "--debug"],
        "render": ["--out", "--frames", "--t", "--size", "--fps", "--up"],
        "demo": ["--out", "--force"],
        "info": ["--t", "--device"],
    }.items():
        code, out, _ = _run(capsys, cmd, "--help")
        assert code == 0
        for opt in options:
            assert opt in out, (cmd, opt)
    code, _, err = _run(capsys)
    _assert_error(code, err)
    code, _, err = _run(capsys, "explode")
    _assert_error(code, err, "explode")


# -- render ---------------------------------------------------------------


def _gif_frames(path):
    im = Image.open(path)
    frames = []
    for k in range(im.n_frames):
        im.seek(k)
        frames.append(np.asarray(im.convert("RGB")).astype(int))
    return frames


def test_render_gif(pair, tmp_path, capsys):
    path = tmp_path / "pics" / "morph.gif"
    path.parent.mkdir()  # the command makes no folders for a file (issue 19), as the library
    code, out, err = _run(capsys, "render", pair["src"], pair["tgt"], "--out", path, "--frames", 4,
                          "--size", 64, "--device", "cpu")
    assert code == 0, err
    assert str(path) in out
    frames = _gif_frames(path)
    assert len(frames) == 4
    assert not np.array_equal(frames[0], frames[-1])  # it moves
    w = frames[0].shape[1]
    for fr in frames:
        # one camera fitted to all frames: nothing touches the left or right border
        assert (np.abs(fr[:, :2] - BACKGROUND).max(axis=2) <= 2).all()
        assert (np.abs(fr[:, -2:] - BACKGROUND).max(axis=2) <= 2).all()
        # linear (blue) on the left half, ARAP (orange) on the right half
        left, right = fr[:, : w // 2], fr[:, w // 2:]
        assert ((left[..., 2] - left[..., 0]) > 40).sum() > 50
        assert ((right[..., 0] - right[..., 2]) > 40).sum() > 50


def test_render_png_strip(pair, tmp_path, capsys):
    path = tmp_path / "strip.png"
    code, _, err = _run(capsys, "render", pair["src"], pair["tgt"], "--out", path, "--size", 48)
    assert code == 0, err
    im = np.asarray(Image.open(path).convert("RGB")).astype(int)
    h = im.shape[0]
    top, bottom = im[: h // 2], im[h // 2:]
    assert ((top[..., 2] - top[..., 0]) > 40).sum() > 50  # linear row
    assert ((bottom[..., 0] - bottom[..., 2]) > 40).sum() > 50  # ARAP row
    assert not ((top[..., 0] - top[..., 2]) > 40).any()


def test_render_errors(pair, tmp_path, capsys):
    code, _, err = _run(capsys, "render", pair["src"], pair["tgt"], "--out", tmp_path / "x.jpg")
    _assert_error(code, err, ".gif or .png")
    code, _, err = _run(capsys, "render", pair["src"], pair["other"], "--out", tmp_path / "x.gif")
    _assert_error(code, err, "do not conform")
    code, _, err = _run(capsys, "render", pair["src"], pair["tgt"], "--out", tmp_path / "x.gif", "--up", "w")
    _assert_error(code, err, "up")
    assert os.listdir(tmp_path) == []


# -- info -----------------------------------------------------------------


def test_info(pair, capsys):
    code, out, err = _run(capsys, "info", pair["src"], pair["tgt"], "--device", "cpu")
    assert code == 0, err
    assert f"vertices:    {pair['V'].shape[0]}" in out
    assert f"faces:       {pair['F'].shape[0]}" in out
    assert "components:  1" in out
    assert "degenerate faces (source): none" in out
    assert "inverted faces (det < 0 from source to target): 0" in out
    assert "folded faces (folded over between source and target): 0" in out  # a smooth bend folds nothing
    assert "robust faces (" in out
    # a 1.5 rad bend: the end faces turn by about 1.5 rad
    line = next(ln for ln in out.splitlines() if ln.startswith("largest per-face rotation"))
    assert 1.4 < float(line.split("(")[1].split()[0]) < 1.6
    rows = {ln.split()[0]: ln.split() for ln in out.splitlines() if ln.strip().startswith(("linear", "arap"))}
    assert set(rows) == {"linear", "arap"}
    lin_mean, arap_mean = float(rows["linear"][1]), float(rows["arap"][1])  # percent
    assert arap_mean < 1.0 < lin_mean
    # the bar is closed: volumes listed, source box is 10 x 1 x 1
    assert "volume: source 10," in out


def test_info_reports_degenerate_faces_instead_of_failing(pair, tmp_path, capsys):
    F = pair["F"]
    W = pair["W"].copy()
    a, b, c = F[0]
    W[c] = 0.5 * (W[a] + W[b])  # face 0 collinear in the target
    path = _write_obj(tmp_path / "flat.obj", W, F)
    area = np.linalg.norm(np.cross(W[F[:, 1]] - W[F[:, 0]], W[F[:, 2]] - W[F[:, 0]]), axis=1)
    expected = np.flatnonzero(area < 1e-9)
    assert 0 in expected
    code, out, err = _run(capsys, "info", pair["src"], path, "--device", "cpu")
    assert code == 0, err
    assert "degenerate faces (source): none" in out
    assert f"degenerate faces (target): {expected.size}, first: 0" in out
    assert "arap: skipped" in out
    assert any(ln.strip().startswith("linear") for ln in out.splitlines())
    # morph refuses the same pair with one clear line
    code, _, err = _run(capsys, "morph", pair["src"], path, "--out", tmp_path / "o")
    _assert_error(code, err, "collinear")


def test_info_errors(pair, capsys):
    code, _, err = _run(capsys, "info", pair["src"], pair["other"])
    _assert_error(code, err, "do not conform")
    code, _, err = _run(capsys, "info", pair["src"], pair["tgt"], "--t", "nan")
    _assert_error(code, err, "--t")


# -- demo -----------------------------------------------------------------


def test_demo(tmp_path, capsys):
    out = tmp_path / "demo"
    code, stdout, err = _run(capsys, "demo", "--out", out, "--device", "cpu")
    assert code == 0, err
    frames = sorted(os.listdir(out / "frames"))
    assert frames == [f"frame_{i:04d}.obj" for i in range(demo.DEMO_FILE_FRAMES)]
    v, f = _load(out / "frames" / frames[0])
    assert v.shape == (8431, 3) and f.shape == (16843, 3)
    assert len(_gif_frames(out / demo.DEMO_GIF_NAME)) == demo.DEMO_GIF_FRAMES
    assert str(out / demo.DEMO_GIF_NAME) in stdout and "ms" in stdout

    # again over its own output: fine, and old frames do not linger
    code, _, err = _run(capsys, "demo", "--out", out, "--frames", 2, "--gif-frames", 2, "-q")
    assert code == 0, err
    assert sorted(os.listdir(out / "frames")) == ["frame_0000.obj", "frame_0001.obj"]

    # a directory with other files is refused before any work
    (out / "thesis.tex").write_text("precious")
    code, _, err = _run(capsys, "demo", "--out", out)
    _assert_error(code, err, "--force")
    assert (out / "thesis.tex").read_text() == "precious"


def test_info_caps_the_holes_of_an_open_mesh(tmp_path, capsys):
    v, full = shapes.icosphere(2)
    closed_volume = np.einsum("ij,ij->i", v[full[:, 0]], np.cross(v[full[:, 1]], v[full[:, 2]])).sum() / 6
    f = full[1:]  # one hole, a planar triangle: the capped volume is the closed icosphere's
    a = _write_obj(tmp_path / "a.obj", v, f)
    b = _write_obj(tmp_path / "b.obj", 2.0 * v, f)
    code, out, err = _run(capsys, "info", a, b, "--device", "cpu")
    assert code == 0, err
    assert "closed:      no, 1 hole (3 boundary edges)" in out
    assert f"volume: source {closed_volume:.6g}, target {8 * closed_volume:.6g}" in out
    # a uniform scale: linear keeps edges on their blended lengths
    row = next(ln.split() for ln in out.splitlines() if ln.strip().startswith("linear"))
    assert float(row[5]) < 1e-9 and row[6] == "%"  # max edge error, percent


def test_info_keeps_sentences_out_of_the_table(pair, tmp_path, capsys):
    # two vertices on one spot in both meshes: an edge of zero length, no edge error for it
    F = pair["F"]
    a, b, _ = F[0]
    V, W = pair["V"].copy(), pair["W"].copy()
    V[b], W[b] = V[a], W[a]
    src, tgt = _write_obj(tmp_path / "a.obj", V, F), _write_obj(tmp_path / "b.obj", W, F)
    code, out, err = _run(capsys, "info", src, tgt, "--device", "cpu")
    assert code == 0, err
    row = next(ln for ln in out.splitlines() if ln.strip().startswith("linear"))
    assert row.split()[1:4] == ["n/a", "n/a", "n/a"]
    assert any(ln.strip().startswith("n/a: linear: ") and "rest length" in ln for ln in out.splitlines())
