"""PNG sequences, MP4 and GIF from float frames in [0, 1]. No learning."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from jaxtyping import Float
from PIL import Image


def to_uint8(images: Float[np.ndarray, "... 3"]) -> np.ndarray:
    return (np.clip(np.asarray(images, np.float32), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def write_png_sequence(images: Float[np.ndarray, "n h w 3"], folder: str | Path, prefix: str = "frame") -> list[Path]:
    """Numbered PNGs ``prefix_0000.png`` ... in ``folder`` (created). Frames of an earlier, longer sequence with the
    same prefix are removed, so the folder always holds exactly one sequence."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob(f"{prefix}_*.png"):
        suffix = old.stem[len(prefix) + 1 :]
        if suffix.isdigit() and int(suffix) >= len(images):
            old.unlink()
    paths = []
    for i, img in enumerate(to_uint8(images)):
        p = folder / f"{prefix}_{i:04d}.png"
        Image.fromarray(img).save(p)
        paths.append(p)
    return paths


def _even(images: np.ndarray) -> np.ndarray:
    """H.264 with yuv420p needs even sizes: pad by edge replication where needed."""
    h, w = images.shape[1:3]
    return np.pad(images, ((0, 0), (0, h % 2), (0, w % 2), (0, 0)), mode="edge")


def write_mp4(images: Float[np.ndarray, "n h w 3"], path: str | Path, fps: float = 20.0, upscale: int = 1) -> Path:
    """H.264 MP4 (yuv420p, plays everywhere) through imageio-ffmpeg's bundled ffmpeg. ``upscale`` repeats pixels
    (nearest) so that small textures are not blurred by the video codec."""
    import imageio.v3 as iio

    frames = to_uint8(images)
    if upscale > 1:
        frames = frames.repeat(upscale, axis=1).repeat(upscale, axis=2)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, _even(frames), plugin="FFMPEG", fps=fps, codec="libx264", quality=8, macro_block_size=1,
                pixelformat="yuv420p")
    return path


def write_gif(images: Float[np.ndarray, "n h w 3"], path: str | Path, fps: float = 20.0, upscale: int = 1) -> Path:
    frames = to_uint8(images)
    if upscale > 1:
        frames = frames.repeat(upscale, axis=1).repeat(upscale, axis=2)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pil = [Image.fromarray(f) for f in frames]
    pil[0].save(path, save_all=True, append_images=pil[1:], duration=max(1, round(1000 / fps)), loop=0)
    return path


def side_by_side(left: np.ndarray, right: np.ndarray, gap: int = 4) -> np.ndarray:
    """Two frame stacks next to each other (the smaller one upscaled by pixel repetition to the other's height)."""
    hl, hr = left.shape[1], right.shape[1]
    if hl < hr and hr % hl == 0:
        f = hr // hl
        left = left.repeat(f, axis=1).repeat(f, axis=2)
    elif hr < hl and hl % hr == 0:
        f = hl // hr
        right = right.repeat(f, axis=1).repeat(f, axis=2)
    n, h = left.shape[0], left.shape[1]
    sep = np.ones((n, h, gap, 3), np.float32)
    return np.concatenate([left, sep, right], axis=2)


def read_video_frames(path: str | Path) -> np.ndarray:
    """Frames of an MP4/GIF as uint8 (N, H, W, 3); used by tests and checks."""
    import imageio.v3 as iio

    return np.stack([np.asarray(f)[..., :3] for f in iio.imiter(Path(path))])
