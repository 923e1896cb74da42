"""The ``warpmorph`` command: morph mesh files into frames, pictures and numbers.

Sub-commands: ``morph`` (frame files), ``render`` (side-by-side GIF or PNG
strip), ``demo`` (the built-in horse), ``info`` (checks and quality numbers).
Run ``warpmorph CMD --help`` for the options of each. Errors print one line,
``warpmorph: error: ...``, on stderr and exit with status 2 (``--debug``
shows the traceback).
"""

import argparse
import inspect
import math
import os
import sys
import time
import traceback
import warnings

import numpy as np

from . import __version__
from .errors import InvertedFacesWarning, MeshError

EXIT_ERROR = 2
EXIT_INTERRUPTED = 130
DEFAULT_GIF_FRAMES = 24
DEFAULT_STRIP_TIMES = (0.0, 0.25, 0.5, 0.75, 1.0)
DEMO_FILE_FRAMES = 8
DEMO_GIF_FRAMES = 16
DEMO_GIF_HEIGHT = 200
DEMO_GIF_NAME = "horse-morph.gif"
DEMO_FRAMES_DIR = "frames"


# -- argument parsing ----------------------------------------------------


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line and exits 2."""

    def error(self, message):
        self.exit(EXIT_ERROR, f"warpmorph: error: {message} (see '{self.prog} --help')\n")


def _positive_int(minimum):
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a whole number >= {minimum}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    return parse


_frame_count = _positive_int(1)


def _finite_float(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def _positive_float(text):
    value = _finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def parse_times(text):
    """``"0.25,0.5"`` -> ``[0.25, 0.5]``; every value finite (ArgumentTypeError otherwise)."""
    parts = [p.strip() for p in str(text).split(",")]
    if not parts or any(p == "" for p in parts):
        raise argparse.ArgumentTypeError(f"must be comma-separated numbers such as 0.25,0.5, got {text!r}")
    values = []
    for p in parts:
        try:
            value = float(p)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{p!r} is not a number (in {text!r})") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{p!r} is not finite (in {text!r})")
        values.append(value)
    return values


def build_parser():
    """The argparse parser of the ``warpmorph`` command."""
    common = _Parser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the full traceback when something fails")

    device = _Parser(add_help=False)
    device.add_argument("--device", default=None, metavar="DEV",
                        help="Warp device for the ARAP per-face kernels: cpu, cuda:0, ... "
                             "(default: Warp's default device)")

    quiet = _Parser(add_help=False)
    quiet.add_argument("-q", "--quiet", action="store_true",
                       help="no progress bar and no summary (the bar is also off when stderr is not a terminal)")

    camera = _Parser(add_help=False)
    camera.add_argument("--up", default="y", metavar="AXIS",
                        help="world axis drawn upwards: x, y, z, -x, -y or -z (default: y)")
    camera.add_argument("--azimuth", type=_finite_float, default=30.0, metavar="DEG",
                        help="turn the camera about the up axis, degrees (default: 30)")
    camera.add_argument("--elevation", type=_finite_float, default=12.0, metavar="DEG",
                        help="raise the camera above the horizon, degrees (default: 12)")

    parser = _Parser(
        prog="warpmorph",
        description="Morph between conforming triangle meshes (same faces, same vertex order): "
                    "linear or as-rigid-as-possible (ARAP).",
        epilog="Run 'warpmorph CMD --help' for the options of each command.",
        parents=[common],
    )
    parser.add_argument("--version", action="version", version=f"warpmorph {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="CMD", parser_class=_Parser)
    sub.required = True

    meshes_help = ("two or more mesh files (OBJ, PLY, OFF, STL, GLB, ...) with the same faces and vertex "
                   "order: SRC TGT, or SRC KEY ... TGT for a keyframe morph (keys at evenly spaced t "
                   "from 0 to 1)")

    p = sub.add_parser(
        "morph", parents=[common, device, quiet],
        help="write the frames of a morph as mesh files",
        description="Write the frames of a morph from SRC to TGT as DIR/frame_0000.EXT ... "
                    "DIR/frame_{N-1}.EXT, each with the faces and vertex order of SRC. "
                    "Each file is written under a temporary name and renamed when complete.",
    )
    p.add_argument("meshes", nargs="+", metavar="MESH", help=meshes_help)
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    p.add_argument("--frames", type=_frame_count, default=24, metavar="N",
                   help="number of frames, t evenly spaced from 0 to 1 inclusive; N = 1 gives t = 0 "
                        "(default: 24)")
    p.add_argument("--t", type=parse_times, default=None, metavar="T1,T2,...",
                   help="write exactly these times instead of --frames, e.g. 0.25,0.5 "
                        "(values outside [0, 1] go on past the source or target; a keyframe morph holds its end poses)")
    p.add_argument("--method", choices=("arap", "linear"), default="arap", help="interpolation (default: arap)")
    p.add_argument("--format", choices=("obj", "ply", "glb"), default="obj", type=str.lower,
                   help="frame file format (default: obj; ply and glb store float32)")
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty DIR; frame_NNNN.obj|ply|glb files already there are removed first")
    p.set_defaults(func=cmd_morph)

    p = sub.add_parser(
        "render", parents=[common, device, quiet, camera],
        help="draw linear and ARAP side by side: an animated GIF or a PNG strip",
        description="Draw the morph headless with both methods, linear and ARAP, under one camera "
                    "fitted to every frame. FILE.gif: an animation, linear left and ARAP right. "
                    "FILE.png: a strip, linear on top and ARAP below, one column per t. "
                    "An existing FILE is replaced (atomically).",
    )
    p.add_argument("meshes", nargs="+", metavar="MESH", help=meshes_help)
    p.add_argument("--out", required=True, metavar="FILE", help="output picture, .gif or .png")
    p.add_argument("--frames", type=_frame_count, default=None, metavar="N",
                   help=f"number of times, evenly spaced over [0, 1] (default: {DEFAULT_GIF_FRAMES} for a GIF, "
                        f"{len(DEFAULT_STRIP_TIMES)} for a PNG)")
    p.add_argument("--t", type=parse_times, default=None, metavar="T1,T2,...",
                   help="draw exactly these times instead of --frames")
    p.add_argument("--size", type=_positive_int(16), default=None, metavar="PX",
                   help="height of one picture in pixels (default: 320 for a GIF, 240 for a PNG); "
                        "the width follows the mesh's shape")
    p.add_argument("--fps", type=_positive_float, default=12.0, help="GIF frames per second (default: 12)")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser(
        "demo", parents=[common, device, quiet],
        help="morph the built-in horse: frames and a side-by-side GIF",
        description=f"Morph the built-in horse (gallop-0001 to gallop-0012, 8431 vertices) with ARAP: "
                    f"writes DIR/{DEMO_FRAMES_DIR}/frame_0000.obj ... and DIR/{DEMO_GIF_NAME} (linear and "
                    f"ARAP side by side), and prints where they are and how long a frame took. "
                    f"Re-running over its own earlier output is fine; a DIR holding anything else "
                    f"is refused unless --force.",
    )
    p.add_argument("--out", default="warpmorph-demo", metavar="DIR",
                   help="output directory (default: ./warpmorph-demo)")
    p.add_argument("--frames", type=_frame_count, default=DEMO_FILE_FRAMES, metavar="N",
                   help=f"frame files to write (default: {DEMO_FILE_FRAMES})")
    p.add_argument("--gif-frames", type=_frame_count, default=DEMO_GIF_FRAMES, metavar="N",
                   help=f"GIF frames (default: {DEMO_GIF_FRAMES})")
    p.add_argument("--force", action="store_true", help="write into a DIR that holds other files")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser(
        "info", parents=[common, device],
        help="check two meshes and print their quality numbers",
        description="Check that SRC and TGT conform and print vertices, faces, components, degenerate "
                    "and inverted faces, the largest per-face rotation, and the edge-length error "
                    "(against linearly blended rest lengths) and enclosed volume of linear and ARAP at t.",
    )
    p.add_argument("meshes", nargs=2, metavar="MESH", help="the source and target mesh files")
    p.add_argument("--t", type=_finite_float, default=0.5, metavar="T", help="time to measure at (default: 0.5)")
    p.set_defaults(func=cmd_info)
    return parser


# -- shared pieces -------------------------------------------------------


def _say(args, *parts):
    if not getattr(args, "quiet", False):
        print(*parts, flush=True)


def _warn(message):
    print(f"warpmorph: warning: {message}", file=sys.stderr, flush=True)


def _progress(total, args, desc):
    """A tqdm bar on stderr when it is a terminal and not --quiet; else a do-nothing stand-in."""
    if getattr(args, "quiet", False) or not sys.stderr.isatty():
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", desc=desc, file=sys.stderr, leave=False, dynamic_ncols=True)


class _NoBar:
    def update(self, n=1):
        pass

    def close(self):
        pass


def load_poses(paths):
    """Read two or more conforming mesh files.

    Returns
    -------
    poses : list of (n, 3) float64, one per file
    faces : (f, 3) int32, from the first file
    """
    from .io import load_pair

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


def _keyframe_class():
    try:
        from .keyframes import KeyframeMorph
    except ModuleNotFoundError as exc:
        if exc.name not in ("warpmorph.keyframes",):
            raise
        KeyframeMorph = None
    except ImportError:
        KeyframeMorph = None
    if KeyframeMorph is None:
        raise ValueError(
            "morphing through more than two meshes needs keyframe support (warpmorph.keyframes."
            "KeyframeMorph), which this version does not have; pass exactly two files, SRC TGT"
        )
    return KeyframeMorph


class _PiecewiseLinear:
    """Linear blending between consecutive keyframes at key ``times`` (k,), increasing.

    Like the keyframe morph, times before the first key hold the first pose
    and times after the last hold the last.
    """

    def __init__(self, poses, faces, times):
        self.poses = np.stack([np.asarray(p, dtype=np.float64) for p in poses])
        self.faces = faces
        self.times = np.asarray(times, dtype=np.float64)

    def batch(self, ts):
        ts = np.clip(np.asarray(ts, dtype=np.float64), self.times[0], self.times[-1])
        seg = np.clip(np.searchsorted(self.times, ts, side="right") - 1, 0, len(self.times) - 2)
        t0, t1 = self.times[seg], self.times[seg + 1]
        u = ((ts - t0) / (t1 - t0))[:, None, None]
        return (1 - u) * self.poses[seg] + u * self.poses[seg + 1]

    def __call__(self, t):
        return self.batch([t])[0]


def build_morph(method, poses, faces, device=None):
    """A morph object with ``m(t)`` and ``m.batch(ts)`` for 2 or more poses.

    Two poses: :class:`LinearMorph` or :class:`ARAPMorph`, t = 0 at the
    first and 1 at the second. K > 2 poses: the keys sit at evenly spaced
    t = 0, 1/(K-1), ..., 1, so t in [0, 1] always spans the whole sequence;
    ARAP is the keyframe morph (``warpmorph.keyframes.KeyframeMorph``, ARAP
    per segment), linear blends neighbouring keys.

    Parameters
    ----------
    method : "arap" or "linear"
    poses : list of K >= 2 (n, 3) float64 arrays
    faces : (f, 3) int array
    device : str or None, Warp device for ARAP
    """
    from .arap import ARAPMorph
    from .linear import LinearMorph
    from .runtime import resolve_device

    if device is not None:
        resolve_device(device)  # a bad --device is an error for either method
    if len(poses) == 2:
        if method == "linear":
            return LinearMorph(poses[0], poses[1], faces)
        return ARAPMorph(poses[0], poses[1], faces, device=device)
    key_times = np.linspace(0.0, 1.0, len(poses))
    if method == "linear":
        return _PiecewiseLinear(poses, faces, key_times)
    KeyframeMorph = _keyframe_class()
    params = inspect.signature(KeyframeMorph).parameters
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    kwargs = {"device": device} if device is not None and ("device" in params or takes_any) else {}
    return KeyframeMorph(list(poses), faces, times=key_times, **kwargs)


def _build_quietly(method, poses, faces, device):
    """build_morph with inverted-face warnings printed as one line each."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", InvertedFacesWarning)
        morph = build_morph(method, poses, faces, device)
    for w in caught:
        if issubclass(w.category, InvertedFacesWarning):
            _warn(str(w.message))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return morph


