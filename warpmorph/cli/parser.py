"""The argparse parser of the ``warpmorph`` command: its four commands and their options."""

import argparse

from .. import __version__
from ..refine.limits import MAX_ITERATIONS, MAX_WEIGHT
from .demo import DEMO_FILE_FRAMES, DEMO_FRAMES_DIR, DEMO_GIF_FRAMES, DEMO_GIF_NAME, cmd_demo
from .info import cmd_info
from .morph import DEFAULT_FPS, DEFAULT_FRAMES, FRAME_FORMATS, cmd_morph
from .render import DEFAULT_GIF_FRAMES, DEFAULT_STRIP_TIMES, MAX_PICTURE_HEIGHT, MAX_PICTURE_PIXELS, cmd_render
from .values import (
    finite_float,
    frame_count,
    int_at_least,
    output_path,
    parse_times,
    positive_float,
    unit_float,
    weight_float,
)

#: Exit status of a usage error and of any other error (one line on stderr).
EXIT_ERROR = 2


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line and exits 2."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)  # --frame is not --frames
        super().__init__(*args, **kwargs)

    def error(self, message):
        self.exit(EXIT_ERROR, f"warpmorph: error: {message} (see '{self.prog} --help')\n")


def _add_times(p, what, default_help):
    """``--frames N`` or ``--t T1,T2,...``, not both."""
    group = p.add_mutually_exclusive_group()
    group.add_argument("--frames", type=frame_count, default=None, metavar="N",
                       help=f"number of {what}, t evenly spaced from the first key time to the last "
                            f"(0 to 1 unless --times) inclusive; N = 1 gives the first ({default_help})")
    group.add_argument("--t", type=parse_times, default=None, metavar="T1,T2,...",
                       help="exactly these times instead of --frames, e.g. 0.25,0.5 or --t -0.5,0,1 "
                            "(two meshes: t outside [0, 1] goes on past the source or target; "
                            "a key sequence holds its end poses)")


def _add_keys(p):
    p.add_argument("--times", type=parse_times, default=None, metavar="T0,T1,...",
                   help="the time of each mesh file, strictly increasing, e.g. 0,1,3 for three files "
                        "(default: evenly spaced from 0 to 1); makes a keyframe sequence "
                        "(warpmorph.KeyframeMorph), held at its end poses outside the key times")
    p.add_argument("--timing", choices=("linear", "ease"), default=None,
                   help="how time runs between two keys: linear (default; the velocity jumps at a key) or "
                        "ease (slows into each key and out again, no jerk); makes a keyframe sequence")


