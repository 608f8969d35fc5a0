"""Shared pieces of the commands that sample a run: the frame times and size they agree on, and sequence writing."""

from __future__ import annotations


def sample_setup(a):
    """The run, size and frame times of sample / relight / export (the same defaults, so they produce the same maps
    for the same seed): the exemplar's size and frame count unless --size / --frames say otherwise."""
    from ndae.ode.memory import check_fits, sample_bytes
    from ndae.ode.sample import frame_times, load_run

    loaded = load_run(a.run)
    cfg = loaded.config
    size = a.size or cfg.size
    n = a.frames or len(loaded.meta.get("exemplar_times", [])) or cfg.frames
    check_fits(
        sample_bytes(cfg, size, n), f"{n} frames at {size}x{size}", lambda s: sample_bytes(cfg, s, n), cfg.unet.multiple
    )
    return loaded, size, frame_times(cfg, n, warmup=getattr(a, "warmup", False))


def write_sequence(images, out, sub: str, video: str | None, fps: float) -> None:
    """Numbered PNGs in ``out/sub/`` (an :class:`export.outdir.OutputFolder`) and, if named, an MP4 ``out/video``
    (upscaled to at least 256 px)."""
    from ndae.export.media import video_upscale, write_mp4, write_png_sequence

    write_png_sequence(images, out.sequence(sub, len(images)))
    if video is not None:
        write_mp4(images, out.path(video), fps=fps, upscale=video_upscale(images.shape[1]))


def intensity(loaded) -> float:
    return round(float(loaded.variant.intensity(loaded.model)), 6)