def _times(args, default_count):
    if args.t is not None:
        return np.asarray(args.t, dtype=np.float64)
    n = args.frames if args.frames is not None else default_count
    return np.linspace(0.0, 1.0, n)


def _write_morph_frames(morph, times, faces, out, file_format, args, desc="writing frames", chunk=16):
    """Compute frames in chunks and write them; returns (paths, compute seconds, write seconds)."""
    from .export import write_frames

    bar = _progress(len(times), args, desc)
    compute = write = 0.0
    paths = []
    try:
        for start in range(0, len(times), chunk):
            ts = times[start:start + chunk]
            t0 = time.perf_counter()
            frames = morph.batch(ts)
            t1 = time.perf_counter()
            paths += write_frames(out, frames, faces, file_format, times=ts, start=start,
                                  on_frame=lambda _path: bar.update(1))
            t2 = time.perf_counter()
            compute += t1 - t0
            write += t2 - t1
    finally:
        bar.close()
    return paths, compute, write


def _span(paths):
    names = [os.path.basename(p) for p in paths]
    folder = os.path.dirname(paths[0]) if paths else "."
    return os.path.join(folder, names[0]) + (f" ... {names[-1]}" if len(names) > 1 else "")


# -- commands ------------------------------------------------------------


def cmd_morph(args):
    """``warpmorph morph``: write frame files."""
    from .export import check_directory, prepare_directory

    times = _times(args, 24)
    poses, faces = load_poses(args.meshes)
    check_directory(args.out, args.force)  # before the (possibly long) set-up
    t0 = time.perf_counter()
    morph = _build_quietly(args.method, poses, faces, args.device)
    setup = time.perf_counter() - t0
    prepare_directory(args.out, args.force)
    paths, compute, write = _write_morph_frames(morph, times, faces, args.out, args.format, args)
    k = len(paths)
    _say(args, f"wrote {k} frame{'s' * (k != 1)}: {_span(paths)}")
    _say(args, f"{args.method}: setup {setup:.2f} s, {1e3 * compute / k:.1f} ms per frame to compute, "
               f"{1e3 * write / k:.1f} ms per frame to write ({args.format})")
    return 0


