"""Bad inputs and faults, as one table.

Each row of ``CASES`` is an input (an ``action``: a function of a
:class:`Context`, which gives a temporary directory, ``monkeypatch`` and a
way to run the command line) and what must come of it:

- ``raises(ErrorType, *fragments, absent=(...))``: that error, its message
  matching every regex in ``fragments`` and none in ``absent``;
- ``returns(check)``: a result, which ``check(result)`` asserts on;
- ``exits(code, *fragments, absent=(...))``: the command line's exit status
  and one line on stderr (use with ``ctx.cli(...)``).

``{tmp}`` in a fragment stands for the temporary directory (regex-escaped).
To hold a new behaviour in place, add a row with ``case(id, action, expect)``.
Every mesh here is tiny (a tetrahedron, an octahedron): the whole table runs
in a few seconds.
"""

import copy
import dataclasses
import errno
import inspect
import os
import pickle
import re

import numpy as np
import pytest
import trimesh

import warpmorph as wm
from warpmorph.cli import main as cli
from warpmorph.io import frames as export
from warpmorph.mesh_checks import MAX_ABS_TIME
from warpmorph.reference import ReferenceARAP, RobustReferenceARAP

# -- meshes ----------------------------------------------------------------------------

#: A unit tetrahedron, faces outward.
TETRA = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
TETRA_FACES = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def _rotation_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _target(points):
    """Stretched, turned by 2.5 rad about z and moved: far from a rigid motion."""
    return (points * np.array([1.3, 0.8, 1.1])) @ _rotation_z(2.5).T + np.array([0.5, -1.0, 2.0])


#: An octahedron and its target, for the t rows (every vertex free but the anchor).
OCTA = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]])
OCTA_FACES = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
OCTA_TARGET = _target(OCTA)


def pair(**changes):
    """The tetrahedron pair (source, target, faces) with entries changed:
    ``pair(source={2: [nan, 0, 0]})`` sets source vertex 2; ``faces=`` replaces the faces."""
    src, tgt, faces = TETRA.copy(), _target(TETRA), TETRA_FACES.copy()
    for vertex, value in changes.get("source", {}).items():
        src[vertex] = value
    for vertex, value in changes.get("target", {}).items():
        tgt[vertex] = value
    return src, tgt, changes.get("faces", faces)


def keys(bad_key=None, value=None):
    """Three conforming poses of the tetrahedron; pose ``bad_key`` given ``value``
    (a function of the pose returning the new pose)."""
    poses = [TETRA.copy(), _target(TETRA), _target(_target(TETRA))]
    if bad_key is not None:
        poses[bad_key] = value(poses[bad_key])
    return poses


def collapse(vertex, onto):
    """A pose change that puts ``vertex`` halfway between the vertices ``onto``:
    every face holding all three becomes collinear."""
    def change(pose):
        pose = pose.copy()
        pose[vertex] = 0.5 * (pose[onto[0]] + pose[onto[1]])
        return pose
    return change


def arap(*args, **kwargs):
    return wm.ARAPMorph(*args, device="cpu", **kwargs)


_MORPHS = {}


def morph(kind):
    """One morph of each kind on the octahedron, made once for the t rows."""
    if kind not in _MORPHS:
        make = {"linear": wm.LinearMorph, "arap": arap, "reference": ReferenceARAP,
                "robust-reference": lambda s, t, f: RobustReferenceARAP(s, t, f, treated=[0, 3]),
                "keyframes": lambda s, t, f: wm.KeyframeMorph([s, t, _target(t)], f, device="cpu"),
                "keyframes-linear": lambda s, t, f: wm.KeyframeMorph([s, t, _target(t)], f, method="linear")}[kind]
        _MORPHS[kind] = make(OCTA, OCTA_TARGET, OCTA_FACES)
    return _MORPHS[kind]


# -- files -------------------------------------------------------------------------------


def text_file(ctx, name, content):
    path = ctx.tmp / name
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    return str(path)


def mesh_file(ctx, name, vertices, faces, **options):
    """A mesh file written by trimesh (not by warpmorph)."""
    path = ctx.tmp / name
    trimesh.Trimesh(vertices, faces, process=False).export(str(path), **options)
    return str(path)


_OBJ_TETRA = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"


def truncated_stl(ctx, keep):
    path = mesh_file(ctx, "whole.stl", TETRA, TETRA_FACES)
    with open(path, "rb") as fh:
        data = fh.read()
    return text_file(ctx, "cut.stl", data[:keep])


def stl_pair_with_a_corner_moved(ctx):
    """Two STL soups of the tetrahedron; in the target one corner of triangle 3
    moves off the vertex it shares with the other triangles."""
    a = mesh_file(ctx, "a.stl", TETRA, TETRA_FACES)
    soup = _target(TETRA)[TETRA_FACES].reshape(-1, 3)
    soup[9] += 0.25  # triangle 3 corner 0: vertex 1, also corner 2 of triangle 0
    b = mesh_file(ctx, "b.stl", soup, np.arange(12).reshape(-1, 3))
    return wm.load_pair(a, b)


def _disk_full(fh, data):
    """In place of export._write_all: the write fails as on a full disk."""
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def write_on_a_full_disk(ctx):
    ctx.monkeypatch.setattr(export, "_write_all", _disk_full)
    export.write_mesh(ctx.tmp / "frame_0003.obj", TETRA, TETRA_FACES)


def full_disk_error_names_the_file(ctx):
    try:
        write_on_a_full_disk(ctx)
    except OSError as exc:
        return exc
    raise AssertionError("no error on a full disk")


def write_on_a_full_disk_cli(ctx):
    a = mesh_file(ctx, "a.obj", TETRA, TETRA_FACES)
    b = mesh_file(ctx, "b.obj", _target(TETRA), TETRA_FACES)
    ctx.monkeypatch.setattr(export, "_write_all", _disk_full)
    return ctx.cli("morph", a, b, "--out", ctx.tmp / "out", "--frames", 2, "-q")


def morph_stl_pair_with_the_cli(ctx):
    a = mesh_file(ctx, "a.stl", TETRA, TETRA_FACES)
    b = mesh_file(ctx, "b.stl", _target(TETRA), TETRA_FACES)
    code, err = ctx.cli("morph", a, b, "--out", ctx.tmp / "out", "--frames", 3, "-q")
    assert code == 0, err
    return [trimesh.load(ctx.tmp / "out" / f"frame_000{k}.obj", process=False) for k in range(3)]


def frames_on_the_merged_tetrahedron(frames):
    # 4 vertices, 4 faces (not a soup of 12 corners); the last frame is the target to OBJ precision
    assert [(len(m.vertices), len(m.faces)) for m in frames] == [(4, 4)] * 3
    last = frames[-1]
    np.testing.assert_allclose(np.asarray(last.vertices)[last.faces], _target(TETRA)[TETRA_FACES], atol=1e-6)


