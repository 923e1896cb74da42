"""``warpmorph demo``: the built-in horse morphed with ARAP, frame files and a side-by-side GIF."""

import os
import time

from .build import compile_note, load_kernels
from .output import progress, say, span, write_morph_frames

DEMO_FILE_FRAMES = 8
DEMO_GIF_FRAMES = 16
DEMO_GIF_HEIGHT = 200
DEMO_GIF_NAME = "horse-morph.gif"
DEMO_FRAMES_DIR = "frames"


def demo_directory_ok(out):
    """True when ``out`` is missing, empty, or holds only an earlier demo's output."""
    from ..io.frames import existing_frames, leftover_temporary_frames

    if not os.path.exists(out):
        return True
    if not os.path.isdir(out):
        return False
    for name in os.listdir(out):
        full = os.path.join(out, name)
        if name == DEMO_GIF_NAME and os.path.isfile(full):
            continue
        if name == DEMO_FRAMES_DIR and os.path.isdir(full):
            if set(os.listdir(full)) <= set(existing_frames(full) + leftover_temporary_frames(full)):
                continue
        return False
    return True


def cmd_demo(args):
    """``warpmorph demo``: the built-in horse, frames and a GIF."""
    import numpy as np

    from ..arap import ARAPMorph
    from ..io import render
    from ..io.datasets import horse_pair
    from ..io.frames import prepare_directory
    from ..linear import LinearMorph
    from .render import MAX_PICTURE_PIXELS

    out = args.out
    pixels = args.gif_frames * 2 * 2.5 * DEMO_GIF_HEIGHT**2  # two panels up to 2.5 times as wide as high
    if pixels > MAX_PICTURE_PIXELS:
        raise ValueError(f"--gif-frames {args.gif_frames} is up to {pixels / 1e6:.0f} million pixels, more than the "
                         f"{MAX_PICTURE_PIXELS // 10**6} million render draws: use at most "
                         f"{int(MAX_PICTURE_PIXELS // (5 * DEMO_GIF_HEIGHT**2))} GIF frames")
    if not args.force and not demo_directory_ok(out):
        raise FileExistsError(
            f"{out} holds files that are not an earlier demo's output; pass --force or choose another --out"
        )
    frames_dir = os.path.join(out, DEMO_FRAMES_DIR)
    src, tgt, faces = horse_pair()
    compiled = load_kernels(args)
    t0 = time.perf_counter()
    arap = ARAPMorph(src, tgt, faces, device=args.device)
    setup = time.perf_counter() - t0
    prepare_directory(frames_dir, force=True)
    ts = np.linspace(0.0, 1.0, args.frames)
    paths, compute, write = write_morph_frames(arap, ts, faces, frames_dir, "obj", args)
    k = len(paths)

    gif_times = np.linspace(0.0, 1.0, args.gif_frames)
    t1 = time.perf_counter()
    frames = {"linear": LinearMorph(src, tgt, faces).batch(gif_times), "arap": arap.batch(gif_times)}
    gif_path = os.path.join(out, DEMO_GIF_NAME)
    bar = progress(len(gif_times), args, "drawing")
    try:
        size = render.write_gif(gif_path, frames, faces, gif_times, DEMO_GIF_HEIGHT, fps=10,
                                on_frame=lambda: bar.update(1))
    finally:
        bar.close()
    drawn = time.perf_counter() - t1

    say(args, f"horse gallop-0001 -> gallop-0012: {src.shape[0]} vertices, {faces.shape[0]} faces")
    say(args, f"frames: {k} OBJ files, {span(paths)}")
    say(args, f"gif:    {gif_path} ({args.gif_frames} frames, linear left, ARAP right, {size / 1024:.0f} KiB)")
    say(args, f"ARAP setup {setup:.2f} s (factorise once); one frame took {1e3 * compute / k:.1f} ms to compute "
              f"and {1e3 * write / k:.1f} ms to write; the GIF took {drawn:.1f} s to draw{compile_note(compiled)}")
    return 0
