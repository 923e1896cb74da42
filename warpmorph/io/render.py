"""Headless pictures of morphs: a small numpy z-buffer rasteriser with flat
Lambert shading, drawn into Pillow images; side-by-side GIFs and PNG strips.

No window, no OpenGL, no matplotlib: triangles are scan-converted in numpy
(pixel centres inside each projected triangle, nearest depth wins) at twice
the output resolution and box-filtered down for smooth edges. The camera is
orthographic and fitted once to every frame of every method, so the meshes
keep their size and place from frame to frame and panel to panel.
"""

import io
from typing import NamedTuple

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .frames import atomic_write_bytes

#: Mesh colours per method (RGB in [0, 1]); other names get ``DEFAULT_COLOR``.
METHOD_COLORS = {"linear": (0.42, 0.60, 0.86), "arap": (0.95, 0.58, 0.28)}
DEFAULT_COLOR = (0.7, 0.7, 0.7)
BACKGROUND = (250, 250, 250)
TEXT = (40, 40, 40)
SUPERSAMPLE = 2
_AXES = {"x": 0, "y": 1, "z": 2}
_MAX_SAMPLES = 1 << 21  # candidate pixels rasterised per chunk


class Camera(NamedTuple):
    """An orthographic camera.

    Attributes
    ----------
    right, up, toward : (3,) float64, orthonormal world directions: screen x,
        screen y, and from the scene towards the viewer
    center : (2,) float64, the point (in right/up coordinates, world units)
        that lands in the middle of the image
    scale : float, pixels per world unit
    width, height : int, image size in pixels
    """

    right: np.ndarray
    up: np.ndarray
    toward: np.ndarray
    center: np.ndarray
    scale: float
    width: int
    height: int

    def project(self, points, supersample=1):
        """Pixel coordinates and depth of points.

        Parameters
        ----------
        points : (n, 3) array_like, world positions
        supersample : int, pixels per output pixel along each axis

        Returns
        -------
        xy : (n, 2) float64, pixel coordinates (x to the right, y down, origin
            at the top-left corner of the image, pixel centres at +0.5)
        depth : (n,) float64, world units along ``toward`` (larger is nearer)
        """
        p = np.asarray(points, dtype=np.float64)
        s = self.scale * supersample
        x = (p @ self.right - self.center[0]) * s + 0.5 * self.width * supersample
        y = 0.5 * self.height * supersample - (p @ self.up - self.center[1]) * s
        return np.column_stack([x, y]), p @ self.toward


def parse_axis(name):
    """Unit vector for "x", "-y", "+z", ...; ValueError otherwise."""
    text = str(name).strip().lower()
    sign = -1.0 if text.startswith("-") else 1.0
    key = text.lstrip("+-")
    if key not in _AXES:
        raise ValueError(f"up must be one of x, y, z, -x, -y, -z, got {name!r}")
    v = np.zeros(3)
    v[_AXES[key]] = sign
    return v


