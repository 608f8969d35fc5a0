"""Exemplar loading: a time-lapse (GIF, animated WebP, MP4 or a folder of frames) -> square float frames + times.

Every failure is an :class:`ExemplarError` whose message is one line naming the file and what is wrong.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from pathlib import Path

import numpy as np
from jaxtyping import Float
from PIL import Image, ImageSequence, UnidentifiedImageError

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".exr"}
VIDEO_SUFFIXES = {".mp4", ".mov", ".m4v", ".webm", ".mkv", ".avi"}
ANIMATION_SUFFIXES = {".gif", ".webp", ".png", ".apng"}
TIMESTAMP_FILES = ("timestamps.txt", "times.txt")
MAX_FRAMES = 100  # frames an exemplar is resampled to at most (the paper's, and every preset's)


class ExemplarError(ValueError):
    """A bad exemplar input; the message is a single line that names the file."""


@dataclasses.dataclass(frozen=True)
class Exemplar:
    """Frames in [0, 1], shape (N, S, S, 3), with their times mapped onto [t_start, t_end]."""

    frames: Float[np.ndarray, "n s s 3"]
    times: Float[np.ndarray, " n"]
    source: str

    @property
    def size(self) -> int:
        return int(self.frames.shape[1])

    def index_at(self, t: float | np.ndarray) -> np.ndarray | np.integer:
        """The frame that supervises time t: the last frame whose time is <= t (clamped).

        For evenly spaced frames this is clamp(floor(t / dt), 0, N - 1)."""
        idx = np.searchsorted(self.times, np.asarray(t) + 1e-9, side="right") - 1
        return np.clip(idx, 0, len(self.times) - 1)


def _to_float_rgb(img: Image.Image | np.ndarray, where: str) -> np.ndarray:
    """Any PIL image / array (grey, grey+alpha, RGB, RGBA, palette, 8/16-bit, float) -> float32 RGB in [0, 1]."""
    if isinstance(img, Image.Image):
        if img.mode == "P" or img.mode == "PA":
            img = img.convert("RGBA")
        if img.mode in ("I;16", "I;16B", "I;16L", "I"):
            arr = np.asarray(img, dtype=np.float64)
            scale = 65535.0 if img.mode.startswith("I;16") or arr.max() > 255 else 255.0
            arr = arr / scale
        elif img.mode == "F":
            arr = np.asarray(img, dtype=np.float64)
        else:
            if img.mode not in ("L", "LA", "RGB", "RGBA"):
                img = img.convert("RGBA" if "A" in img.mode else "RGB")
            arr = np.asarray(img, dtype=np.float64) / 255.0
    else:
        arr = np.asarray(img)
        if arr.dtype == np.uint8:
            arr = arr / 255.0
        elif arr.dtype == np.uint16:
            arr = arr / 65535.0
        else:
            arr = arr.astype(np.float64)
    if arr.ndim == 2:
        arr = arr[..., None]
    if arr.ndim != 3 or arr.shape[-1] not in (1, 2, 3, 4):
        raise ExemplarError(f"{where}: unsupported image shape {arr.shape}")
    c = arr.shape[-1]
    if c in (2, 4):  # composite straight alpha over black: the visible colour
        arr = arr[..., :-1] * arr[..., -1:]
    if arr.shape[-1] == 1:
        arr = np.repeat(arr, 3, axis=-1)
    if not np.all(np.isfinite(arr)):
        raise ExemplarError(f"{where}: contains NaN or infinite values")
    return np.clip(arr, 0.0, 1.0).astype(np.float32)


def _read_exr(path: Path) -> np.ndarray:
    import OpenEXR

    try:
        with OpenEXR.File(str(path)) as f:
            channels = f.channels()
            if "RGB" in channels:
                arr = np.asarray(channels["RGB"].pixels)
            elif "RGBA" in channels:
                arr = np.asarray(channels["RGBA"].pixels)
            elif all(k in channels for k in "RGB"):
                arr = np.stack([channels[k].pixels for k in "RGB"], axis=-1)
            elif "Y" in channels:
                arr = np.asarray(channels["Y"].pixels)
            else:
                raise ExemplarError(f"{path}: EXR has no RGB or Y channels (found {sorted(channels)})")
    except ExemplarError:
        raise
    except Exception as e:  # OpenEXR raises bare exceptions for unreadable files
        raise ExemplarError(f"{path}: cannot read EXR ({e})") from None
    return arr.astype(np.float32)


def read_image(path: Path) -> np.ndarray:
    if path.suffix.lower() == ".exr":
        return _to_float_rgb(_read_exr(path), str(path))
    try:
        with Image.open(path) as img:
            img.load()
            return _to_float_rgb(img, str(path))
    except (UnidentifiedImageError, OSError) as e:
        raise ExemplarError(f"{path}: not a readable image ({e.__class__.__name__})") from None


def _read_animation(path: Path) -> list[np.ndarray]:
    try:
        with Image.open(path) as img:
            frames = [
                _to_float_rgb(frame.copy(), f"{path} frame {i}") for i, frame in enumerate(ImageSequence.Iterator(img))
            ]
    except (UnidentifiedImageError, OSError) as e:
        raise ExemplarError(f"{path}: not a readable image or animation ({e.__class__.__name__})") from None
    return frames


def _read_video(path: Path) -> list[np.ndarray]:
    from ndae.export.media import read_video_frames

    try:
        return [_to_float_rgb(f, f"{path}") for f in read_video_frames(path)]
    except OSError:
        raise ExemplarError(f"{path}: not a readable video") from None


def _read_timestamps(path: Path, n: int) -> np.ndarray:
    try:
        values = [
            float(line.split()[0])
            for line in path.read_text().splitlines()
            if line.strip() and not line.startswith("#")
        ]
    except (ValueError, OSError) as e:
        raise ExemplarError(f"{path}: timestamps must be one number per line ({e})") from None
    ts = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(ts)):
        bad = values[int(np.argmin(np.isfinite(ts)))]
        raise ExemplarError(f"{path}: timestamps must be finite numbers (found {bad})")
    if len(ts) != n:
        raise ExemplarError(f"{path}: has {len(ts)} timestamps for {n} frames")
    if np.any(np.diff(ts) <= 0):
        raise ExemplarError(f"{path}: timestamps must increase strictly")
    return ts


def read_frames(path: str | os.PathLike) -> tuple[list[np.ndarray], np.ndarray | None, list[str]]:
    """Raw frames (float RGB, original sizes), optional raw timestamps, and a name per frame for errors."""
    path = Path(path)
    if not path.exists():
        raise ExemplarError(f"{path}: no such file or folder")
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
        ignored = sorted(
            p.name
            for p in path.iterdir()
            if p.is_file()
            and p.suffix.lower() not in IMAGE_SUFFIXES
            and p.name not in TIMESTAMP_FILES
            and not p.name.startswith(".")
        )
        if ignored and not files:
            raise ExemplarError(f"{path}: no PNG/JPG/EXR frames (found {', '.join(ignored[:3])})")
        frames = [read_image(p) for p in files]
        names = [str(p) for p in files]
        stamps = next((path / n for n in TIMESTAMP_FILES if (path / n).exists()), None)
        times = _read_timestamps(stamps, len(frames)) if stamps is not None and frames else None
        return frames, times, names
    suffix = path.suffix.lower()
    if suffix in VIDEO_SUFFIXES:
        frames = _read_video(path)
    elif suffix in ANIMATION_SUFFIXES:
        frames = _read_animation(path)
    elif suffix in IMAGE_SUFFIXES:
        frames = [read_image(path)]
    else:
        raise ExemplarError(f"{path}: unsupported exemplar type '{suffix}' (use GIF, WebP, MP4 or a folder of frames)")
    return frames, None, [f"{path} frame {i}" for i in range(len(frames))]


def square_resize(frame: Float[np.ndarray, "h w 3"], size: int) -> Float[np.ndarray, "s s 3"]:
    """Centre-crop to a square, then resize with antialiasing (Lanczos on float data, per channel)."""
    h, w, _ = frame.shape
    s = min(h, w)
    y0, x0 = (h - s) // 2, (w - s) // 2
    crop = frame[y0 : y0 + s, x0 : x0 + s]
    if s == size:
        return crop.astype(np.float32)
    chans = [
        np.asarray(Image.fromarray(crop[..., c].astype(np.float32), mode="F").resize((size, size), Image.LANCZOS))
        for c in range(3)
    ]
    return np.clip(np.stack(chans, axis=-1), 0.0, 1.0).astype(np.float32)


def resample_indices(n_in: int, n_out: int) -> np.ndarray:
    """Evenly spread indices into n_in frames, first and last always kept; never more than n_in."""
    n_out = min(n_in, n_out)
    return np.unique(np.round(np.linspace(0, n_in - 1, n_out)).astype(int))


def load_exemplar(path: str | os.PathLike, size: int, n_frames: int, t_start: float, t_end: float) -> Exemplar:
    """Load, crop, resize and resample an exemplar; frame times map linearly onto [t_start, t_end]."""
    frames, stamps, names = read_frames(path)
    if len(frames) < 2:
        raise ExemplarError(f"{path}: has {len(frames)} frame(s); an exemplar needs at least 2")
    shape0 = frames[0].shape
    for f, name in zip(frames, names):
        if f.shape != shape0:
            raise ExemplarError(
                f"{name}: frame size {f.shape[1]}x{f.shape[0]} differs from the first frame's {shape0[1]}x{shape0[0]}"
            )
    if min(shape0[:2]) < size:
        print(
            f"ndae: warning: {path}: frames of {shape0[1]}x{shape0[0]} are smaller than the size {size}; they are "
            f"upscaled, so the texture comes out blurred",
            file=sys.stderr,
        )
    raw_t = stamps if stamps is not None else np.arange(len(frames), dtype=np.float64)
    keep = resample_indices(len(frames), n_frames)
    raw_t = raw_t[keep]
    times = t_start + (raw_t - raw_t[0]) / (raw_t[-1] - raw_t[0]) * (t_end - t_start)
    times = times.astype(np.float32)
    if np.any(np.diff(times) <= 0):  # distinct raw times that float32 cannot tell apart on [t_start, t_end]
        i = int(np.argmin(np.diff(times) > 0))
        raise ExemplarError(
            f"{path}: frames {keep[i]} and {keep[i + 1]} fall on the same time once the timestamps are "
            f"mapped onto [{t_start}, {t_end}] (they are too close for their span)"
        )
    out = np.stack([square_resize(frames[i], size) for i in keep])
    return Exemplar(frames=out, times=times, source=str(path))


def training_frames(ex: Exemplar, keyframes: int, until: float, t_start: float, t_end: float) -> Exemplar:
    """The frames a run trains on: those up to the fraction ``until`` of the time range, then ``keyframes`` of them
    evenly spaced in time (first and last kept; 0: all), each with its true time."""
    unit = (ex.times - t_start) / (t_end - t_start)
    keep = np.flatnonzero(unit <= until + 1e-6)
    if keyframes and len(keep) > keyframes:
        wanted = np.linspace(ex.times[keep[0]], ex.times[keep[-1]], keyframes)
        keep = keep[np.unique(np.abs(ex.times[keep][None, :] - wanted[:, None]).argmin(axis=1))]
    if len(keep) < 2:
        raise ExemplarError(
            f"{ex.source}: only {len(keep)} frame(s) up to {until:g} of the time range; training needs at least 2"
        )
    return Exemplar(frames=ex.frames[keep], times=ex.times[keep], source=ex.source)
