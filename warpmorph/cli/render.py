"""``warpmorph render``: linear and ARAP side by side, an animated GIF or a PNG strip."""

import os
import time

from . import stops
from .build import build_quietly, load_kernels, load_meshes, warn_of_seams
from .options import check_method_options, key_range, times
from .output import check_parent_folder, progress, say

DEFAULT_GIF_FRAMES = 24
DEFAULT_STRIP_TIMES = (0.0, 0.25, 0.5, 0.75, 1.0)

#: ``render`` limits. A panel is drawn at twice its size (about 450 bytes of
#: working memory per pixel of height squared, measured), and every picture of
#: a GIF is kept until it is encoded (4 bytes a pixel, panels up to 2.5 times
#: as wide as high).
MAX_PICTURE_HEIGHT = 2048
MAX_PICTURE_PIXELS = 200_000_000


def check_picture(args, count, methods):
    """The picture's suffix and height, checked against the pixel budget before the work."""
    ext = os.path.splitext(args.out)[1].lower()
    if ext not in (".gif", ".png"):
        raise ValueError(f"--out must end in .gif or .png, got {args.out!r}")
    height = args.size or (320 if ext == ".gif" else 240)
    # widest panels: 2.5 times their height (render.fit_camera)
    pixels = count * len(methods) * 2.5 * height * height
    if pixels > MAX_PICTURE_PIXELS:
        raise ValueError(f"{count} times x {len(methods)} method{'s' * (len(methods) > 1)} at --size {height} "
                         f"is up to {pixels / 1e6:.0f} million pixels, more than the {MAX_PICTURE_PIXELS // 10**6} "
                         f"million render draws: use fewer --frames or a smaller --size")
    return ext, height


def cmd_render(args):
    """``warpmorph render``: a side-by-side GIF or a PNG strip."""
    from ..io import render

    methods = ("linear", "arap") if args.method == "both" else (args.method,)
    check_method_options(args)
    strip_default = os.path.splitext(args.out)[1].lower() == ".png" and args.t is None and args.frames is None
    count = (len(DEFAULT_STRIP_TIMES) if strip_default else len(args.t) if args.t is not None
             else args.frames or DEFAULT_GIF_FRAMES)
    ext, height = check_picture(args, count, methods)  # before any time or frame is made
    if ext == ".gif":
        render.check_gif_fps(args.fps)
    check_parent_folder(args.out)
    if strip_default:
        import numpy as np

        lo, hi = key_range(args)
        ts = lo + (hi - lo) * np.asarray(DEFAULT_STRIP_TIMES)
    else:
        ts = times(args, DEFAULT_GIF_FRAMES, key_range(args))
    render.parse_axis(args.up)  # fail on a bad --up before the work
    camera = {"up": args.up, "azimuth": args.azimuth, "elevation": args.elevation}
    meshes = load_meshes(args)
    poses, faces = meshes.poses, meshes.faces
    if "arap" in methods:
        load_kernels(args)
    frames = {}
    for method in methods:
        morph = build_quietly(method, poses, faces, args)
        if method == methods[-1]:
            warn_of_seams(meshes, morph, 0.5 * sum(key_range(args)), args)
        frames[method] = morph.batch(ts)
    stops.check()
    t0 = time.perf_counter()
    if ext == ".gif":
        bar = progress(len(ts), args, "drawing")
        try:
            size = render.write_gif(args.out, frames, faces, ts, height, args.fps,
                                    on_frame=lambda: bar.update(1), **camera)
        finally:
            bar.close()
    else:
        size = render.write_strip(args.out, frames, faces, ts, height, **camera)
    elapsed = time.perf_counter() - t0
    say(args, f"wrote {args.out} ({len(ts)} time{'s' * (len(ts) != 1)}, {size / 1024:.0f} KiB, "
              f"drawn in {elapsed:.1f} s)")
    return 0