def _render_frames(poses, faces, times, device):
    """{"linear": (k, n, 3), "arap": (k, n, 3)} for ``times``."""
    out = {}
    for method in ("linear", "arap"):
        out[method] = _build_quietly(method, poses, faces, device).batch(times)
    return out


def _check_picture_path(path):
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".gif", ".png"):
        raise ValueError(f"--out must end in .gif or .png, got {path!r}")
    return ext


def cmd_render(args):
    """``warpmorph render``: a side-by-side GIF or a PNG strip."""
    from . import render

    ext = _check_picture_path(args.out)
    camera = {"up": args.up, "azimuth": args.azimuth, "elevation": args.elevation}
    render.parse_axis(args.up)  # fail on a bad --up before the work
    if ext == ".png" and args.t is None and args.frames is None:
        times = np.asarray(DEFAULT_STRIP_TIMES)
    else:
        times = _times(args, DEFAULT_GIF_FRAMES)
    poses, faces = load_poses(args.meshes)
    frames = _render_frames(poses, faces, times, args.device)
    parent = os.path.dirname(os.path.abspath(args.out))
    os.makedirs(parent, exist_ok=True)
    t0 = time.perf_counter()
    if ext == ".gif":
        bar = _progress(len(times), args, "drawing")
        try:
            size = render.write_gif(args.out, frames, faces, times, args.size or 320, args.fps,
                                    on_frame=lambda: bar.update(1), **camera)
        finally:
            bar.close()
    else:
        size = render.write_strip(args.out, frames, faces, times, args.size or 240, **camera)
    elapsed = time.perf_counter() - t0
    _say(args, f"wrote {args.out} ({len(times)} time{'s' * (len(times) != 1)}, {size / 1024:.0f} KiB, "
               f"drawn in {elapsed:.1f} s)")
    return 0


