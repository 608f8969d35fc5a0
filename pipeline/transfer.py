"""``ndae transfer RUN IMAGE``: a trained process run on a new picture (ode/transfer.py), written as ``ndae sample``
writes (RGB: frames/; svBRDF: centre/, maps/, relit/<light>/ and an export/ folder for ``render`` and ``view``)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .commands import sample_times, times_record, write_relit, write_sequence, write_svbrdf_sample


def target_picture(path: str | Path, size: int | None, multiple: int) -> np.ndarray:
    """The picture, centre-cropped to a square; resized to ``size`` if given, else cropped further to the largest
    side the network accepts (a multiple of ``multiple``)."""
    from ndae.ode.exemplar import ExemplarError, read_image, square_resize

    image = read_image(Path(path))
    side = min(image.shape[:2])
    if size is None:
        size = side // multiple * multiple
        if size == 0:
            raise ExemplarError(f"{path}: {image.shape[1]}x{image.shape[0]} is smaller than the network's {multiple}")
        if size != side:
            y, x = (image.shape[0] - size) // 2, (image.shape[1] - size) // 2
            return image[y : y + size, x : x + size]
    return square_resize(image, size)


def cmd_transfer(a) -> dict:
    from ndae.export.outdir import OutputFolder
    from ndae.ode.checkpoint import write_json
    from ndae.ode.dynamics import make_dynamics
    from ndae.ode.sample import Sample, load_run
    from ndae.ode.transfer import transfer_latents

    if not Path(a.image).is_file():
        raise ValueError(f"{a.image}: no such image file")
    loaded = load_run(a.run)
    cfg = loaded.config
    if not make_dynamics(cfg).has_warmup:
        raise ValueError(
            f"{Path(a.run) / 'config.json'}: a zeroth-order run has no state to carry a picture; transfer needs an "
            f"ODE run (order 1)"
        )
    picture = target_picture(a.image, a.size, cfg.unet.multiple)
    size = picture.shape[0]
    if size % cfg.unet.multiple:
        raise ValueError(f"--size {size} must be a multiple of {cfg.unet.multiple} for this network")
    times = sample_times(loaded, size, a.frames)
    n = len(times)
    out = OutputFolder.open(a.out, "transfer", overwrite=a.overwrite)
    tic = time.perf_counter()
    variant = loaded.variant
    zs, encoding, steps = transfer_latents(loaded, variant.picture_of(picture), times, seed=a.seed)
    info = {
        "format": "ndae-transfer",
        "run": str(Path(a.run).resolve()),
        "image": str(Path(a.image).resolve()),
        "kind": cfg.kind,
        "iteration": loaded.iteration,
        "size": size,
        "seed": a.seed,
        **times_record(loaded, times),
        "replaced": variant.picture_is,
        "encoding": encoding.to_dict(),
        "solver_steps": steps,
    }
    from PIL import Image

    from ndae.export.media import to_uint8

    with out:
        Image.fromarray(to_uint8(picture)).save(out.path("target.png"))
        sampled = Sample(loaded, zs, steps)
        maps = sampled.maps()
        if maps is not None:
            info.update(_write_svbrdf(loaded, maps, times, a, out))
        else:
            write_sequence(sampled.images(), out, "frames", "transfer.mp4", a.fps)
            info["frames"] = str(out.root / "frames")
        info["seconds"] = round(time.perf_counter() - tic, 3)
        write_json(out.path("transfer.json"), info)
    print(
        f"transferred {Path(a.run).name}'s process onto {Path(a.image).name}: {n} frames at {size}x{size} in "
        f"{info['seconds']:.1f} s ({steps} solver steps) -> {out.root}/"
    )
    return info


def _write_svbrdf(loaded, maps, times, a, out) -> dict:
    """Centre renders, map sheets, novel-flash renders and an export folder of the transferred maps."""
    from ndae.renderer.geometry import LIGHTS, NOVEL_LIGHTS

    from .svbrdf import write_maps

    written = write_svbrdf_sample(loaded, maps, out, a.fps)
    named = [(light, np.broadcast_to(np.asarray(LIGHTS[light], np.float32), (len(times), 2))) for light in NOVEL_LIGHTS]
    write_relit(loaded, maps, named, out.within("relit"), a.fps)
    write_maps(loaded, maps, times, a.seed, out, "export", png=8, progress=False)
    return {**written["info"], "relit": str(out.root / "relit"), "export": str(out.root / "export")}
