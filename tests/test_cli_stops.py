"""How the command ends when it is stopped: SIGINT, SIGTERM and SIGHUP (also
while Warp and trimesh are still loading) and a closed stdout.

Real signals to a child process. Each is sent by the child to itself at a
chosen point (inside a frame write, inside an import), so the tests do not
depend on timing.
"""

import os
import signal
import subprocess
import sys

import pytest
import trimesh

import warpmorph as wm

# argv: HOOK SIGNAL warpmorph-args...; HOOK is "write:K" (the K-th low-level
from warpmorph import shapes
from warpmorph.cli import main as cli
from warpmorph.cli import stops

# frame write) or "import:NAME" (when module NAME is looked up).
CHILD = r"""
import os, signal, sys

hook, signum, argv = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
# as started from a terminal: a suite run in the background (pytest &) hands its children SIGINT ignored,
# and the command rightly keeps an ignored signal ignored
signal.signal(signal.SIGINT, signal.default_int_handler)
kind, what = hook.split(":")
fired = []

def fire():
    fired.append(True)
    os.kill(os.getpid(), signum)  # the Python handler runs at the next bytecode, right here

if kind == "import":
    class Kick:
        def find_spec(self, name, path=None, target=None):
            if name == what and not fired:
                fire()
            return None
    sys.meta_path.insert(0, Kick())

from warpmorph.cli import main as cli

if kind == "write":
    from warpmorph.io import frames as export
    real = export._write_all
    calls = []
    def writer(fh, data):
        calls.append(1)
        if len(calls) == int(what):
            fh.write(data[: len(data) // 2])
            fh.flush()
            fire()
        real(fh, data)
    export._write_all = writer

code = cli.main(argv)
assert fired, "the hook never fired"
sys.exit(code)
"""


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    d = tmp_path_factory.mktemp("stop-meshes")
    v, f = shapes.bar(6, 2, 2)
    paths = []
    for name, pts in (("src.obj", v), ("tgt.obj", shapes.bend(v, 1.5))):
        trimesh.Trimesh(pts, f, process=False).export(d / name)
        paths.append(str(d / name))
    return paths


def _child(hook, signum, *argv, cwd):
    return subprocess.run([sys.executable, "-c", CHILD, hook, str(int(signum)), *map(str, argv)],
                          capture_output=True, text=True, cwd=cwd, timeout=180)


@pytest.mark.parametrize("name", ["SIGTERM", pytest.param("SIGHUP", marks=pytest.mark.slow),
                                  pytest.param("SIGINT", marks=pytest.mark.slow)])
def test_signal_during_a_frame_write_cleans_up(pair, tmp_path, name):
    signum = getattr(signal, name)
    out = tmp_path / "frames"
    run = _child("write:3", signum, "morph", *pair, "--frames", 6, "--out", out, "--method", "linear",
                 cwd=tmp_path)
    assert run.returncode == 128 + signum, run.stderr
    expected = "warpmorph: interrupted" if name == "SIGINT" else f"warpmorph: stopped by {name}"
    assert run.stderr == expected + "\n"
    assert sorted(os.listdir(out)) == ["frame_0000.obj", "frame_0001.obj"]  # whole frames, no temporary file


@pytest.mark.parametrize("module", ["trimesh.path", "warp"])
def test_ctrl_c_while_the_libraries_load(pair, tmp_path, module):
    # trimesh's optional imports catch BaseException: the interrupt must not be lost;
    # Warp's import must not print a traceback
    out = tmp_path / "frames"
    run = _child(f"import:{module}", signal.SIGINT, "morph", *pair, "--frames", 3, "--out", out, cwd=tmp_path)
    assert run.returncode == 130, run.stderr
    assert run.stderr == "warpmorph: interrupted\n"
    assert run.stdout == ""
    assert not out.exists()


class _ClosedPipe:
    """A stdout whose reader has gone, as print sees it."""

    def write(self, text):
        raise BrokenPipeError(32, "Broken pipe")

    def flush(self):
        raise BrokenPipeError(32, "Broken pipe")


def test_a_closed_stdout_ends_silently_in_process(pair, capsys, monkeypatch):
    monkeypatch.setattr(sys, "stdout", _ClosedPipe())
    code = cli.main(["info", *pair, "--device", "cpu"])
    assert code == 128 + signal.SIGPIPE
    assert capsys.readouterr().err == ""


@pytest.mark.slow
def test_a_closed_stdout_ends_silently(pair, tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "warpmorph", "info", *pair, "--device", "cpu"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path)
    proc.stdout.close()  # the reader is gone before the first line
    _, err = proc.communicate(timeout=180)
    assert err == b""
    assert proc.returncode == 128 + signal.SIGPIPE


@pytest.mark.slow
def test_piped_into_head(pair, tmp_path):
    command = f"{sys.executable} -m warpmorph info {pair[0]} {pair[1]} | head -3"
    run = subprocess.run(["sh", "-c", command], capture_output=True, text=True, cwd=tmp_path, timeout=180)
    assert run.stderr == ""
    assert len(run.stdout.splitlines()) == 3


def test_an_ignored_signal_stays_ignored():
    # nohup and background jobs ignore SIGHUP / SIGINT: the command must not undo that
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with stops.StopSignals():
            assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, previous)


def test_handlers_are_restored_after_a_run(pair, tmp_path, capsys):
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    assert cli.main(["morph", *pair, "--frames", 1, "--out", str(tmp_path / "o"), "--method", "linear"]) == 0
    assert {s: signal.getsignal(s) for s in before} == before


@pytest.mark.slow
def test_first_run_on_a_cold_kernel_cache(pair, tmp_path):
    env = dict(os.environ, WARPMORPH_KERNEL_CACHE=str(tmp_path / "empty-cache"))
    run = subprocess.run([sys.executable, "-m", "warpmorph", "morph", *pair, "--frames", "3", "--out",
                          str(tmp_path / "o"), "--device", "cpu"], capture_output=True, text=True, env=env,
                         cwd=tmp_path, timeout=600)
    assert run.returncode == 0, run.stderr
    assert "warpmorph: compiling kernels, once" in run.stderr
    summary = run.stdout.strip().splitlines()[-1]
    compiled = float(summary.split("not counted: ")[1].split(" s")[0])
    setup = float(summary.split("setup ")[1].split(" s")[0])
    assert compiled > 1.0 and setup < 0.5 * compiled


def test_the_command_starts_before_the_heavy_libraries():
    # the stop handlers go in before Warp, trimesh and numpy load: none may come with the command's own import
    probe = ("import sys, warpmorph.cli.main, warpmorph as wm; "
             "heavy = [m for m in ('warp', 'trimesh', 'numpy', 'scipy') if m in sys.modules]; "
             "assert not heavy, heavy; assert wm.MeshError is wm.errors.MeshError; print('ok')")
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert run.stdout.strip() == "ok", run.stderr


def test_package_attributes_load_on_first_use():
    assert wm.arap.ARAPMorph is wm.ARAPMorph and wm.keyframes.KeyframeMorph is wm.KeyframeMorph
    with pytest.raises(AttributeError, match="no attribute 'Nothing'"):
        wm.Nothing
