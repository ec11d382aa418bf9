"""Drawing robots to RGB frames, and writing frames to MP4 or GIF.

Frames are uint8 arrays of shape (H, W, 3), drawn with Pillow: no display
and no OpenGL needed, so rendering works on a headless server.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

SKY = (245, 247, 250)
GROUND = (205, 190, 160)
GROUND_TICK = (150, 130, 100)
RIGID = (60, 60, 70)
FLEXIBLE = (140, 140, 150)
CENTRE = (0, 0, 0)


def muscle_colour(command: float, max_command: float = 0.2):
    """Red for a contracting muscle, blue for an extending one (paper, Fig. 1).

    :param command: the muscle's rest-length change, relative (negative = contracting).
    """
    x = float(np.clip(abs(command) / max_command, 0.0, 1.0))
    strong = (215, 40, 40) if command < 0 else (40, 80, 215)
    pale = (200, 200, 205)
    return tuple(int(p + (s - p) * x) for p, s in zip(pale, strong))


def draw_springs_2d(positions, springs, colours, widths, centre, *, width=640, height=400,
                    view_width=120.0, ground_height=0.12):
    """Draw a 2D mass-spring robot over a floor at y = 0, following ``centre``.

    :param positions: (N, 2) particle positions (m).
    :param springs: (S, 2) particle indices.
    :param colours: S RGB tuples.  :param widths: S line widths (px).
    :param centre: (2,) body centre; the camera follows its x.
    :returns: uint8 array (height, width, 3).
    """
    scale = width / view_width
    floor_px = height * (1.0 - ground_height)
    x0 = centre[0] - view_width / 2

    def to_px(p):
        return ((p[..., 0] - x0) * scale, floor_px - p[..., 1] * scale)

    img = Image.new("RGB", (width, height), SKY)
    draw = ImageDraw.Draw(img)
    draw.rectangle([0, floor_px, width, height], fill=GROUND)
    # ticks every 10 m so that motion is visible while the camera follows
    for tick in np.arange(np.floor(x0 / 10) * 10, x0 + view_width + 10, 10):
        tx = (tick - x0) * scale
        draw.line([tx, floor_px, tx, floor_px + 8], fill=GROUND_TICK, width=2)
    px, py = to_px(np.asarray(positions, dtype=float))
    finite = np.isfinite(px) & np.isfinite(py)
    for (a, b), colour, w in zip(springs, colours, widths):
        if finite[a] and finite[b]:
            draw.line([px[a], py[a], px[b], py[b]], fill=colour, width=int(w))
    cx, cy = to_px(np.asarray(centre, dtype=float))
    if np.isfinite(cx) and np.isfinite(cy):
        draw.ellipse([cx - 4, cy - 4, cx + 4, cy + 4], fill=CENTRE)
    return np.asarray(img, dtype=np.uint8)


def draw_voxels(centres, sizes, scales, *, width=640, height=400, view_width=0.16, follow=None,
                orientations=None):
    """Voxels as shaded cubes in a fixed isometric view over a floor grid.

    :param centres: (N, 3) voxel centres (m), z up.
    :param sizes: (N,) cube sides (m).
    :param scales: (N,) actuation relative to the voxel's size (0: at rest),
        coloured like muscles: red contracted, blue expanded.
    :param follow: (3,) point the view is centred on (default: the centroid).
    :param orientations: (N, 3, 3) rotation of each cube (default: axis-aligned); the faces
        turned towards the viewer are drawn, lit from above and from +x.
    """
    centres = np.asarray(centres, dtype=float)
    follow = centres.mean(axis=0) if follow is None else np.asarray(follow, dtype=float)
    ppm = width / view_width
    cos30, sin30 = np.cos(np.pi / 6), 0.5

    def to_px(p):
        p = np.asarray(p, dtype=float) - [follow[0], follow[1], 0.0]
        return (width / 2 + (p[..., 0] - p[..., 1]) * cos30 * ppm,
                height * 0.65 + ((p[..., 0] + p[..., 1]) * sin30 - p[..., 2]) * ppm)

    img = Image.new("RGB", (width, height), SKY)
    draw = ImageDraw.Draw(img)
    # floor grid every 1 cm around the robot, so that motion is visible
    step = 0.01
    span = np.arange(-0.2, 0.2 + step, step)
    gx, gy = np.floor(follow[0] / step) * step, np.floor(follow[1] / step) * step
    for d in span:
        a = to_px(np.array([[gx + d, gy - 0.2, 0.0], [gx + d, gy + 0.2, 0.0]]))
        b = to_px(np.array([[gx - 0.2, gy + d, 0.0], [gx + 0.2, gy + d, 0.0]]))
        draw.line([a[0][0], a[1][0], a[0][1], a[1][1]], fill=GROUND, width=1)
        draw.line([b[0][0], b[1][0], b[0][1], b[1][1]], fill=GROUND, width=1)
    finite = np.isfinite(centres).all(axis=1)
    if orientations is not None:
        finite &= np.isfinite(orientations).all(axis=(1, 2))
    toward_viewer = np.array([1.0, 1.0, 1.0]) / np.sqrt(3.0)       # the view looks along -(1, 1, 1)
    for i in np.argsort(centres.sum(axis=1)):        # far (small x + y + z) first
        if not finite[i]:
            continue
        base = np.array(muscle_colour(scales[i], 0.14))
        half = 0.5 * sizes[i]
        rotation = np.eye(3) if orientations is None else np.asarray(orientations[i], dtype=float)
        faces = []
        for axis in range(3):
            for sign in (1.0, -1.0):
                normal = sign * rotation[:, axis]
                if normal @ toward_viewer <= 0.0:
                    continue
                u, v = rotation[:, (axis + 1) % 3], rotation[:, (axis + 2) % 3]
                corners = [normal + a * u + b * v for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
                shade = min(1.0, 0.6 + 0.4 * max(normal[2], 0.0) + 0.18 * max(normal[0], 0.0))   # top, +x, +y
                faces.append((normal @ toward_viewer, corners, shade))
        for _, corners, shade in sorted(faces, key=lambda f: f[0]):      # the most facing last
            px, py = to_px(centres[i] + half * np.array(corners))
            colour = tuple(int(c) for c in base * shade)
            draw.polygon(list(zip(px, py)), fill=colour, outline=(40, 40, 50))
    return np.asarray(img, dtype=np.uint8)


STRIP_FRAMES = 6


def save_video(frames, path, fps: int = 20):
    """Write frames (a sequence of (H, W, 3) uint8 arrays) to ``path``.

    The format follows the suffix: ``.gif`` (Pillow), ``.mp4`` (imageio with
    its bundled ffmpeg) or ``.png``, a film strip of :data:`STRIP_FRAMES` frames
    side by side.  Returns the path.
    """
    path = Path(path)
    frames = [np.asarray(f, dtype=np.uint8) for f in frames]
    if not frames:
        raise ValueError("no frames to write")
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        images = [Image.fromarray(f) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:],
                       duration=int(round(1000 / fps)), loop=0)
    elif suffix == ".mp4":
        import imageio.v2 as imageio

        tmp = path.with_name(path.name + ".part.mp4")
        with imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7,
                                macro_block_size=8, ffmpeg_log_level="error") as writer:
            for f in frames:
                writer.append_data(f)
        os.replace(tmp, path)
    elif suffix == ".png":                 # a film strip: the first, last and evenly spaced frames between
        picks = np.linspace(0, len(frames) - 1, min(STRIP_FRAMES, len(frames))).round().astype(int)
        Image.fromarray(np.concatenate([frames[k] for k in picks], axis=1)).save(path)
    else:
        raise ValueError(f"unknown video format {suffix!r}: use .mp4, .gif or .png (a film strip)")
    return path


def record_gait(genotype, path, *, morphology=None, seed: int = 0, env_id="DevoEvo/StarfishGait-v0",
                fps: int = 20, **make_kwargs):
    """Simulate one gait episode and write it as a video.

    :param genotype: the normalised genotype (the env's action).
    :param path: ``.mp4``, ``.gif`` or ``.png`` (a film strip).
    :returns: the step's ``info`` (distance, revolutions, rolled, ...).
    """
    import gymnasium as gym

    env = gym.make(env_id, render_mode="rgb_array", **make_kwargs)
    try:
        if morphology is not None:
            env.unwrapped.set_morphology(morphology)
        env.unwrapped.keep_frames = True
        env.reset(seed=seed)
        _, _, _, _, info = env.step(np.asarray(genotype, dtype=np.float32))
        save_video(env.unwrapped.episode_frames, path, fps=fps)
    finally:
        env.close()
    return info