# -- issue 19: output precision, seams, bounded memory, one line ------------------------------------


def obj_round_trip(size, offset=0.0, fmt="obj"):
    """A morph frame of the tetrahedron at ``size`` units (plus ``offset``), written as a
    frame file and read back: (the library's frame, the frame read back)."""
    def action(ctx):
        src, tgt, faces = TETRA * size + offset, _target(TETRA) * size + offset, TETRA_FACES
        frame = wm.LinearMorph(src, tgt, faces)(0.37)
        path = ctx.tmp / f"frame.{fmt}"
        export.write_mesh(path, frame, faces)
        return frame, wm.load_mesh(path)[0]
    return action


def read_back_bitwise(result):
    frame, read = result
    np.testing.assert_array_equal(read, frame)


def glb_frame_is_float32(result):
    frame, read = result
    np.testing.assert_array_equal(read, frame.astype(np.float32).astype(np.float64))


#: The tetrahedron with vertex 0 split into two copies at one place: faces 0 and 1 use
#: vertex 0, faces 2 and 3 its copy, vertex 4 (a seam).
SEAM = np.vstack([TETRA, TETRA[:1]])
SEAM_FACES = np.array([[0, 2, 1], [0, 1, 3], [4, 3, 2], [1, 2, 3]])


def seam_report_of(vertices, faces):
    from warpmorph.io.seams import find_seams
    return find_seams(vertices, faces)


def seam_found(count, pieces):
    def check(seams):
        assert seams.count == count
        assert seams.pieces == pieces
    return check


def welded_seam_morph(ctx):
    """Welded morph of the split tetrahedron, frames back in the file's vertex order,
    against the closed tetrahedron's morph."""
    from warpmorph.io.seams import weld_pair
    welded = weld_pair(SEAM, np.vstack([_target(TETRA), _target(TETRA)[:1]]), SEAM_FACES)
    frame = arap(welded.source, welded.target, welded.faces)(0.5)[welded.index]
    closed = arap(TETRA, _target(TETRA), TETRA_FACES)(0.5)
    return frame, closed


def welded_frame_matches_closed(result):
    frame, closed = result
    assert frame.shape == (5, 3)
    np.testing.assert_allclose(frame, closed[[0, 1, 2, 3, 0]], rtol=0, atol=1e-12)


def flat_shaded_glb(ctx):
    """A glb with three corners of its own per face (a flat-shaded export), loaded with weld=True."""
    soup = TETRA[TETRA_FACES].reshape(-1, 3)
    a = mesh_file(ctx, "a.glb", soup, np.arange(12).reshape(-1, 3))
    b = mesh_file(ctx, "b.glb", _target(TETRA)[TETRA_FACES].reshape(-1, 3), np.arange(12).reshape(-1, 3))
    return wm.load_pair(a, b, weld=True)


def welded_to_the_tetrahedron(result):
    src, tgt, faces = result
    assert src.shape == (4, 3) and faces.shape == (4, 3)
    np.testing.assert_allclose(tgt[faces], _target(TETRA)[TETRA_FACES], rtol=0, atol=1e-6)  # glb is float32


def seam_opening_between_poses(ctx):
    from warpmorph.io.seams import weld_pair
    target = np.vstack([_target(TETRA), _target(TETRA)[:1] + 0.1])  # the copy moves away in the target
    return weld_pair(SEAM, target, SEAM_FACES)


def weld_with(change):
    """weld_pair on the split tetrahedron after ``change(source, target, faces)``."""
    def action(ctx):
        from warpmorph.io.seams import weld_pair
        source, target, faces = SEAM.copy(), np.vstack([_target(TETRA), _target(TETRA)[:1]]), SEAM_FACES.copy()
        return weld_pair(*change(source, target, faces))
    return action


def _nan_at_last_vertex(source, target, faces):
    source[4] = np.nan
    return source, target, faces


def _face_out_of_range(source, target, faces):
    faces[3, 2] = 9
    return source, target, faces


class _NoFrames:
    """A morph that must not be asked for frames: the writer refuses before computing any."""
    n_vertices = 8431

    def batch(self, ts):
        raise AssertionError("a frame was computed before the size check")


def glb_too_big(ctx):
    from warpmorph.io.animation import write_animation
    faces = np.array([[0, 1, 2]])
    return write_animation(ctx.tmp / "x.glb", _NoFrames(), faces, np.linspace(0, 1, 100_000))


def peak_memory_of_a_stream(ctx):
    """tracemalloc's peak while 32 and 160 frames of a morph (642 vertices) stream into glb and npz."""
    import tracemalloc

    from warpmorph.io.animation import write_animation
    vertices, faces = wm.shapes.icosphere(3)
    morph = wm.LinearMorph(vertices, 1.5 * vertices + 0.1, faces)
    peaks = {}
    for fmt in ("glb", "npz"):
        for k in (32, 160):
            tracemalloc.start()
            write_animation(ctx.tmp / f"x{k}.{fmt}", morph, faces, np.linspace(0, 1, k))
            peaks[fmt, k] = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
    return peaks


def bounded_by_the_frame_count(peaks):
    frame_bytes = 642 * 3 * 8  # one float64 frame: what holding every frame would add per frame
    for fmt in ("glb", "npz"):
        per_frame = (peaks[fmt, 160] - peaks[fmt, 32]) / 128
        assert per_frame < frame_bytes / 5, (fmt, per_frame, peaks)  # glb: its JSON, under 2 KB a frame


def glb_with_fps(fps):
    def action(ctx):
        from warpmorph.io.animation import write_animation
        return write_animation(ctx.tmp / "x.glb", np.stack([OCTA, OCTA_TARGET]), OCTA_FACES, [0.0, 1.0], fps=fps)
    return action


