"""PNG sequences, MP4 and GIF from float frames in [0, 1]. No learning."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from jaxtyping import Float
from PIL import Image

VIDEO_MIN_SIZE = 256  # small textures are shown at least this large in videos and GIFs


def to_uint8(images: Float[np.ndarray, "... 3"]) -> np.ndarray:
    return (np.clip(np.asarray(images, np.float32), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def video_upscale(size: int) -> int:
    """The pixel-repetition factor that shows a ``size`` texture at least ``VIDEO_MIN_SIZE`` large."""
    return max(1, VIDEO_MIN_SIZE // size)


def _repeat(frames: np.ndarray, k: int) -> np.ndarray:
    """Nearest (pixel-repetition) upscaling by ``k`` of (N, H, W, C) frames."""
    return frames.repeat(k, axis=1).repeat(k, axis=2) if k > 1 else frames


def write_png_sequence(images: Float[np.ndarray, "n h w 3"], paths: Sequence[str | Path]) -> list[Path]:
    """One PNG per frame, at ``paths`` (e.g. claimed from an :class:`export.outdir.OutputFolder`)."""
    if len(paths) != len(images):
        raise ValueError(f"{len(images)} frames for {len(paths)} file names")
    out = []
    for img, p in zip(to_uint8(images), paths):
        p = Path(p)
        p.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(img).save(p)
        out.append(p)
    return out


def _even(images: np.ndarray) -> np.ndarray:
    """H.264 with yuv420p needs even sizes: pad by edge replication where needed."""
    h, w = images.shape[1:3]
    return np.pad(images, ((0, 0), (0, h % 2), (0, w % 2), (0, 0)), mode="edge")


def write_mp4(images: Float[np.ndarray, "n h w 3"], path: str | Path, fps: float = 20.0, upscale: int = 1) -> Path:
    """H.264 MP4 (yuv420p, plays everywhere) through imageio-ffmpeg's bundled ffmpeg, fed raw frames on stdin.
    ``upscale`` repeats pixels (nearest) so that small textures are not blurred by the video codec.

    ffmpeg is started with ``start_new_session`` (so Ctrl-C reaches only ndae, which stops cleanly) and no
    ``preexec_fn``: Python code run between fork and exec in a multithreaded process (JAX's) can deadlock, which is
    what imageio's own writer does and JAX warns about."""
    import subprocess

    import imageio_ffmpeg

    frames = _even(_repeat(to_uint8(images), upscale))
    n, h, w, _ = frames.shape
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cmd = [
        imageio_ffmpeg.get_ffmpeg_exe(),
        "-y",
        "-loglevel",
        "error",
        "-f",
        "rawvideo",
        "-pix_fmt",
        "rgb24",
        "-s",
        f"{w}x{h}",
        "-r",
        f"{fps:g}",
        "-i",
        "-",
        "-an",
        "-c:v",
        "libx264",
        "-pix_fmt",
        "yuv420p",
        "-crf",
        "17",
        "-preset",
        "medium",
        str(path),
    ]
    proc = subprocess.run(
        cmd,
        input=np.ascontiguousarray(frames).tobytes(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
        check=False,
    )
    if proc.returncode != 0:
        detail = proc.stderr.decode(errors="replace").strip().splitlines()
        raise OSError(f"{path}: ffmpeg could not write the video ({detail[-1] if detail else proc.returncode})")
    return path


def write_gif(images: Float[np.ndarray, "n h w 3"], path: str | Path, fps: float = 20.0, upscale: int = 1) -> Path:
    frames = _repeat(to_uint8(images), upscale)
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
    """Frames of an MP4/GIF as uint8 (N, H, W, 3); used by tests and checks. GIFs through Pillow, videos through the
    bundled ffmpeg started as :func:`write_mp4` starts it (no Python code between fork and exec)."""
    import re
    import subprocess

    import imageio_ffmpeg
    from PIL import ImageSequence

    path = Path(path)
    if path.suffix.lower() == ".gif":
        with Image.open(path) as im:
            return np.stack([np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)])
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(path), "-f", "rawvideo", "-pix_fmt", "rgb24", "-"]
    proc = subprocess.run(cmd, capture_output=True, start_new_session=True, check=False)
    size = re.search(rb"Video: .*?, (\d+)x(\d+)", proc.stderr)
    if proc.returncode != 0 or size is None:
        raise OSError(f"{path}: ffmpeg could not read the video")
    w, h = int(size.group(1)), int(size.group(2))
    n = len(proc.stdout) // (w * h * 3) if w * h else 0
    return np.frombuffer(proc.stdout, np.uint8)[: n * w * h * 3].reshape(n, h, w, 3)