def _demo_directory_ok(out):
    """True when ``out`` is missing, empty, or holds only an earlier demo's output."""
    from .export import existing_frames

    if not os.path.exists(out):
        return True
    if not os.path.isdir(out):
        return False
    for name in os.listdir(out):
        full = os.path.join(out, name)
        if name == DEMO_GIF_NAME and os.path.isfile(full):
            continue
        if name == DEMO_FRAMES_DIR and os.path.isdir(full):
            if set(os.listdir(full)) <= set(existing_frames(full)):
                continue
        return False
    return True


def cmd_demo(args):
    """``warpmorph demo``: the built-in horse, frames and a GIF."""
    from . import render
    from .datasets import horse_pair
    from .export import prepare_directory

    out = args.out
    if not args.force and not _demo_directory_ok(out):
        raise FileExistsError(
            f"{out} holds files that are not an earlier demo's output; pass --force or choose another --out"
        )
    frames_dir = os.path.join(out, DEMO_FRAMES_DIR)
    src, tgt, faces = horse_pair()
    t0 = time.perf_counter()
    arap = _build_quietly("arap", [src, tgt], faces, args.device)
    setup = time.perf_counter() - t0
    prepare_directory(frames_dir, force=True)
    times = np.linspace(0.0, 1.0, args.frames)
    paths, compute, write = _write_morph_frames(arap, times, faces, frames_dir, "obj", args)
    k = len(paths)

    gif_times = np.linspace(0.0, 1.0, args.gif_frames)
    t1 = time.perf_counter()
    from .linear import LinearMorph

    frames = {"linear": LinearMorph(src, tgt, faces).batch(gif_times), "arap": arap.batch(gif_times)}
    gif_path = os.path.join(out, DEMO_GIF_NAME)
    bar = _progress(len(gif_times), args, "drawing")
    try:
        size = render.write_gif(gif_path, frames, faces, gif_times, DEMO_GIF_HEIGHT, fps=10,
                                on_frame=lambda: bar.update(1))
    finally:
        bar.close()
    drawn = time.perf_counter() - t1

    _say(args, f"horse gallop-0001 -> gallop-0012: {src.shape[0]} vertices, {faces.shape[0]} faces")
    _say(args, f"frames: {k} OBJ files, {_span(paths)}")
    _say(args, f"gif:    {gif_path} ({args.gif_frames} frames, linear left, ARAP right, {size / 1024:.0f} KiB)")
    _say(args, f"ARAP setup {setup:.2f} s (factorise once); one frame took {1e3 * compute / k:.1f} ms to compute "
               f"and {1e3 * write / k:.1f} ms to write; the GIF took {drawn:.1f} s to draw")
    return 0