def glb_normals(ctx):
    """Base and target normals of a glb of three frames, read back with an independent reader."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("_anim", os.path.join(os.path.dirname(__file__),
                                                                         "test_animation.py"))
    anim = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(anim)
    from warpmorph.io.animation import write_animation
    frames = np.stack([OCTA, 0.5 * (OCTA + OCTA_TARGET), OCTA_TARGET])
    write_animation(ctx.tmp / "n.glb", frames, OCTA_FACES, [0, 0.5, 1])
    document, binary = anim.glb_chunks((ctx.tmp / "n.glb").read_bytes())
    primitive = document["meshes"][0]["primitives"][0]
    base = anim.accessor_array(document, binary, primitive["attributes"]["NORMAL"])
    shown = [base + anim.accessor_array(document, binary, t["NORMAL"]) for t in primitive["targets"]]
    return frames, shown


def area_weighted_normals(points, faces):
    """Unit vertex normals: the sum of the (area-weighted) face normals at each vertex."""
    face_normals = np.cross(points[faces[:, 1]] - points[faces[:, 0]], points[faces[:, 2]] - points[faces[:, 0]])
    normals = np.zeros_like(points)
    for k in range(3):
        np.add.at(normals, faces[:, k], face_normals)
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)


def normals_of_every_frame(result):
    frames, shown = result
    for frame, normals in zip(frames, shown):
        np.testing.assert_allclose(normals, area_weighted_normals(frame, OCTA_FACES), rtol=0, atol=1e-6)


def many_targets(ctx):
    import warnings

    from warpmorph.io.animation import ManyTargetsWarning, write_animation
    frames = np.repeat(TETRA[None], 300, axis=0) + np.linspace(0, 1, 300)[:, None, None]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        write_animation(ctx.tmp / "m.glb", frames, TETRA_FACES, np.linspace(0, 1, 300))
    return [w for w in caught if issubclass(w.category, ManyTargetsWarning)]


def warned_once_above_256(caught):
    assert len(caught) == 1
    assert re.search(r"300 morph targets.*256", str(caught[0].message))


def usdz_package(ctx):
    pytest.importorskip("pxr", reason="usd-core is not installed")
    import zipfile

    from pxr import Usd, UsdGeom

    from warpmorph.io.animation import write_animation
    frames = np.stack([OCTA, OCTA_TARGET])
    path = write_animation(ctx.tmp / "m.usdz", frames, OCTA_FACES, [0.0, 1.0])
    names = zipfile.ZipFile(path).namelist()
    stage = Usd.Stage.Open(path)
    points = UsdGeom.Mesh(stage.GetPrimAtPath("/Morph/Mesh")).GetPointsAttr()
    return names, np.array(points.Get(1), dtype=np.float64), frames


def a_usdz_package_with_the_frames(result):
    names, last, frames = result
    assert names and names[0] == "m.usdc"  # the root layer named after the package, not a scratch file
    np.testing.assert_allclose(last, frames[1], rtol=0, atol=1e-6)


def far_apart_pieces(ctx):
    """The octahedron beside a triangle 1e8 away: the octahedron's frames against its morph alone."""
    far = np.array([[1e8, 0, 0], [1e8 + 1, 0, 0], [1e8, 1, 0]])
    src, tgt = np.vstack([OCTA, far]), np.vstack([OCTA_TARGET, far + [0.0, 0.0, 0.5]])
    faces = np.vstack([OCTA_FACES, [[6, 7, 8]]])
    both = arap(src, tgt, faces).batch([0.0, 0.5, 1.0])[:, :6]
    alone = morph("arap").batch([0.0, 0.5, 1.0])
    return both, alone


def pieces_keep_round_off(result):
    both, alone = result
    np.testing.assert_allclose(both[0], OCTA, rtol=0, atol=1e-13)
    np.testing.assert_allclose(both[2], OCTA_TARGET, rtol=0, atol=1e-13)
    np.testing.assert_allclose(both[1], alone[1], rtol=0, atol=1e-12)


def signal_right_after_mkstemp(ctx):
    """SIGTERM arrives just after the temporary file is made, before its maker returns
    (inside ``tempfile.mkstemp`` or ``os.open``, whichever the writer uses)."""
    import signal
    import tempfile

    class Stop(BaseException):
        pass

    def stop(signum, frame):
        raise Stop

    def fire_after(real):
        def make(*args, **kwargs):
            made = real(*args, **kwargs)
            os.kill(os.getpid(), signal.SIGTERM)  # the Python handler runs at the next bytecode, here
            return made
        return make

    real_open = os.open

    def opening(path, flags, *args, **kwargs):
        if flags & os.O_CREAT and os.path.basename(path).startswith(".f.obj."):
            return fire_after(real_open)(path, flags, *args, **kwargs)
        return real_open(path, flags, *args, **kwargs)

    ctx.monkeypatch.setattr(tempfile, "mkstemp", fire_after(tempfile.mkstemp))
    ctx.monkeypatch.setattr(os, "open", opening)
    previous = signal.signal(signal.SIGTERM, stop)
    try:
        export.write_mesh(ctx.tmp / "f.obj", TETRA, TETRA_FACES)
    except Stop:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        ctx.monkeypatch.undo()
    return sorted(os.listdir(ctx.tmp))


_OFF_TETRA = "OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"


# -- issue 19: the command line ---------------------------------------------------------------


def tetra_files(ctx, source=TETRA, target=None, faces=TETRA_FACES, suffix="obj"):
    a = mesh_file(ctx, f"a.{suffix}", source, faces)
    b = mesh_file(ctx, f"b.{suffix}", _target(source) if target is None else target, faces)
    return a, b


def cli_morph(*options, files=None, method="linear"):
    """``warpmorph morph a b --method linear -q OPTIONS`` on the tetrahedron; ``{tmp}`` in an option is the temp dir."""
    def action(ctx):
        paths = files(ctx) if files is not None else tetra_files(ctx)
        return ctx.cli("morph", *paths, "--method", method, "-q",
                       *[str(o).replace("{tmp}", str(ctx.tmp)) for o in options])
    return action


def without_usd_core(action):
    def run(ctx):
        import sys
        ctx.monkeypatch.setitem(sys.modules, "pxr", None)  # import pxr now raises ImportError
        return action(ctx)
    return run


def and_no_file(name):
    """An ``exits`` check, then nothing named ``name`` in the temp dir."""
    class check(exits):
        def check(self, action, ctx):
            super().check(action, ctx)
            assert not (ctx.tmp / name).exists()
    return check


def seam_files(ctx):
    """The split tetrahedron's pair, written with every digit (warpmorph's OBJ writer)."""
    target = np.vstack([_target(TETRA), _target(TETRA)[:1]])
    for name, pose in (("a.obj", SEAM), ("b.obj", target)):
        export.write_mesh(ctx.tmp / name, pose, SEAM_FACES)
    return str(ctx.tmp / "a.obj"), str(ctx.tmp / "b.obj")


def welded_seam_frames(ctx):
    code, err = cli_morph("--weld", "--out", "{tmp}/out", "--frames", 3, files=seam_files, method="arap")(ctx)
    assert code == 0 and err == "", err
    return [wm.load_mesh(ctx.tmp / "out" / f"frame_000{k}.obj") for k in range(3)]


def frames_in_file_order_closed(frames):
    closed = arap(TETRA, _target(TETRA), TETRA_FACES).batch([0.0, 0.5, 1.0])
    for (vertices, faces), expected in zip(frames, closed):
        np.testing.assert_array_equal(faces, SEAM_FACES)  # the file's own faces and vertex numbers
        np.testing.assert_allclose(vertices, expected[[0, 1, 2, 3, 0]], rtol=0, atol=1e-12)


