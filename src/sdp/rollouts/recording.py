"""Pictures and rollout recordings: task pictures for the docs, GIFs, PNG strips and captioned MP4s of episodes
(Pillow; MP4 through imageio and its ffmpeg backend, imageio-ffmpeg)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sdp.experts import make_expert

__all__ = ["save_gif", "save_strip", "save_mp4", "caption_frames", "video_caption", "CAPTION_BAND", "task_picture"]

CAPTION_BAND = 24  # pixels: the least height of the caption band under each frame
MACRO_BLOCK = 16  # pixels: MP4 frames are padded to multiples of this (the codec's block size)


def save_gif(frames: Sequence[np.ndarray], path: str | Path, fps: float = 10.0) -> Path:
    """Write ``frames`` (each ``(H, W, 3)`` uint8) as an animated GIF at ``fps`` frames per second."""
    from PIL import Image

    if not frames:
        raise ValueError("no frames to write")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(round(1000 / fps)), loop=0)
    return path


def save_strip(frames: Sequence[np.ndarray], path: str | Path, n: int = 6) -> Path:
    """Write ``n`` evenly spaced frames side by side as one PNG."""
    from PIL import Image

    if not frames:
        raise ValueError("no frames to write")
    idx = np.linspace(0, len(frames) - 1, min(n, len(frames))).round().astype(int)
    strip = np.concatenate([np.asarray(frames[i], dtype=np.uint8) for i in idx], axis=1)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(strip).save(path)
    return path


def caption_frames(frames: Sequence[np.ndarray], text: str, colour: tuple[int, int, int] = (255, 255, 255),
                   background: tuple[int, int, int] = (24, 24, 24)) -> list[np.ndarray]:
    """``frames`` (each ``(H, W, 3)`` uint8) with a caption band below: ``text`` in ``colour`` (Pillow's default font)
    on ``background``. The band is at least :data:`CAPTION_BAND` pixels high and makes the height a multiple of 16;
    the width is padded with ``background`` to a multiple of 16 (the MP4 codec's block size). Returns new arrays
    ``(H', W', 3)``, every frame the same size."""
    from PIL import Image, ImageDraw, ImageFont

    if not frames:
        raise ValueError("no frames to caption")
    try:
        font = ImageFont.load_default(size=14)  # Pillow >= 10.1: the default font, scalable
    except (TypeError, OSError):
        font = ImageFont.load_default()
    h, w = np.asarray(frames[0]).shape[:2]
    H = -(-(h + CAPTION_BAND) // MACRO_BLOCK) * MACRO_BLOCK
    W = -(-w // MACRO_BLOCK) * MACRO_BLOCK
    band = Image.new("RGB", (W, H - h), background)
    ImageDraw.Draw(band).text((6, (H - h) // 2), text, fill=tuple(colour), font=font, anchor="lm")
    band = np.asarray(band)
    out = []
    for f in frames:
        f = np.asarray(f, dtype=np.uint8)
        if f.shape[:2] != (h, w):
            raise ValueError(f"frames differ in size: {f.shape[:2]} and {(h, w)}")
        canvas = np.empty((H, W, 3), dtype=np.uint8)
        canvas[:] = background
        canvas[:h, :w] = f[..., :3]
        canvas[h:] = band
        out.append(canvas)
    return out


def save_mp4(frames: Sequence[np.ndarray], path: str | Path, fps: float = 10.0) -> Path:
    """Write ``frames`` (each ``(H, W, 3)`` uint8, one size; H and W multiples of 16, as :func:`caption_frames`
    makes them) as an H.264 MP4 at ``fps`` frames per second (imageio with imageio-ffmpeg). Written to a temporary
    file first and renamed, so a kill never leaves half a video."""
    import os

    import imageio.v2 as imageio

    if not frames:
        raise ValueError("no frames to write")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        with imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264", macro_block_size=MACRO_BLOCK,
                                pixelformat="yuv420p", ffmpeg_log_level="error") as writer:
            for f in frames:
                writer.append_data(np.asarray(f, dtype=np.uint8))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def video_caption(task: str, tilt_level: float, tilt_deg: float | None, success: bool, episode: int | None = None
                  ) -> str:
    """The caption of an episode video: task, episode, tilt level and the episode's drawn table tilt (degrees, when
    known), and ``SUCCESS`` or ``FAILURE``."""
    parts = [task] + ([f"ep {episode}"] if episode is not None else []) + [f"tilt level {float(tilt_level):g} deg"]
    if tilt_deg is not None:
        parts.append(f"table {float(tilt_deg):+.1f} deg")
    return "  |  ".join(parts + ["SUCCESS" if success else "FAILURE"])


def task_picture(task: str, out_dir: str | Path, tilt_deg: float = 30.0, seed: int = 1) -> Path:
    """``out_dir/<task>.png``: the overview camera at the start, half-way and at the end of an expert episode, and the
    point cloud of the half-way step (a 2 x 2 panel). The episode is the first from ``seed`` on whose table is tilted
    by at least 60 % of ``tilt_deg`` (so that the picture shows a tilt)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sdp.envs import make_env, task_info

    env = make_env(task, tilt_deg, render_mode="rgb_array", render_size=(480, 360))
    try:
        for s in range(seed, seed + 100):
            obs, info = env.reset(seed=s)
            if abs(info["tilt_deg"]) >= 0.6 * tilt_deg:
                break
        expert = make_expert(env)
        frames, clouds = [env.render()], [obs["point_cloud"]]
        for _ in range(env.max_episode_steps):
            obs, _, term, trunc, info = env.step(expert.act())
            frames.append(env.render())
            clouds.append(obs["point_cloud"])
            if term or trunc:
                break
        mid = len(frames) // 2
        tilt = env.episode["tilt_deg"]
    finally:
        env.close()
    fig = plt.figure(figsize=(10, 7.6))
    for k, (i, title) in enumerate([(0, "start"), (mid, "mid-episode"), (len(frames) - 1, "end")]):
        ax = fig.add_subplot(2, 2, k + 1)
        ax.imshow(frames[i])
        ax.set_title(title, fontsize=10)
        ax.axis("off")
    pc = clouds[mid]
    ax = fig.add_subplot(2, 2, 4, projection="3d")
    ax.scatter(pc[:, 0], pc[:, 1], pc[:, 2], c=np.clip(pc[:, 3:], 0, 1), s=1.5, depthshade=False)
    c = pc[:, :3].mean(axis=0)
    r = 0.25
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.set_title(f"point cloud (N = {len(pc)}, world frame, m)", fontsize=10)
    info = task_info(task)
    fig.suptitle(f"{task}: {info['summary']}\n(table tilted {tilt:+.1f} deg; tilt level {tilt_deg:g}; seed {s})",
                 fontsize=11)
    fig.tight_layout()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{task}.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
