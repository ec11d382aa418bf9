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


def save_video(frames, path, fps: int = 20):
    """Write frames (a sequence of (H, W, 3) uint8 arrays) to ``path``.

    The format follows the suffix: ``.gif`` (Pillow) or ``.mp4`` (imageio with
    its bundled ffmpeg).  Returns the path.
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
    else:
        raise ValueError(f"unknown video format {suffix!r}: use .mp4 or .gif")
    return path


def record_gait(genotype, path, *, morphology=None, seed: int = 0, env_id="DevoEvo/StarfishGait-v0",
                fps: int = 20, **make_kwargs):
    """Simulate one gait episode and write it as a video.

    :param genotype: the normalised genotype (the env's action).
    :param path: ``.mp4`` or ``.gif``.
    :returns: the step's ``info`` (distance, revolutions, rolled, ...).
    """
    import gymnasium as gym

    env = gym.make(env_id, render_mode="rgb_array", **make_kwargs)
    try:
        if morphology is not None:
            env.unwrapped.set_morphology(morphology)
        env.reset(seed=seed)
        _, _, _, _, info = env.step(np.asarray(genotype, dtype=np.float32))
        save_video(env.unwrapped.episode_frames, path, fps=fps)
    finally:
        env.close()
    return info