def _pct(x):
    return f"{100 * x:.3g} %"


def _load_for_info(path_a, path_b):
    """(source, target, faces, degenerate note) - degenerate faces are reported, not fatal."""
    from .io import load_mesh, load_pair
    from .mesh_checks import check_faces, check_points, degenerate_faces

    try:
        src, tgt, faces = load_pair(path_a, path_b)
        return src, tgt, faces
    except MeshError as err:
        original = err
    # load_pair refuses degenerate faces; info reports them instead, when that is the only problem
    src, fa = load_mesh(path_a)
    tgt, fb = load_mesh(path_b)
    if src.shape != tgt.shape or fa.shape != fb.shape or (fa != fb).any():
        raise original
    try:
        src = check_points(src, "source")
        tgt = check_points(tgt, "target")
        faces = check_faces(fa, src.shape[0])
    except MeshError:
        raise original from None
    if degenerate_faces(src, faces).size == 0 and degenerate_faces(tgt, faces).size == 0:
        raise original
    return src, tgt, faces


def cmd_info(args):
    """``warpmorph info``: checks and quality numbers."""
    from .arap import ARAPMorph
    from .mesh_checks import degenerate_faces
    from .quality import boundary_edges, edge_error_stats, edge_length_error, enclosed_volume, hole_count, is_closed
    from .topology import face_components

    path_a, path_b = args.meshes
    src, tgt, faces = _load_for_info(path_a, path_b)
    t = args.t
    print(f"source:      {path_a}")
    print(f"target:      {path_b}")
    print("conform:     yes (same faces, same vertex order)")
    print(f"vertices:    {src.shape[0]}")
    print(f"faces:       {faces.shape[0]}")
    _, n_components = face_components(faces, src.shape[0])
    print(f"components:  {n_components}")
    closed = is_closed(faces)
    try:
        enclosed_volume(src, faces, cap_holes=True)
        has_volume = True
    except ValueError:
        has_volume = False
    if closed:
        print("closed:      yes")
    elif has_volume:
        holes = hole_count(faces)
        print(f"closed:      no, {holes} hole{'s' * (holes != 1)} ({len(boundary_edges(faces))} boundary edges); "
              f"volumes below cap each hole with a fan from the mean of its boundary vertices")
    else:
        print("closed:      no (inconsistent orientation or non-manifold edges: no enclosed volume)")
    degenerate = {}
    for name, pts in (("source", src), ("target", tgt)):
        bad = degenerate_faces(pts, faces)
        degenerate[name] = bad
        listing = "none" if bad.size == 0 else (
            f"{bad.size}, first: {', '.join(str(int(j)) for j in bad[:10])}" + (" ..." if bad.size > 10 else ""))
        print(f"degenerate faces ({name}): {listing}")

    arap = None
    arap_note = None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", InvertedFacesWarning)
            arap = ARAPMorph(src, tgt, faces, device=args.device)
    except MeshError as exc:  # e.g. degenerate faces; a bad --device is a ValueError and ends the command
        arap_note = str(exc)
    if arap is not None:
        inv = arap.inverted_faces
        print(f"inverted faces (det < 0 from source to target): {inv.size}"
              + (f", first: {', '.join(str(int(j)) for j in inv[:10])}" if inv.size else ""))
        angles = arap.rotation_angles
        j = int(np.argmax(angles))
        print(f"largest per-face rotation: {np.degrees(angles[j]):.1f} deg ({angles[j]:.3f} rad) at face {j}; "
              f"median {np.degrees(np.median(angles)):.1f} deg")
    else:
        print("inverted faces, rotations: not available (ARAP cannot be built)")

    rows = [("linear", (1.0 - t) * src + t * tgt)]
    if arap is not None:
        rows.append(("arap", arap(t)))
    print()
    print(f"quality at t = {t:g}: edge length error |l - L| / L against blended rest lengths "
          f"L = (1-t) l0 + t l1" + (", enclosed volume" if has_volume else ""))
    header = f"  {'method':<8}{'mean':>12}{'p99':>12}{'max':>12}"
    if has_volume:
        header += f"{'volume':>14}{'vs blend':>10}"
    print(header)
    blend_volume = None
    if has_volume:
        vol0, vol1 = (enclosed_volume(p, faces, cap_holes=True) for p in (src, tgt))
        blend_volume = (1.0 - t) * vol0 + t * vol1
    for name, frame in rows:
        try:
            stats = edge_error_stats(edge_length_error(frame, src, tgt, faces, t))
            line = f"  {name:<8}{_pct(stats.mean):>12}{_pct(stats.p99):>12}{_pct(stats.max):>12}"
        except ValueError as exc:
            line = f"  {name:<8}  n/a ({exc})"
        if has_volume:
            vol = enclosed_volume(frame, faces, cap_holes=True)
            change = (vol - blend_volume) / abs(blend_volume) if blend_volume else float("nan")
            line += f"{vol:>14.6g}{100 * change:>+9.2f}%"
        print(line)
    if has_volume:
        print(f"  (volume: source {vol0:.6g}, target {vol1:.6g}, "
              f"blend {blend_volume:.6g}; cubic units of the files)")
    if arap is None:
        print(f"  arap: skipped, ARAP cannot be built: {arap_note}")
    return 0


# -- entry point ---------------------------------------------------------


def _one_line(exc):
    text = str(exc) or type(exc).__name__
    if isinstance(exc, OSError) and exc.filename and exc.strerror:
        text = f"{exc.filename}: {exc.strerror}"
    return " ".join(text.split())


def main(argv=None):
    """Run the ``warpmorph`` command; returns the exit status (0 success, 2 error, 130 interrupted).

    Parameters
    ----------
    argv : list of str or None, the arguments after the program name (None: ``sys.argv[1:]``)
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else EXIT_ERROR)
    debug = getattr(args, "debug", False)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        if debug:
            traceback.print_exc()
        print("warpmorph: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (MeshError, ValueError, OSError) as exc:
        if debug:
            traceback.print_exc()
        print(f"warpmorph: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
