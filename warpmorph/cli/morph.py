"""``warpmorph morph``: the frames of a morph, one mesh file per frame or one animation file."""

import os
import time

from .build import build_quietly, compile_note, load_kernels, load_meshes, warn_of_seams
from .options import check_method_options, key_range, times
from .output import check_parent_folder, say, span, write_animation_file, write_morph_frames

#: ``--format`` values that write one file per frame (warpmorph.io.frames.FORMATS).
FRAME_FORMATS = ("obj", "ply", "glb")
DEFAULT_FRAMES = 24
DEFAULT_FPS = 24.0


def output_kind(args):
    """("animation", fmt) for an --out ending in an animation suffix, else ("frames", fmt)."""
    from ..io.animation import SUFFIX_FORMATS

    suffix = os.path.splitext(args.out.rstrip("/\\"))[1].lower()
    if suffix in SUFFIX_FORMATS and not args.out.endswith(("/", os.sep)):
        fmt = SUFFIX_FORMATS[suffix]
        if args.format is not None and args.format != fmt:
            fix = (f"for one {args.format} file per frame give --out a directory" if args.format in FRAME_FORMATS
                   else f"end --out in {_suffixes(args.format)} for a {args.format} file")
            raise ValueError(f"--out {args.out} names one {fmt} animation file (by its suffix) but --format is "
                             f"{args.format}; {fix}")
        return "animation", fmt
    fmt = args.format or "obj"
    if fmt not in FRAME_FORMATS:
        raise ValueError(f"--format {fmt} writes one animation file: give --out a name ending in {_suffixes(fmt)}")
    if args.fps is not None:
        raise ValueError("--fps applies to an animation file (--out FILE.glb, .usd or .npz), "
                         "not to one file per frame")
    return "frames", fmt


def _suffixes(fmt):
    from ..io.animation import SUFFIX_FORMATS

    return " or ".join(s for s, f in SUFFIX_FORMATS.items() if f == fmt)


def check_animation_path(path, fmt, force):
    """Fail before the work on an animation --out that cannot be written (or would be replaced without --force)."""
    from ..io.animation import animation_format

    animation_format(path, fmt)  # e.g. usd-core missing: say so before the work
    check_parent_folder(path)
    if os.path.isdir(path):
        raise FileExistsError(f"{path} is a directory; an animation --out is a file (or give --format obj|ply|glb "
                              f"for one file per frame)")
    if os.path.exists(path) and not force:
        raise FileExistsError(f"{path} exists; pass --force to replace it")


def cmd_morph(args):
    """``warpmorph morph``: frame files or one animation file."""
    from ..io.frames import check_directory, prepare_directory

    kind, fmt = output_kind(args)
    check_method_options(args)
    from ..io.animation import check_animation_size

    ts = times(args, DEFAULT_FRAMES, key_range(args))
    meshes = load_meshes(args)
    fps = args.fps or DEFAULT_FPS
    if kind == "frames":
        check_directory(args.out, args.force)  # before the (possibly long) set-up
    else:
        check_animation_path(args.out, fmt, args.force)
        check_animation_size(args.out, fmt, len(ts), meshes.n_file_vertices, len(meshes.file_faces), fps)
    compiled = load_kernels(args) if args.method != "linear" else None
    t0 = time.perf_counter()
    morph = build_quietly(args.method, meshes.poses, meshes.faces, args)
    setup = time.perf_counter() - t0
    warn_of_seams(meshes, morph, 0.5 * sum(key_range(args)), args)
    morph = meshes.in_file_order(morph)
    if kind == "frames":
        prepare_directory(args.out, args.force)
        paths, compute, write = write_morph_frames(morph, ts, meshes.file_faces, args.out, fmt, args)
        k = len(paths)
        say(args, f"wrote {k} frame{'s' * (k != 1)}: {span(paths)}")
    else:
        k, compute, write = write_animation_file(morph, ts, meshes.file_faces, args.out, fps, fmt, args)
        say(args, f"wrote {args.out}: {k} frame{'s' * (k != 1)}, {fmt}, {fps:g} fps, "
                  f"{os.path.getsize(args.out) / 1024:.0f} KiB")
    say(args, f"{args.method}: setup {setup:.2f} s, {1e3 * compute / k:.1f} ms per frame to compute, "
              f"{1e3 * write / k:.1f} ms per frame to write ({fmt}){compile_note(compiled)}")
    return 0