def _arap_parent():
    p = _Parser(add_help=False)
    g = p.add_argument_group("ARAP options (not with --method linear)")
    g.add_argument("--anchor", type=int_at_least(0), default=None, metavar="V",
                   help="vertex that moves on its straight line; every other connected piece is anchored "
                        "at its lowest vertex (default: 0)")
    g.add_argument("--area-weighted", action="store_true",
                   help="weight each face by its source area, so fine and coarse parts of a mesh count "
                        "alike (default: every face counts the same)")
    g.add_argument("--no-consistent-rotations", dest="consistent_rotations", action="store_false",
                   help="every face takes the short arc of its rotation (the paper's plain form) instead of "
                        "the branch its neighbours agree on")
    g.add_argument("--no-robust", dest="robust", action="store_false",
                   help="no robust treatment of folded, strongly stretched or very thin faces: with "
                        "--no-consistent-rotations, the paper's method exactly")
    g.add_argument("--system", choices=("reduced", "full"), default=None,
                   help="reduced (default: extra vertices eliminated, n x n) or full (the paper's literal "
                        "(n + f) x (n + f) system); the frames agree to round-off")
    return p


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
                       help="no progress bar, no notes and no summary (the bar is also off when stderr is "
                            "not a terminal)")

    camera = _Parser(add_help=False)
    camera.add_argument("--up", default="y", metavar="AXIS",
                        help="world axis drawn upwards: x, y, z, -x, -y or -z (default: y)")
    camera.add_argument("--azimuth", type=finite_float, default=30.0, metavar="DEG",
                        help="turn the camera about the up axis, degrees (default: 30)")
    camera.add_argument("--elevation", type=finite_float, default=12.0, metavar="DEG",
                        help="raise the camera above the horizon, degrees (default: 12)")

    arap = _arap_parent()

    weld = _Parser(add_help=False)
    weld.add_argument("--weld", action="store_true",
                      help="merge the vertices at one place that no face joins (seams, triangle soups, flat-shaded "
                           "exports: they would crack open) into one, with one map for every pose; frame files "
                           "keep the file's own vertex order")

    parser = _Parser(
        prog="warpmorph",
        description="Morph between conforming triangle meshes (same faces, same vertex order): "
                    "linear or as-rigid-as-possible (ARAP).",
        epilog="Run 'warpmorph CMD --help' for the options of each command. Exit status: 0 done, 2 error, "
               "130/143/129 stopped by SIGINT/SIGTERM/SIGHUP, 141 stdout closed.",
        parents=[common],
    )
    parser.add_argument("--version", action="version", version=f"warpmorph {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="CMD", parser_class=_Parser)
    sub.required = True

    meshes_help = ("two or more mesh files (OBJ, PLY, OFF, STL, GLB, ...) with the same faces and vertex "
                   "order: SRC TGT, or SRC KEY ... TGT for a keyframe sequence (keys at evenly spaced t "
                   "from 0 to 1 unless --times)")

    p = sub.add_parser(
        "morph", parents=[common, device, quiet, arap, weld],
        help="write the frames of a morph: one mesh file per frame, or one animation file",
        description="Write the frames of a morph from SRC to TGT, with the faces and vertex order of SRC. "
                    "--out DIR: one mesh file per frame, DIR/frame_0000.EXT ... DIR/frame_{N-1}.EXT "
                    "(--format obj, ply or glb). --out FILE.glb, FILE.usd (.usda, .usdc) or FILE.npz: "
                    "one animation file holding every frame (the suffix decides: an --out ending in "
                    ".glb is one animated glTF, never a directory). Every file is written under a "
                    "temporary name and renamed when complete.",
    )
    p.add_argument("meshes", nargs="+", metavar="MESH", help=meshes_help)
    p.add_argument("--out", required=True, type=output_path, metavar="DIR|FILE",
                   help="output directory (created if missing) for frame files, or an animation file "
                        "ending in .glb, .usd, .usda, .usdc, .usdz or .npz (its folder must exist)")
    _add_times(p, "frames", f"default: {DEFAULT_FRAMES}")
    _add_keys(p)
    p.add_argument("--method", choices=("arap", "linear", "shells"), default="arap",
                   help="interpolation (default: arap); shells: each ARAP frame refined towards the blended "
                        "edge lengths and bending of the poses (slower per frame)")
    p.add_argument("--refine-iterations", type=int_at_least(1, MAX_ITERATIONS), default=None, metavar="K",
                   help=f"with --method shells: Gauss-Newton steps per frame, 1 to {MAX_ITERATIONS} (default: the library's)")
    p.add_argument("--bending-weight", type=weight_float(MAX_WEIGHT), default=None, metavar="W",
                   help=f"with --method shells: weight of the bending term, 0 to {MAX_WEIGHT:g} (default: the library's)")
    p.add_argument("--volume-weight", type=weight_float(MAX_WEIGHT), default=None, metavar="W",
                   help="with --method shells: weight of the term that holds the enclosed volume (holes capped) "
                        f"to the poses' blend, 0 to {MAX_WEIGHT:g} (default: the library's; 0: none)")
    p.add_argument("--format", choices=FRAME_FORMATS + ("usd", "npz"), default=None, type=str.lower,
                   help="with --out DIR: the frame file format, obj (default), ply or glb (obj and ply keep "
                        "every float64 digit, glb stores float32). With an animation --out it may repeat what the suffix says: "
                        "glb (morph targets played by a glTF animation, float32), usd (time-sampled "
                        "points; needs pip install \"warpmorph[usd]\") or npz (arrays frames (k, n, 3) "
                        "float64, times, faces, fps)")
    p.add_argument("--fps", type=positive_float, default=None,
                   help=f"frames per second of an animation file (default: {DEFAULT_FPS:g}); frame i plays "
                        f"at i / fps seconds")
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty DIR (frame_NNNN.obj|ply|glb files already there, and "
                        "temporary files an interrupted run left, are removed first), or replace an "
                        "existing animation file")
    p.set_defaults(func=cmd_morph)

    p = sub.add_parser(
        "render", parents=[common, device, quiet, camera, arap, weld],
        help="draw linear and ARAP side by side: an animated GIF or a PNG strip",
        description="Draw the morph headless, under one camera fitted to every frame. FILE.gif: an "
                    "animation, linear left and ARAP right. FILE.png: a strip, linear on top and ARAP "
                    "below, one column per t. An existing FILE is replaced (atomically).",
    )
    p.add_argument("meshes", nargs="+", metavar="MESH", help=meshes_help)
    p.add_argument("--out", required=True, type=output_path, metavar="FILE", help="output picture, .gif or .png")
    _add_times(p, "times", f"default: {DEFAULT_GIF_FRAMES} for a GIF, {len(DEFAULT_STRIP_TIMES)} "
                           f"(0, .25, .5, .75, 1) for a PNG")
    _add_keys(p)
    p.add_argument("--method", choices=("linear", "arap", "both"), default="both",
                   help="what to draw: both side by side (default), or one method alone")
    p.add_argument("--size", type=int_at_least(16, MAX_PICTURE_HEIGHT), default=None, metavar="PX",
                   help=f"height of one picture in pixels, 16 to {MAX_PICTURE_HEIGHT} (default: 320 for a GIF, "
                        f"240 for a PNG); the width follows the mesh's shape. Pictures times size is "
                        f"bounded too: at most {MAX_PICTURE_PIXELS // 10**6} million pixels in all")
    p.add_argument("--fps", type=positive_float, default=12.0, help="GIF frames per second (default: 12)")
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
    p.add_argument("--out", default="warpmorph-demo", type=output_path, metavar="DIR",
                   help="output directory (default: ./warpmorph-demo)")
    p.add_argument("--frames", type=frame_count, default=DEMO_FILE_FRAMES, metavar="N",
                   help=f"frame files to write (default: {DEMO_FILE_FRAMES})")
    p.add_argument("--gif-frames", type=frame_count, default=DEMO_GIF_FRAMES, metavar="N",
                   help=f"GIF frames (default: {DEMO_GIF_FRAMES})")
    p.add_argument("--force", action="store_true", help="write into a DIR that holds other files")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser(
        "info", parents=[common, device, arap, weld],
        help="check two meshes and print their quality numbers",
        description="Check that SRC and TGT conform and print vertices, faces, components, degenerate "
                    "and inverted faces, the largest per-face rotation, and the edge-length error "
                    "(against linearly blended rest lengths) and enclosed volume of linear and ARAP at t.",
    )
    p.add_argument("meshes", nargs="+", metavar="MESH", help="the source and target mesh files")
    p.add_argument("--t", type=unit_float, default=0.5, metavar="T",
                   help="time to measure at, in [0, 1] (default: 0.5)")
    p.set_defaults(func=cmd_info, method="both")
    return parser