def view_basis(points, up="y", azimuth=30.0, elevation=12.0):
    """Camera directions that show a mesh broadside.

    The view looks along whichever of the two axes other than ``up`` the
    points are thinner in (so the silhouette is as large as it can be),
    then turns by ``azimuth`` about ``up`` and tilts down by ``elevation``.

    Parameters
    ----------
    points : (n, 3) or (k, n, 3) array_like, world positions
    up : "x", "y", "z", optionally signed ("-z"), the world direction drawn upwards
    azimuth, elevation : float, degrees

    Returns
    -------
    right, up, toward : (3,) float64 each, orthonormal, right = up x toward
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    up_v = parse_axis(up)
    extent = p.max(axis=0) - p.min(axis=0)
    others = [i for i in range(3) if up_v[i] == 0]
    thin = min(others, key=lambda i: (extent[i], i))
    toward = np.zeros(3)
    toward[thin] = 1.0
    a, e = np.radians(azimuth), np.radians(elevation)
    side = np.cross(up_v, toward)
    toward = np.cos(a) * toward + np.sin(a) * side
    toward = np.cos(e) * toward + np.sin(e) * up_v
    toward /= np.linalg.norm(toward)
    right = np.cross(up_v, toward)
    right /= np.linalg.norm(right)
    screen_up = np.cross(toward, right)
    return right, screen_up, toward


def fit_camera(point_sets, height=320, up="y", azimuth=30.0, elevation=12.0, margin=0.05, width=None):
    """An orthographic camera that frames every given point.

    Parameters
    ----------
    point_sets : sequence of (..., 3) array_like, e.g. all frames of all
        methods; the first decides the view direction (see :func:`view_basis`)
    height : int, image height in pixels
    up, azimuth, elevation : see :func:`view_basis`
    margin : float, free border as a fraction of the image size on each side
    width : int or None, image width; None: from the points' aspect ratio,
        between 0.6 and 2.5 times ``height``

    Returns
    -------
    Camera
    """
    height = int(height)
    if height < 16:
        raise ValueError(f"image height must be at least 16 pixels, got {height}")
    first = np.asarray(point_sets[0], dtype=np.float64)
    right, screen_up, toward = view_basis(first, up, azimuth, elevation)
    lo = np.full(2, np.inf)
    hi = np.full(2, -np.inf)
    for pts in point_sets:
        p = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
        uv = np.column_stack([p @ right, p @ screen_up])
        lo = np.minimum(lo, uv.min(axis=0))
        hi = np.maximum(hi, uv.max(axis=0))
    size = np.maximum(hi - lo, 1e-12 * max(1.0, float(np.abs(np.r_[lo, hi]).max())))
    if width is None:
        width = int(round(height * float(np.clip(size[0] / size[1], 0.6, 2.5))))
    width = int(width)
    usable = 1.0 - 2.0 * margin
    scale = float(min(width * usable / size[0], height * usable / size[1]))
    return Camera(right, screen_up, toward, (lo + hi) / 2, scale, width, height)


def face_shades(points, faces, camera, color):
    """Flat Lambert shading per face, two-sided.

    A key light from the upper left of the viewer and a weaker light from the
    viewer; ambient 0.2.

    Parameters
    ----------
    points : (n, 3) array_like
    faces : (f, 3) array_like of int
    camera : Camera
    color : (3,) RGB in [0, 1]

    Returns
    -------
    (f, 3) uint8 RGB
    """
    p = np.asarray(points, dtype=np.float64)
    a, b, c = p[faces[:, 0]], p[faces[:, 1]], p[faces[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    key = -0.45 * camera.right + 0.65 * camera.up + 0.6 * camera.toward
    key /= np.linalg.norm(key)
    light = 0.2 + 0.6 * np.abs(n @ key) + 0.25 * np.abs(n @ camera.toward)
    rgb = np.clip(light[:, None] * np.asarray(color, dtype=np.float64)[None], 0.0, 1.0)
    return np.round(255 * rgb).astype(np.uint8)


def rasterize(xy, depth, faces, face_rgb, width, height, background=BACKGROUND):
    """Scan-convert triangles with a depth buffer.

    Parameters
    ----------
    xy : (n, 2) float, pixel coordinates of the vertices (pixel centres at +0.5)
    depth : (n,) float, larger is nearer the viewer
    faces : (f, 3) int
    face_rgb : (f, 3) uint8, one colour per face
    width, height : int, image size in pixels
    background : (3,) uint8-like RGB

    Returns
    -------
    (height, width, 3) uint8 image, row 0 at the top
    """
    xy = np.asarray(xy, dtype=np.float64)
    depth = np.asarray(depth, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    image = np.empty((height * width, 3), dtype=np.uint8)
    image[:] = np.asarray(background, dtype=np.uint8)

    tri = xy[faces]  # (f, 3, 2)
    x0, y0 = tri[:, 0, 0], tri[:, 0, 1]
    x1, y1 = tri[:, 1, 0], tri[:, 1, 1]
    x2, y2 = tri[:, 2, 0], tri[:, 2, 1]
    area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    ix0 = np.maximum(np.ceil(tri[:, :, 0].min(axis=1) - 0.5), 0).astype(np.int64)
    ix1 = np.minimum(np.floor(tri[:, :, 0].max(axis=1) - 0.5), width - 1).astype(np.int64)
    iy0 = np.maximum(np.ceil(tri[:, :, 1].min(axis=1) - 0.5), 0).astype(np.int64)
    iy1 = np.minimum(np.floor(tri[:, :, 1].max(axis=1) - 0.5), height - 1).astype(np.int64)
    nx = np.maximum(ix1 - ix0 + 1, 0)
    ny = np.maximum(iy1 - iy0 + 1, 0)
    live = np.flatnonzero((nx > 0) & (ny > 0) & (np.abs(area) > 1e-12))
    if live.size == 0:
        return image.reshape(height, width, 3)
    counts = nx[live] * ny[live]
    ends = np.cumsum(counts)

    pixels, depths, owners = [], [], []
    begin = 0
    while begin < live.size:
        base = ends[begin - 1] if begin else 0
        stop = max(begin + 1, int(np.searchsorted(ends, base + _MAX_SAMPLES, side="right")))
        j = live[begin:stop]
        cnt = counts[begin:stop]
        owner = np.repeat(np.arange(j.size), cnt)
        offset = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        w = nx[j][owner]
        px = ix0[j][owner] + offset % w
        py = iy0[j][owner] + offset // w
        cx, cy = px + 0.5, py + 0.5
        fj = j[owner]
        inv = 1.0 / area[fj]
        # barycentric weights from edge functions
        b0 = ((x1[fj] - cx) * (y2[fj] - cy) - (x2[fj] - cx) * (y1[fj] - cy)) * inv
        b1 = ((x2[fj] - cx) * (y0[fj] - cy) - (x0[fj] - cx) * (y2[fj] - cy)) * inv
        b2 = 1.0 - b0 - b1
        inside = (b0 >= -1e-9) & (b1 >= -1e-9) & (b2 >= -1e-9)
        zf = depth[faces[fj]]
        z = b0 * zf[:, 0] + b1 * zf[:, 1] + b2 * zf[:, 2]
        pixels.append((py * width + px)[inside])
        depths.append(z[inside])
        owners.append(fj[inside])
        begin = stop

    pix = np.concatenate(pixels)
    z = np.concatenate(depths)
    own = np.concatenate(owners)
    if pix.size:
        order = np.lexsort((-z, pix))  # by pixel, nearest first
        pix, own = pix[order], own[order]
        first = np.ones(pix.size, dtype=bool)
        first[1:] = pix[1:] != pix[:-1]
        image[pix[first]] = np.asarray(face_rgb, dtype=np.uint8)[own[first]]
    return image.reshape(height, width, 3)


def render_mesh(points, faces, camera, color=DEFAULT_COLOR, supersample=SUPERSAMPLE, background=BACKGROUND):
    """One shaded view of a mesh.

    Parameters
    ----------
    points : (n, 3) array_like, vertex positions
    faces : (f, 3) array_like of int
    camera : Camera
    color : (3,) RGB in [0, 1]
    supersample : int, rasterise this many times larger, then box-filter down

    Returns
    -------
    PIL.Image.Image, RGB, ``camera.width x camera.height``
    """
    faces = np.asarray(faces, dtype=np.int64)
    s = int(supersample)
    xy, depth = camera.project(points, s)
    pixels = rasterize(xy, depth, faces, face_shades(points, faces, camera, color),
                       camera.width * s, camera.height * s, background)
    image = Image.fromarray(pixels, "RGB")
    if s > 1:
        image = image.resize((camera.width, camera.height), Image.Resampling.BOX)
    return image


def _font(size):
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError, ImportError):  # older Pillow or no FreeType
        return ImageFont.load_default()


def _text_size(draw, text, font):
    left, top, right, bottom = draw.textbbox((0, 0), text, font=font)
    return right - left, bottom - top


def _centered(draw, box, text, font):
    x0, y0, x1, y1 = box
    w, h = _text_size(draw, text, font)
    draw.text((x0 + (x1 - x0 - w) / 2, y0 + (y1 - y0 - h) / 2 - 1), text, fill=TEXT, font=font)


def format_time(t):
    """``t = 0.25`` style label."""
    return f"t = {float(t):.3g}"


def _color(name):
    return METHOD_COLORS.get(name.lower(), DEFAULT_COLOR)


def _label(name):
    return "ARAP" if name.lower() == "arap" else name


def side_by_side_frames(frames, faces, times, height=320, up="y", azimuth=30.0, elevation=12.0, on_frame=None):
    """Images that show several methods side by side, one image per time.

    Parameters
    ----------
    frames : dict name -> (k, n, 3) array_like, the frames of each method
        (e.g. ``{"linear": ..., "arap": ...}``), all at ``times``
    faces : (f, 3) array_like of int
    times : (k,) float, for the labels
    height : int, panel height in pixels
    up, azimuth, elevation : camera, see :func:`view_basis`
    on_frame : callable() or None, called after each image is drawn (progress)

    Returns
    -------
    list of k PIL RGB images, all the same size
    """
    names = list(frames)
    stacks = [np.asarray(frames[name], dtype=np.float64) for name in names]
    camera = fit_camera(stacks, height, up, azimuth, elevation)
    font = _font(max(11, height // 18))
    header = max(18, height // 12)
    gap = 4
    width = len(names) * camera.width + (len(names) - 1) * gap
    images = []
    for i, t in enumerate(times):
        canvas = Image.new("RGB", (width, camera.height + 2 * header), BACKGROUND)
        draw = ImageDraw.Draw(canvas)
        for m, (name, stack) in enumerate(zip(names, stacks)):
            x = m * (camera.width + gap)
            canvas.paste(render_mesh(stack[i], faces, camera, _color(name)), (x, header))
            _centered(draw, (x, 0, x + camera.width, header), _label(name), font)
            if m:
                draw.line([(x - gap // 2, header), (x - gap // 2, header + camera.height)], fill=(215, 215, 215))
        _centered(draw, (0, header + camera.height, width, canvas.height), format_time(t), font)
        images.append(canvas)
        if on_frame is not None:
            on_frame()
    return images


#: A GIF frame lasts a whole number of centiseconds, 1 to 65535 (16 bits).
GIF_FPS_RANGE = (100.0 / 65535, 100.0)


def check_gif_fps(fps):
    """``fps`` as float if a GIF can play it: each frame 0.01 s to 655.35 s (ValueError otherwise)."""
    value = float(fps)
    low, high = GIF_FPS_RANGE
    if not (low <= value <= high):
        raise ValueError(f"a GIF frame lasts 0.01 s to 655.35 s, so fps must be between {low:.4g} and {high:g}; "
                         f"got {value:g}")
    return value


def encode_gif(images, fps=12):
    """GIF bytes of an animation that loops forever, one shared palette.

    Parameters
    ----------
    images : list of PIL RGB images, same size, one per frame (all kept)
    fps : float, frames per second

    Returns
    -------
    bytes
    """
    if not images:
        raise ValueError("no frames to write")
    check_gif_fps(fps)
    # one palette from the first, middle and last frames, so colours do not flicker
    picks = [images[0], images[len(images) // 2], images[-1]]
    w, h = images[0].size
    sheet = Image.new("RGB", (w, h * len(picks)))
    for k, im in enumerate(picks):
        sheet.paste(im, (0, k * h))
    palette = sheet.quantize(colors=255, method=Image.Quantize.MEDIANCUT)
    frames = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
    buf = io.BytesIO()
    frames[0].save(buf, format="GIF", save_all=True, append_images=frames[1:],
                   duration=max(20, int(round(1000.0 / fps))), loop=0)
    return buf.getvalue()


def strip_image(frames, faces, times, height=240, up="y", azimuth=30.0, elevation=12.0):
    """One picture: a row per method, a column per time.

    Parameters
    ----------
    frames : dict name -> (k, n, 3) array_like, as in :func:`side_by_side_frames`
    faces : (f, 3) array_like of int
    times : (k,) float, the column labels
    height : int, height of one cell in pixels
    up, azimuth, elevation : camera, see :func:`view_basis`

    Returns
    -------
    PIL RGB image
    """
    names = list(frames)
    stacks = [np.asarray(frames[name], dtype=np.float64) for name in names]
    camera = fit_camera(stacks, height, up, azimuth, elevation)
    font = _font(max(11, height // 14))
    probe = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    left = 12 + max(_text_size(probe, _label(n), font)[0] for n in names)
    header = max(18, height // 9)
    cols = len(times)
    canvas = Image.new("RGB", (left + cols * camera.width, header + len(names) * camera.height), BACKGROUND)
    draw = ImageDraw.Draw(canvas)
    for c, t in enumerate(times):
        _centered(draw, (left + c * camera.width, 0, left + (c + 1) * camera.width, header), format_time(t), font)
    for r, (name, stack) in enumerate(zip(names, stacks)):
        y = header + r * camera.height
        _centered(draw, (0, y, left, y + camera.height), _label(name), font)
        for c in range(cols):
            canvas.paste(render_mesh(stack[c], faces, camera, _color(name)), (left + c * camera.width, y))
        if r:
            draw.line([(left, y), (canvas.width, y)], fill=(215, 215, 215))
    return canvas


def write_gif(path, frames, faces, times, height=320, fps=12, on_frame=None, **camera):
    """Write a side-by-side GIF (see :func:`side_by_side_frames`) atomically. Returns its size in bytes."""
    data = encode_gif(side_by_side_frames(frames, faces, times, height, on_frame=on_frame, **camera), fps)
    atomic_write_bytes(path, data)
    return len(data)


def write_strip(path, frames, faces, times, height=240, **camera):
    """Write a PNG strip (see :func:`strip_image`) atomically. Returns its size in bytes."""
    buf = io.BytesIO()
    strip_image(frames, faces, times, height, **camera).save(buf, format="PNG", optimize=True)
    atomic_write_bytes(path, buf.getvalue())
    return len(buf.getvalue())