def flat_shaded_files(ctx):
    soup_faces = np.arange(12).reshape(-1, 3)
    return (mesh_file(ctx, "a.glb", TETRA[TETRA_FACES].reshape(-1, 3), soup_faces),
            mesh_file(ctx, "b.glb", _target(TETRA)[TETRA_FACES].reshape(-1, 3), soup_faces))


def flat_shaded_welded(ctx):
    code, err = cli_morph("--weld", "--out", "{tmp}/out.npz", "--frames", 3, files=flat_shaded_files,
                          method="arap")(ctx)
    assert code == 0, err
    with np.load(ctx.tmp / "out.npz") as data:
        return data["frames"], data["faces"]


def corners_stay_together(result):
    frames, faces = result
    assert frames.shape == (3, 12, 3)  # the file's 12 corners, in its order
    np.testing.assert_array_equal(faces, np.arange(12).reshape(-1, 3))
    corner_of = TETRA_FACES.ravel()  # which tetrahedron vertex each corner is
    for frame in frames:
        for v in range(4):
            np.testing.assert_array_equal(frame[corner_of == v], np.repeat(frame[corner_of == v][:1], 3, axis=0))


def icosphere_files(ctx):
    vertices, faces = wm.shapes.icosphere(4)  # 2562 vertices
    return mesh_file(ctx, "a.obj", vertices, faces), mesh_file(ctx, "b.obj", 1.2 * vertices, faces)


def timed(action):
    import time

    def run(ctx):
        t0 = time.perf_counter()
        result = action(ctx)
        assert time.perf_counter() - t0 < 10.0, "refused only after the work"
        return result
    return run


def subprocess_run(shell_line):
    """``sh -c`` a command line with ``{py}`` the Python of the tests and ``{a}``, ``{b}``
    the tetrahedron's files: (exit status, stderr)."""
    import subprocess
    import sys

    def action(ctx):
        a, b = tetra_files(ctx)
        line = shell_line.format(py=sys.executable, a=a, b=b, tmp=ctx.tmp)
        run = subprocess.run(["sh", "-c", line], capture_output=True, text=True, cwd=ctx.tmp, timeout=300)
        return run.returncode, run.stderr
    return action


def signals_during_the_clean_up(ctx):
    """SIGTERM stops a block; SIGINT, SIGHUP and SIGTERM arrive while it cleans up. Returns the
    stop received and the handlers left after the block (the test's own are put back after)."""
    import signal
    import time

    from warpmorph.cli import stops

    names = ("SIGINT", "SIGTERM", "SIGHUP")
    saved = {name: signal.getsignal(getattr(signal, name)) for name in names}
    if saved["SIGINT"] is signal.SIG_IGN:
        pytest.skip("SIGINT is ignored here (started in the background)")
    try:
        with stops.StopSignals() as caught:
            try:
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(5)
            except stops.Stopped:
                for name in ("SIGINT", "SIGHUP", "SIGTERM"):  # during the clean-up
                    os.kill(os.getpid(), getattr(signal, name))
                    time.sleep(0.01)
        return caught.received, [signal.getsignal(getattr(signal, name)) for name in names]
    finally:
        for name, handler in saved.items():
            signal.signal(getattr(signal, name), handler)


def first_stop_only_then_ignored(result):
    import signal
    received, after = result
    assert received == signal.SIGTERM
    assert after == [signal.SIG_IGN] * 3  # the command is ending: later stops cannot interrupt it


_BURST_CHILD = r"""
import signal, sys, time
signal.signal(signal.SIGINT, signal.default_int_handler)  # as from a terminal, also when the suite runs in the background
from warpmorph.cli import main as cli
from warpmorph.io import frames as export

real = export._write_all
def writer(fh, data):
    print("writing", flush=True)
    time.sleep(30)  # the test's signals end this
    real(fh, data)
export._write_all = writer
sys.exit(cli.main(sys.argv[1:]))
"""


