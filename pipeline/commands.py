"""Shared pieces of the commands that sample a run: the frame times and size they agree on, and sequence writing."""

from __future__ import annotations

import numpy as np


def sample_setup(run, size: int | None = None, frames: int | None = None, warmup: bool = False):
    """The run, size and frame times of sample / relight / export (the same defaults, so they produce the same maps
    for the same seed): the exemplar's size and frame count unless ``size`` / ``frames`` say otherwise."""
    from ndae.ode.sample import load_run

    loaded = load_run(run)
    size = size or loaded.config.size
    return loaded, size, sample_times(loaded, size, frames, warmup)


def sample_times(loaded, size: int, frames: int | None = None, warmup: bool = False):
    """The frame times of a sampled sequence (the exemplar's frame count unless ``frames``), after checking that
    ``frames`` frames at ``size`` fit in memory."""
    from ndae.ode.memory import check_fits, sample_bytes
    from ndae.ode.sample import frame_times

    cfg = loaded.config
    n = frames or len(loaded.meta.get("exemplar_times", [])) or cfg.frames
    check_fits(
        sample_bytes(cfg, size, n), f"{n} frames at {size}x{size}", lambda s: sample_bytes(cfg, s, n), cfg.unet.multiple
    )
    return frame_times(cfg, n, warmup=warmup, clock=loaded.clock)


def times_record(loaded, times) -> dict:
    """The times a command's record lists: ``times`` on the exemplar's clock and, for a retimed run, the run's own
    (``model_times``)."""
    record = {"times": [round(float(t), 6) for t in loaded.exemplar_times(times)]}
    if loaded.clock is not None:
        record["model_times"] = [round(float(t), 6) for t in times]
    return record


def sample_args(a):
    """:func:`sample_setup` from a command's --size / --frames / --warmup."""
    return sample_setup(a.run, a.size, a.frames, getattr(a, "warmup", False))


def write_sequence(images, out, sub: str, video: str | None, fps: float) -> None:
    """Numbered PNGs in ``out/sub/`` (an :class:`export.outdir.OutputFolder`) and, if named, an MP4 ``out/video``
    (upscaled to at least 256 px)."""
    from ndae.export.media import video_upscale, write_mp4, write_png_sequence

    write_png_sequence(images, out.sequence(sub, len(images)))
    if video is not None:
        write_mp4(images, out.path(video), fps=fps, upscale=video_upscale(images.shape[1]))


def intensity(loaded) -> float:
    return round(float(loaded.variant.intensity(loaded.model)), 6)


def sample_run(loaded, size: int, times, seed: int, out, fps: float) -> tuple[dict, dict]:
    """``ndae sample``'s layout in the output folder ``out`` (RGB: frames/, sample.mp4, sample.gif; svBRDF: centre/,
    maps/ and their MP4s) and sample.json; returns (that info, the written sequences by name, plus ``maps``)."""
    import time
    from pathlib import Path

    from ndae.export.media import video_upscale, write_gif
    from ndae.ode.checkpoint import write_json
    from ndae.ode.sample import sample

    tic = time.perf_counter()
    sampled = sample(loaded, size, times, seed=seed)
    info = {
        "format": "ndae-sample",
        "run": str(Path(loaded.path).resolve()),
        "kind": loaded.config.kind,
        "iteration": loaded.iteration,
        "size": size,
        "seed": seed,
        **times_record(loaded, times),
        "solver_steps": sampled.steps,
    }
    maps = sampled.maps()
    if maps is not None:
        sequences = write_svbrdf_sample(loaded, maps, out, fps)
        info.update(sequences.pop("info"))
        sequences["maps"] = maps
    else:
        images = sampled.images()
        write_sequence(images, out, "frames", "sample.mp4", fps)
        write_gif(images, out.path("sample.gif"), fps=fps, upscale=video_upscale(size))
        info.update(frames=str(out.root / "frames"), video=str(out.root / "sample.mp4"))
        sequences = {"frames": images}
    info["seconds"] = round(time.perf_counter() - tic, 3)
    write_json(out.path("sample.json"), info)
    return info, sequences


def write_svbrdf_sample(loaded, maps, out, fps: float) -> dict:
    """Centre-flash renders and map sheets (D, S, Ru, Rv, N) of per-frame maps: centre/, maps/ and their MP4s;
    returns {"centre": renders, "sheets": sheets, "info": what sample.json records}."""
    from ndae.export.maps import SHEET_ORDER, map_sheets
    from ndae.ode.sample import render_frames

    centre = render_frames(loaded, maps, (0.0, 0.0))
    write_sequence(centre, out, "centre", "centre.mp4", fps)
    sheets = map_sheets(maps.diffuse, maps.specular, maps.roughness, np.asarray(maps.normal()))
    write_sequence(sheets, out, "maps", "maps.mp4", fps)
    info = {
        "brdf": loaded.config.brdf,
        "light_intensity": intensity(loaded),
        "centre": str(out.root / "centre"),
        "maps": str(out.root / "maps"),
        "map_sheet_order": list(SHEET_ORDER),
    }
    return {"centre": centre, "sheets": sheets, "info": info}


def write_relit(loaded, maps, named, out, fps: float) -> dict:
    """Renders of per-frame maps under each named light path ((name, (N, 2) positions)): one folder and MP4 per
    light in the output folder ``out``; returns the renders by name."""
    from ndae.ode.sample import render_frames

    relit = {}
    for name, path in named:
        relit[name] = render_frames(loaded, maps, path)
        write_sequence(relit[name], out, name, f"{name}.mp4", fps)
    return relit