def signal_burst(ctx):
    """Five stop signals 1 ms apart, sent from outside while the command writes a frame."""
    import signal
    import subprocess
    import sys
    import time

    a, b = tetra_files(ctx)
    child = subprocess.Popen([sys.executable, "-c", _BURST_CHILD, "morph", a, b, "--out", str(ctx.tmp / "out"),
                              "--frames", "3", "--method", "linear"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    assert child.stdout.readline() == "writing\n"
    for name in ("SIGINT", "SIGTERM", "SIGINT", "SIGHUP", "SIGTERM"):
        child.send_signal(getattr(signal, name))
        time.sleep(0.001)
    _, err = child.communicate(timeout=120)
    assert os.listdir(ctx.tmp / "out") == []  # no frame, no temporary file
    return child.returncode, err


# -- expectations ----------------------------------------------------------------------------


@dataclasses.dataclass
class Context:
    tmp: "os.PathLike"
    monkeypatch: pytest.MonkeyPatch
    capsys: pytest.CaptureFixture

    def cli(self, *argv):
        """Run ``warpmorph argv...`` in-process: (exit status, stderr)."""
        code = cli.main([str(a) for a in argv])
        return code, self.capsys.readouterr().err


def _fill(pattern, ctx):
    return pattern.replace("{tmp}", re.escape(str(ctx.tmp)))


def _check_message(message, fragments, absent, ctx):
    for fragment in fragments:
        assert re.search(_fill(fragment, ctx), message), f"{fragment!r} not in {message!r}"
    for fragment in absent:
        assert not re.search(_fill(fragment, ctx), message), f"{fragment!r} should not be in {message!r}"


@dataclasses.dataclass
class raises:
    error: type
    fragments: tuple
    absent: tuple

    def __init__(self, error, *fragments, absent=()):
        self.error, self.fragments, self.absent = error, fragments, tuple(absent)

    def check(self, action, ctx):
        with pytest.raises(self.error) as info:
            action(ctx)
        _check_message(str(info.value), self.fragments, self.absent, ctx)


@dataclasses.dataclass
class returns:
    assertion: object  # callable(result) that asserts

    def check(self, action, ctx):
        self.assertion(action(ctx))


@dataclasses.dataclass
class exits:
    code: int
    fragments: tuple
    absent: tuple

    def __init__(self, code, *fragments, absent=()):
        self.code, self.fragments, self.absent = code, fragments, tuple(absent)

    def check(self, action, ctx):
        code, err = action(ctx)
        assert code == self.code, err
        lines = err.strip().splitlines()
        assert len(lines) == 1, err
        _check_message(lines[0], self.fragments, self.absent, ctx)


def case(id, action, expect, marks=()):
    return pytest.param(action, expect, id=id, marks=marks)


# -- what a result must be ----------------------------------------------------------------------


def finite_frame(shape):
    def check(frame):
        assert frame.shape == shape
        assert np.isfinite(frame).all()
    return check


def linear_frame(t):
    """The linear frame at t of the octahedron pair, computed here."""
    def check(frame):
        np.testing.assert_allclose(frame, OCTA + t * (OCTA_TARGET - OCTA), rtol=1e-15, atol=0)
    return check


def arap_frame_like_the_reference(t, rtol):
    """A finite frame within ``rtol`` (relative to its size) of the numpy reference at t."""
    def check(frame):
        assert np.isfinite(frame).all()
        expected = morph("reference")(t)
        np.testing.assert_allclose(frame, expected, rtol=0, atol=rtol * np.abs(expected).max())
    return check


def equals(expected):
    def check(result):
        np.testing.assert_array_equal(result, expected)
    return check


def mesh_equals(vertices, faces):
    def check(result):
        np.testing.assert_array_equal(result[0], vertices)
        np.testing.assert_array_equal(result[1], faces)
    return check


def same_frames_after(copier, kind):
    """``copier(morph)`` gives a morph whose frames equal the original's, bitwise."""
    def action(ctx):
        original = morph(kind)
        clone = copier(original)
        return original.batch([-0.5, 0.0, 0.3, 1.0, 2.0]), clone.batch([-0.5, 0.0, 0.3, 1.0, 2.0])

    def check(frames):
        np.testing.assert_array_equal(frames[1], frames[0])
    return action, returns(check)


def named_full_disk_error(exc):
    assert exc.errno == errno.ENOSPC
    assert exc.filename.endswith("frame_0003.obj")
    assert "frame_0003.obj" in str(exc) and "No space left" in str(exc)
    assert os.listdir(os.path.dirname(exc.filename)) == []  # no temporary file left behind


_PICKLE = lambda m: pickle.loads(pickle.dumps(m))  # noqa: E731
_LINEAR_KEYFRAMES = pytest.mark.skipif("method" not in inspect.signature(wm.KeyframeMorph).parameters,
                                       reason="KeyframeMorph(method='linear') lands with h12b's branch")

NAN, INF = float("nan"), float("inf")
BEYOND = np.nextafter(MAX_ABS_TIME, np.inf)
RANGE = r"outside the accepted range \[-1e\+06, 1e\+06\]"

# -- the table -------------------------------------------------------------------------------------

CASES = [
    # coordinates, faces, conformity (LinearMorph and ARAPMorph check alike)
    case("nan-source-vertex", lambda c: wm.LinearMorph(*pair(source={2: [NAN, 0, 0]})),
         raises(wm.MeshError, "source", "NaN or infinite", r"vertex 2\b")),
    case("inf-target-vertex-arap", lambda c: arap(*pair(target={3: [0, INF, 0]})),
         raises(wm.MeshError, "target", "NaN or infinite", r"vertex 3\b")),
    case("zero-area-face-source", lambda c: arap(*pair(source={3: [0.5, 0.5, 0.0]})),
         raises(wm.MeshError, "source", "zero-area, collinear or too thin", r"face 3\b")),
    case("collinear-face-target", lambda c: wm.LinearMorph(*pair(target={2: _target(TETRA)[[0, 1]].mean(0)})),
         raises(wm.MeshError, "target", "zero-area, collinear or too thin", r"face 0$")),
    case("face-index-out-of-range", lambda c: arap(*pair(faces=[[0, 2, 1], [0, 1, 4], [0, 3, 2], [1, 2, 3]])),
         raises(wm.MeshError, r"face 1\b", r"out of range \[0, 4\)", r"\[0, 1, 4\]")),
    case("negative-face-index", lambda c: wm.LinearMorph(*pair(faces=[[0, 2, -1], [0, 1, 3]])),
         raises(wm.MeshError, r"face 0\b", "out of range")),
    case("face-repeats-a-vertex", lambda c: arap(*pair(faces=[[0, 2, 1], [0, 1, 1]])),
         raises(wm.MeshError, r"face 1\b", "repeats a vertex")),
    case("float-faces", lambda c: wm.LinearMorph(*pair(faces=TETRA_FACES.astype(float))),
         raises(wm.MeshError, "faces must be an integer array")),
    case("no-faces", lambda c: wm.LinearMorph(TETRA, TETRA, np.empty((0, 3), int)),
         raises(wm.MeshError, "no faces")),
    case("vertex-counts-differ", lambda c: arap(TETRA, np.vstack([TETRA, [[5.0, 5, 5]]]), TETRA_FACES),
         raises(wm.MeshError, "4 vertices", "has 5", "do not conform")),
    case("ragged-coordinates", lambda c: wm.LinearMorph([[0, 0, 0], [1, 0], [0, 1, 0]], TETRA[:3], [[0, 1, 2]]),
         raises(wm.MeshError, "source", "not a rectangular array")),
    case("string-coordinates", lambda c: wm.LinearMorph(TETRA.astype(str), TETRA, TETRA_FACES),
         raises(wm.MeshError, "source", "real numbers")),
    case("anchor-out-of-range", lambda c: arap(*pair(), anchor=4),
         raises(wm.MeshError, "anchor 4", r"out of range \[0, 4\)")),
    # keyframes: a bad key is named by its number, never as "source" / "target" (issue 10, item 11)
    case("keyframe-third-key-collinear", lambda c: wm.KeyframeMorph(keys(2, collapse(2, (0, 1))), TETRA_FACES),
         raises(wm.MeshError, r"^key 2: ", "zero-area, collinear or too thin", r"face 0$", absent=("target",))),
    case("keyframe-first-key-collinear", lambda c: wm.KeyframeMorph(keys(0, collapse(3, (1, 2))), TETRA_FACES),
         raises(wm.MeshError, r"^key 0: ", "zero-area, collinear or too thin", absent=("source",))),
    case("keyframe-nan-in-second-key",
         lambda c: wm.KeyframeMorph(keys(1, lambda p: np.where(np.arange(4)[:, None] == 1, NAN, p)), TETRA_FACES),
         raises(wm.MeshError, r"^key 1: ", r"vertex 1\b")),
    case("keyframe-key-vertex-count",
         lambda c: wm.KeyframeMorph(keys(2, lambda p: np.vstack([p, [[9.0, 9, 9]]])), TETRA_FACES),
         raises(wm.MeshError, "key 2 has 5 vertices", "do not conform")),
    case("keyframe-times-not-increasing", lambda c: wm.KeyframeMorph(keys(), TETRA_FACES, times=[0, 2, 1]),
         raises(ValueError, "increase strictly", "key 2")),
    # t: real, finite, |t| <= MAX_ABS_TIME for every morph (issue 10, item 4)
    case("t-string", lambda c: morph("linear")("0.5"), raises(ValueError, "real number")),
    case("t-nan-arap", lambda c: morph("arap")(NAN), raises(ValueError, "finite")),
    case("t-huge-linear", lambda c: morph("linear")(1e307), raises(ValueError, r"t = 1e\+307", RANGE)),
    case("t-huge-arap", lambda c: morph("arap")(1e307), raises(ValueError, r"t = 1e\+307", RANGE)),
    case("t-huge-negative-arap", lambda c: morph("arap")(-1e307), raises(ValueError, r"t = -1e\+307", RANGE)),
    case("t-huge-keyframes", lambda c: morph("keyframes")(1e307), raises(ValueError, RANGE)),
    case("t-huge-reference", lambda c: morph("reference")(1e307), raises(ValueError, RANGE)),
    case("t-huge-in-batch", lambda c: morph("arap").batch([0.0, 0.5, 1e200]), raises(ValueError, RANGE, "position 2")),
    case("t-huge-transforms", lambda c: morph("arap").transforms(1e307), raises(ValueError, RANGE)),
    case("t-just-beyond-bound-arap", lambda c: morph("arap")(BEYOND), raises(ValueError, RANGE)),
    case("t-just-beyond-bound-linear", lambda c: morph("linear").batch([-BEYOND]), raises(ValueError, RANGE)),
    case("t-at-bound-linear", lambda c: morph("linear")(MAX_ABS_TIME), returns(linear_frame(MAX_ABS_TIME))),
    case("t-at-minus-bound-linear", lambda c: morph("linear")(-MAX_ABS_TIME), returns(linear_frame(-MAX_ABS_TIME))),
    case("t-at-bound-arap", lambda c: morph("arap")(MAX_ABS_TIME),
         returns(arap_frame_like_the_reference(MAX_ABS_TIME, 1e-9))),
    case("t-at-minus-bound-arap", lambda c: morph("arap")(-MAX_ABS_TIME),
         returns(arap_frame_like_the_reference(-MAX_ABS_TIME, 1e-9))),
    case("t-near-bound-arap-batch", lambda c: morph("arap").batch([-MAX_ABS_TIME, -0.75e6, 0.9e6, MAX_ABS_TIME]),
         returns(finite_frame((4, 6, 3)))),
    case("t-at-bound-keyframes-holds-last-key", lambda c: morph("keyframes")(MAX_ABS_TIME),
         returns(equals(_target(OCTA_TARGET)))),
    # OBJ files (issue 10, item 10)
    case("obj-with-utf8-bom", lambda c: wm.load_mesh(text_file(c, "bom.obj", b"\xef\xbb\xbf" + _OBJ_TETRA.encode())),
         returns(mesh_equals(TETRA, TETRA_FACES))),
    case("obj-index-zero",
         lambda c: wm.load_mesh(text_file(c, "zero.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\nv 0 0 1\n")),
         raises(wm.MeshError, r"{tmp}/zero\.obj, line 4", "index 0", "counts vertices from 1")),
    case("obj-index-beyond-the-vertices",
         lambda c: wm.load_mesh(text_file(c, "beyond.obj", _OBJ_TETRA + "f 2 3 7\n")),
         raises(wm.MeshError, r"{tmp}/beyond\.obj, line 9", "index 7", "4 vertices")),
    case("obj-relative-index-before-the-first",
         lambda c: wm.load_mesh(text_file(c, "relative.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n")),
         raises(wm.MeshError, r"relative\.obj, line 4", "-4", "before the first vertex")),
    case("obj-short-vertex-not-wrapped",
         lambda c: wm.load_mesh(text_file(c, "short.obj", "v 0 0 0\nv 1 0 0\nv 0 1\nf 1 2 3\n")),
         raises(wm.MeshError, r"short\.obj, line 3: a vertex needs three coordinates$",
                absent=("not a number", r"short\.obj.*short\.obj"))),
    case("obj-short-face-not-wrapped",
         lambda c: wm.load_mesh(text_file(c, "face.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n")),
         raises(wm.MeshError, r"face\.obj, line 4: a face needs at least three corners$", absent=("not a number",))),
    case("obj-coordinate-not-a-number",
         lambda c: wm.load_mesh(text_file(c, "word.obj", "v 0 0 zero\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")),
         raises(wm.MeshError, r"word\.obj, line 1", "'zero' is not a number")),
    case("obj-corner-not-an-index",
         lambda c: wm.load_mesh(text_file(c, "corner.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 x/1 3\n")),
         raises(wm.MeshError, r"corner\.obj, line 4", "'x/1'", "vertex index")),
    # files in general
    case("obj-faces-differ", lambda c: wm.load_pair(text_file(c, "a.obj", _OBJ_TETRA),
                                                    text_file(c, "b.obj", _OBJ_TETRA.replace("f 1 2 4", "f 2 1 4"))),
         raises(wm.MeshError, r"face 1 differs", r"a\.obj", r"b\.obj", "do not conform")),
    case("obj-vertex-counts-differ", lambda c: wm.load_pair(text_file(c, "a.obj", _OBJ_TETRA),
                                                            text_file(c, "b.obj", "v 2 2 2\n" + _OBJ_TETRA)),
         raises(wm.MeshError, r"a\.obj has 4 vertices but \S*b\.obj has 5", "do not conform")),
    case("ply-garbage", lambda c: wm.load_mesh(text_file(c, "junk.ply", b"ply\nformat nonsense\n")),
         raises(wm.MeshError, r"{tmp}/junk\.ply")),
    case("missing-file", lambda c: wm.load_mesh(c.tmp / "missing.obj"),
         raises(wm.MeshError, r"{tmp}/missing\.obj: no such file")),
    case("directory-for-a-file", lambda c: wm.load_mesh(c.tmp), raises(wm.MeshError, r"{tmp}: is a directory")),
    # STL (issue 10, items 8 and 11)
    case("stl-truncated", lambda c: wm.load_mesh(truncated_stl(c, 84 + 50 * 2 + 7)),
         raises(wm.MeshError, r"{tmp}/cut\.stl", "truncated", "4 triangles", r"\b191 bytes",
                absent=("charset_normalizer", "No module"))),
    case("stl-cut-in-header", lambda c: wm.load_mesh(truncated_stl(c, 60)),
         raises(wm.MeshError, r"cut\.stl: not an STL file", absent=("charset_normalizer",))),
    case("stl-binary-garbage", lambda c: wm.load_mesh(text_file(c, "junk.stl", bytes(range(256)) * 3)),
         raises(wm.MeshError, r"junk\.stl", "damaged or truncated", absent=("charset_normalizer",))),
    case("stl-soup-is-merged", lambda c: wm.load_mesh(mesh_file(c, "t.stl", TETRA, TETRA_FACES)),
         returns(lambda mesh: np.testing.assert_array_equal(mesh[0][mesh[1]], TETRA[TETRA_FACES])
                 or np.testing.assert_equal(mesh[0].shape, (4, 3)))),
    case("stl-ascii-pair-is-merged-alike",
         lambda c: wm.load_pair(mesh_file(c, "a.stl", TETRA, TETRA_FACES, file_type="stl_ascii"),
                                mesh_file(c, "b.stl", _target(TETRA), TETRA_FACES, file_type="stl_ascii")),
         returns(lambda p: np.testing.assert_array_equal(p[1][p[2]], _target(TETRA)[TETRA_FACES])
                 or np.testing.assert_equal(p[1].shape, (4, 3)))),
    case("stl-pair-merging-differently", stl_pair_with_a_corner_moved,
         raises(wm.MeshError, r"{tmp}/a\.stl", r"{tmp}/b\.stl", "triangle 0 corner 2", "triangle 3 corner 0",
                r"one place in \S*a\.stl and apart in \S*b\.stl", "do not conform")),
    case("stl-with-obj", lambda c: wm.load_pair(mesh_file(c, "a.obj", TETRA, TETRA_FACES),
                                                mesh_file(c, "b.stl", TETRA, TETRA_FACES)),
         raises(wm.MeshError, r"b\.stl is an STL triangle soup", r"a\.obj", "one format")),
    case("stl-with-missing-obj", lambda c: wm.load_pair(mesh_file(c, "a.stl", TETRA, TETRA_FACES), c.tmp / "b.obj"),
         raises(wm.MeshError, r"{tmp}/b\.obj: no such file")),
    # writing (issue 10, item 11)
    case("write-into-a-missing-directory", lambda c: export.write_mesh(c.tmp / "gone" / "f.obj", TETRA, TETRA_FACES),
         raises(FileNotFoundError, r"No such file or directory: '{tmp}/gone/f\.obj'$")),
    case("full-disk-names-the-file", full_disk_error_names_the_file, returns(named_full_disk_error)),
    case("full-disk-through-the-cli", write_on_a_full_disk_cli,
         exits(2, r"frame_0000\.obj: No space left on device")),
    # command line: library errors come out as one line naming the file
    case("cli-morph-stl-pair", morph_stl_pair_with_the_cli, returns(frames_on_the_merged_tetrahedron)),
    case("cli-info-truncated-stl", lambda c: c.cli("info", truncated_stl(c, 150), truncated_stl(c, 150)),
         exits(2, r"^warpmorph: error: ", r"cut\.stl", "truncated", absent=("charset_normalizer",))),
    case("cli-morph-huge-t", lambda c: c.cli("morph", mesh_file(c, "a.obj", TETRA, TETRA_FACES),
                                             mesh_file(c, "b.obj", _target(TETRA), TETRA_FACES),
                                             "--out", c.tmp / "out", "--t", "0,1e307", "-q"),
         exits(2, r"^warpmorph: error: ", RANGE)),
    # pickling and deepcopy (issue 10, item 12)
    case("pickle-linear", *same_frames_after(_PICKLE, "linear")),
    case("deepcopy-linear", *same_frames_after(copy.deepcopy, "linear")),
    case("pickle-arap", *same_frames_after(_PICKLE, "arap")),
    case("deepcopy-arap", *same_frames_after(copy.deepcopy, "arap")),
    case("pickle-keyframes-linear", *same_frames_after(_PICKLE, "keyframes-linear"), marks=_LINEAR_KEYFRAMES),
    case("deepcopy-keyframes-linear", *same_frames_after(copy.deepcopy, "keyframes-linear"), marks=_LINEAR_KEYFRAMES),
    case("pickle-keyframes", *same_frames_after(_PICKLE, "keyframes")),
    case("deepcopy-keyframes", *same_frames_after(copy.deepcopy, "keyframes")),
    # issue 19: every digit of a frame kept in OBJ and PLY; glb float32, as it says
    case("obj-keeps-every-digit-at-1e-9", obj_round_trip(1e-9), returns(read_back_bitwise)),
    case("obj-keeps-every-digit-at-1e-6-far-off", obj_round_trip(1e-6, offset=123.456), returns(read_back_bitwise)),
    case("obj-keeps-every-digit-at-1e300", obj_round_trip(1e300), returns(read_back_bitwise)),
    case("ply-keeps-every-digit-at-1e-9", obj_round_trip(1e-9, fmt="ply"), returns(read_back_bitwise)),
    case("glb-frame-file-is-float32", obj_round_trip(3.7, fmt="glb"), returns(glb_frame_is_float32)),
    # seams: vertices at one place that the faces keep apart are found, and welded with one map
    case("seam-found", lambda c: seam_report_of(SEAM, SEAM_FACES), returns(seam_found(1, 1))),
    case("seam-none-in-a-closed-mesh", lambda c: seam_report_of(TETRA, TETRA_FACES), returns(seam_found(0, 1))),
    case("seam-flat-shaded-soup", lambda c: seam_report_of(TETRA[TETRA_FACES].reshape(-1, 3),
                                                           np.arange(12).reshape(-1, 3)),
         returns(seam_found(8, 4))),
    case("seam-welded-frames-in-file-order", welded_seam_morph, returns(welded_frame_matches_closed)),
    case("seam-weld-flat-shaded-glb", flat_shaded_glb, returns(welded_to_the_tetrahedron)),
    case("seam-weld-refused-when-poses-differ", seam_opening_between_poses,
         raises(wm.MeshError, r"vertices 0 and 4", "one place in the source", "apart in the target")),
    # weld_pair's own input checks, in the file's numbering (welded, vertex 4 would be vertex 0 there)
    case("seam-weld-names-a-nan-vertex-by-its-file-index", weld_with(_nan_at_last_vertex),
         raises(wm.MeshError, "source", "NaN or infinite coordinates at vertex 4")),
    case("seam-weld-face-out-of-range-is-a-mesh-error", weld_with(_face_out_of_range),
         raises(wm.MeshError, r"face 3: vertex index out of range \[0, 5\)")),
    case("seam-weld-poses-of-different-sizes", weld_with(lambda s, t, f: (s, t[:4], f)),
         raises(wm.MeshError, "source has 5 vertices but target has 4")),
    # animation files: sizes checked before any frame is computed; memory bounded however many frames
    case("glb-over-4-gib-refused-up-front", glb_too_big,
         raises(ValueError, "100000 frames", "8431 vertices", r"4 GiB", "glb")),
    case("animation-memory-independent-of-frames", peak_memory_of_a_stream, returns(bounded_by_the_frame_count)),
    case("glb-fps-too-high-for-float32-times", glb_with_fps(1e300),
         raises(ValueError, "fps", "float32", absent=("Traceback",))),
    case("glb-fps-too-low-for-float32-times", glb_with_fps(1e-300), raises(ValueError, "fps", "float32")),
    case("glb-normals-base-and-targets", glb_normals, returns(normals_of_every_frame)),
    case("glb-more-than-256-targets-warns", many_targets, returns(warned_once_above_256)),
    case("usdz-is-a-package", usdz_package, returns(a_usdz_package_with_the_frames)),
    # far-apart pieces keep round-off accuracy
    case("far-apart-pieces-keep-round-off", far_apart_pieces, returns(pieces_keep_round_off)),
    # smaller ones
    case("no-temporary-file-after-a-signal-in-mkstemp", signal_right_after_mkstemp, returns(equals([]))),
    case("off-truncated", lambda c: wm.load_mesh(text_file(c, "cut.off", _OFF_TETRA[:-16])),
         raises(wm.MeshError, r"cut\.off", "4 faces", "truncated")),
    case("off-header-claims-1e12-faces",
         lambda c: wm.load_mesh(text_file(c, "big.off", _OFF_TETRA.replace("4 4 0", "4 1000000000000 0"))),
         raises(wm.MeshError, r"big\.off", "1000000000000 faces")),
    case("off-whole", lambda c: wm.load_mesh(text_file(c, "t.off", _OFF_TETRA)),
         returns(mesh_equals(TETRA, TETRA_FACES))),
    case("obj-comment-after-a-face",
         lambda c: wm.load_mesh(text_file(c, "c.obj", _OBJ_TETRA.replace("f 2 3 4", "f 2 3 4 # last face"))),
         returns(mesh_equals(TETRA, TETRA_FACES))),
    case("obj-index-2-to-the-63",
         lambda c: wm.load_mesh(text_file(c, "huge.obj", _OBJ_TETRA + f"f 1 2 {2**63}\n")),
         raises(wm.MeshError, r"huge\.obj, line 9", str(2**63))),
    case("t-message-shows-the-t-given", lambda c: morph("linear")(1000000.5),
         raises(ValueError, r"t = 1000000\.5 ", RANGE)),
    case("pickle-reference", *same_frames_after(_PICKLE, "reference")),
    case("pickle-robust-reference", *same_frames_after(_PICKLE, "robust-reference")),
    # issue 19: the command line, one line and exit 2 for every user error
    case("cli-usd-without-usd-core", without_usd_core(cli_morph("--out", "{tmp}/x.usd")),
         and_no_file("x.usd")(2, r"^warpmorph: error: writing USD animations needs usd-core")),
    case("cli-usdz-without-usd-core", without_usd_core(cli_morph("--out", "{tmp}/x.usdz")),
         and_no_file("x.usdz")(2, r"^warpmorph: error: .*usd-core")),
    case("cli-render-fps-0.001", lambda c: c.cli("render", *tetra_files(c), "--out", c.tmp / "x.gif",
                                                 "--fps", "0.001", "--method", "linear", "-q"),
         and_no_file("x.gif")(2, r"^warpmorph: error: ", "GIF frame lasts", "got 0.001")),
    case("cli-t-minus-inf", cli_morph("--out", "{tmp}/out", "--t", "-inf"), exits(2, r"'-inf' is not finite")),
    case("cli-fps-1e300-glb", cli_morph("--out", "{tmp}/x.glb", "--fps", "1e300"),
         and_no_file("x.glb")(2, r"^warpmorph: error: fps 1e\+300 is too high", "float32")),
    case("cli-out-in-a-missing-folder", cli_morph("--out", "{tmp}/missing/x.glb"),
         and_no_file("missing")(2, r"{tmp}/missing: no such folder")),
    case("cli-unknown-option-names-the-command-help", cli_morph("--out", "{tmp}/out", "--bogus"),
         exits(2, "unrecognized arguments: --bogus", r"see 'warpmorph morph --help'")),
    case("cli-info-with-one-mesh", lambda c: c.cli("info", tetra_files(c)[0]),
         exits(2, "info takes two mesh files, SRC TGT; got 1", r"see 'warpmorph info --help'")),
    case("cli-frame-is-not-frames", cli_morph("--out", "{tmp}/out", "--frame", 3),
         exits(2, "unrecognized arguments: --frame")),
    case("cli-frames-beyond-the-bound", timed(cli_morph("--out", "{tmp}/x.npz", "--frames", 600_000_000)),
         exits(2, "--frames", "must be <= 10000000")),
    case("cli-render-frames-beyond-the-pixels", timed(lambda c: c.cli("render", *tetra_files(c), "--out",
                                                                      c.tmp / "x.gif", "--frames", 2_000_000)),
         exits(2, "million pixels", "fewer --frames")),
    case("cli-glb-over-4-gib-refused-before-the-work", timed(cli_morph("--out", "{tmp}/x.glb", "--frames", 100_000,
                                                                       files=icosphere_files, method="arap")),
         and_no_file("x.glb")(2, "100000 frames of 2562 vertices", "4 GiB")),
    case("cli-obj-index-2-to-the-63", lambda c: c.cli("info", text_file(c, "a.obj", _OBJ_TETRA + f"f 1 2 {2**63}\n"),
                                                      text_file(c, "b.obj", _OBJ_TETRA)),
         exits(2, r"a\.obj, line 9: vertex index 9223372036854775808")),
    case("cli-many-targets-warns", cli_morph("--out", "{tmp}/x.glb", "--frames", 300),
         exits(0, "warning: 300 morph targets", "--frames 256 or fewer")),
    case("cli-seams-warned-with-the-crack", lambda c: c.cli("morph", *seam_files(c), "--out", c.tmp / "out",
                                                           "--frames", 2, "--device", "cpu"),
         exits(0, r"a\.obj: 1 vertices sit at the place of another", r"up to [0-9.]+ % of the diagonal", "--weld")),
    case("cli-weld-frames-in-file-order", welded_seam_frames, returns(frames_in_file_order_closed)),
    case("cli-weld-flat-shaded-glb", flat_shaded_welded, returns(corners_stay_together)),
    case("cli-stdout-closed-quiet", subprocess_run("{py} -m warpmorph morph {a} {b} --out {tmp}/o -q "
                                                   "--method linear >&-"),
         returns(lambda r: r == (0, "") or pytest.fail(str(r))), marks=pytest.mark.slow),
    case("cli-stdout-closed", subprocess_run("{py} -m warpmorph morph {a} {b} --out {tmp}/o --method linear >&-"),
         returns(lambda r: r == (141, "") or pytest.fail(str(r))), marks=pytest.mark.slow),
    case("stop-signals-after-the-first-are-ignored", signals_during_the_clean_up,
         returns(first_stop_only_then_ignored)),
    case("cli-signal-burst-one-line", signal_burst, exits(130, "^warpmorph: interrupted$"), marks=pytest.mark.slow),
]


@pytest.mark.parametrize("action, expect", CASES)
def test_fault(action, expect, tmp_path, monkeypatch, capsys):
    expect.check(action, Context(tmp_path, monkeypatch, capsys))


def test_case_ids_are_unique():
    ids = [c.id for c in CASES]
    assert len(ids) == len(set(ids))
