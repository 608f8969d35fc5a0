"""The svBRDF commands: relight (JAX or Mitsuba), export (EXR sequence + manifest) and render (Mitsuba scenes)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from .commands import intensity, sample_args, sample_setup, times_record, write_relit, write_sequence


def export_maps(
    loaded,
    size,
    times,
    seed,
    out,
    sub: str = "",
    half: bool = False,
    png: int | None = None,
    progress: bool = True,
    mitsuba_xml: bool = False,
) -> tuple[dict, int]:
    """Sample the run's maps and write them as :func:`write_maps` does; returns (manifest, steps)."""
    from ndae.ode.sample import sample_maps

    maps, steps = sample_maps(loaded, size, times, seed=seed)
    manifest = write_maps(loaded, maps, times, seed, out, sub, half=half, png=png, progress=progress)
    if mitsuba_xml:
        from ndae.export.exr import MITSUBA_FRAGMENT, mitsuba_fragment

        path = out.path(f"{sub}/{MITSUBA_FRAGMENT}" if sub else MITSUBA_FRAGMENT)
        path.write_text(mitsuba_fragment(path.parent, len(times)))
    return manifest, steps


def write_maps(
    loaded, maps, times, seed, out, sub: str = "", half: bool = False, png: int | None = None, progress: bool = True
) -> dict:
    """Per-frame maps (leading axis = frame) into the output folder ``out`` as ``sub/frame_NNNN.exr`` +
    ``sub/manifest.json`` (and ``sub/png/`` maps with ``png``); returns the manifest."""
    from tqdm import tqdm

    from ndae import renderer
    from ndae.export.exr import CHANNELS, MANIFEST, frame_name, write_frame, write_manifest, write_png_maps
    from ndae.ode import __version__

    at = lambda name: out.path(f"{sub}/{name}" if sub else name)
    record = times_record(loaded, times)  # the exemplar's clock; a retimed run's own times go in model_time
    frames = []
    for i in tqdm(range(len(times)), desc="export", unit="frame", dynamic_ncols=True, disable=not progress):
        m = maps.frame(i)
        write_frame(at(frame_name(i)), m, half=half)
        if png:
            write_png_maps(lambda name: at(f"png/{name}"), i, m, bits=png)
        frames.append(
            {
                "file": frame_name(i),
                "time": record["times"][i],
                **({"model_time": record["model_times"][i]} if "model_times" in record else {}),
                "height_range": [float(maps.height[i].min()), float(maps.height[i].max())],
            }
        )
    cfg = loaded.config
    manifest = {
        "ndae_version": __version__,
        "run": str(Path(loaded.path).resolve()),
        "iteration": loaded.iteration,
        "seed": seed,
        "size": maps.size,
        "t_start": cfg.t_start,
        "t_end": cfg.t_end,
        "frames": frames,
        "channels": list(CHANNELS),
        "pixel_type": "half" if half else "float32",
        **renderer.describe(cfg.brdf),
        "light_intensity": float(loaded.variant.intensity(loaded.model)),
        "colour_space": "linear Rec.709 / sRGB primaries; albedos are BRDF parameters (no gamma)",
        "orientation": "row 0 is the top of the image (+y, texture +v)",
        "png_maps": f"{png}-bit in png/ (height min-max normalised per frame, see height_range)" if png else None,
    }
    write_manifest(at(MANIFEST).parent, manifest)
    return manifest


def cmd_export(a) -> dict:
    """One EXR per frame (named channels) and a manifest; any size and frame count."""
    from ndae.export.outdir import OutputFolder
    from ndae.ode.sample import require_svbrdf

    out = OutputFolder.open(a.out, "export", overwrite=a.overwrite)
    loaded, size, times = sample_args(a)
    require_svbrdf(loaded, "export")
    tic = time.perf_counter()
    with out:
        manifest, steps = export_maps(
            loaded, size, times, a.seed, out, half=a.half, png=a.png, mitsuba_xml=a.mitsuba_xml
        )
    seconds = time.perf_counter() - tic
    print(f"exported {len(times)} frames at {size}x{size} ({manifest['pixel_type']}) in {seconds:.1f} s -> {a.out}/")
    return {"out": str(a.out), "frames": len(times), "seconds": round(seconds, 3), "solver_steps": steps}


def cmd_relight(a) -> dict:
    """Novel-flash renders of exactly the maps `ndae sample` produces for the same seed, size and frames, by the
    in-house renderer or by Mitsuba from the exported EXR maps; the same folder layout either way."""
    from ndae.export.outdir import OutputFolder
    from ndae.ode.checkpoint import write_json
    from ndae.ode.sample import require_svbrdf, sample_maps
    from ndae.renderer.geometry import parse_light, rotating_lights

    lights = [parse_light(spec) for spec in a.light]  # bad specs fail before any work
    out = OutputFolder.open(a.out, "relight", overwrite=getattr(a, "overwrite", False))
    loaded, size, times = sample_args(a)
    require_svbrdf(loaded, "relight")
    tic = time.perf_counter()
    named = [(name, np.broadcast_to(np.asarray(xy, np.float32), (len(times), 2))) for name, xy in lights]
    if a.rotating:
        named.append(("rotating", np.asarray(rotating_lights(len(times)))))
    info = {
        "format": "ndae-relight",
        "run": str(Path(a.run).resolve()),
        "renderer": a.renderer,
        "size": size,
        "seed": a.seed,
        **times_record(loaded, times),
        "light_intensity": intensity(loaded),
    }
    with out:
        if a.renderer == "jax":
            maps, steps = sample_maps(loaded, size, times, seed=a.seed)
            write_relit(loaded, maps, named, out, a.fps)
        else:
            from ndae.scenes.variants import pick_variant

            info["variant"] = pick_variant(a.variant)
            manifest, steps = export_maps(loaded, size, times, a.seed, out, "exr", progress=False)
            info["exr"] = str(out.root / "exr")
            info["seconds_per_frame"] = _mitsuba_flash(out, manifest, named, a.spp, a.fps)
        info.update(
            lights={
                n: ("circle of radius 0.8 tan(25deg), one turn" if n == "rotating" else p[0].tolist()) for n, p in named
            },
            solver_steps=steps,
            seconds=round(time.perf_counter() - tic, 3),
        )
        write_json(out.path("relight.json"), info)
    print(
        f"relit {len(times)} frames at {size}x{size} under {', '.join(n for n, _ in named)} with {a.renderer}"
        f"{' (' + info['variant'] + ')' if 'variant' in info else ''} in {info['seconds']:.1f} s -> {out.root}/"
    )
    return info


def _mitsuba_flash(out, manifest: dict, named, spp: int, fps: float) -> float:
    """Render every exported frame under every light with Mitsuba; returns seconds per rendered frame."""
    from tqdm import tqdm

    from ndae.export.exr import read_frame
    from ndae.scenes.flash import FlashSequence, tonemap

    folder = out.root / "exr"
    frames = [read_frame(folder / f["file"]) for f in manifest["frames"]]
    scene = FlashSequence(manifest["size"], manifest["light_intensity"], spp=spp)
    tic, count = time.perf_counter(), 0
    for name, path in named:
        images = []
        for i, maps in enumerate(tqdm(frames, desc=f"mitsuba {name}", unit="frame", dynamic_ncols=True)):
            images.append(tonemap(scene.render(maps, tuple(path[i]), seed=i)))
            count += 1
        write_sequence(np.stack(images), out, name, f"{name}.mp4", fps)
    return round((time.perf_counter() - tic) / max(count, 1), 4)


def frame_schedule(times: list[float], n: int | None, loop: bool = False) -> np.ndarray:
    """Which sequence frame each output frame shows: ``n`` output frames evenly in time over the sequence (default:
    one per frame), each the frame nearest that time (key frames keep their true times); ``loop`` plays forward
    then back (a ping-pong that loops without a jump)."""
    t = np.asarray(times, np.float64)
    count = n or len(t)
    wanted = np.linspace(t[0], t[-1], count)
    picks = np.abs(t[None, :] - wanted[:, None]).argmin(axis=1)
    if loop and count > 2:
        picks = np.concatenate([picks, picks[-2:0:-1]])
    return picks


def _scene_choice(a) -> Path | None:
    """The user's scene file (None for the built-in scenes), with the options that go with each checked."""
    is_file = a.scene not in ("flash", "teaser")
    if is_file and not a.scene.lower().endswith(".xml"):
        raise ValueError(f"--scene {a.scene}: use flash, teaser or a Mitsuba scene file (.xml)")
    if is_file and not a.bsdf:
        raise ValueError(f"--scene {a.scene}: name the BSDF (or shape) to replace with --bsdf ID")
    if a.bsdf and not is_file:
        raise ValueError("--bsdf applies to a scene file (--scene FILE.xml)")
    if a.mesh and a.scene != "teaser":
        raise ValueError("--mesh renders its own scene; leave out --scene")
    if a.envmap and not a.mesh:
        raise ValueError("--envmap lights a --mesh render")
    if is_file and not Path(a.scene).is_file():
        raise ValueError(f"{a.scene}: no such scene file")
    return Path(a.scene) if is_file else None


def _parse_res(spec: str | None, default: tuple[int, int] | None) -> tuple[int, int] | None:
    if spec is None:
        return default
    try:
        w, h = (int(v) for v in spec.lower().split("x"))
        if w <= 0 or h <= 0:
            raise ValueError
    except ValueError:
        raise ValueError(f"--res '{spec}': use WxH, e.g. 384x216") from None
    return w, h


def _frames_of(source: Path, a) -> tuple[Path, dict]:
    """An export folder to render from: ``source`` itself if it holds a manifest, else a run exported next to
    the output (``<out>_maps/``) at --size / --frames / --seed."""
    from ndae.export.exr import MANIFEST, ExportError, read_manifest
    from ndae.ode.sample import require_svbrdf

    if (source / MANIFEST).exists():
        return source, read_manifest(source)
    if not (source / "config.json").exists():
        raise ExportError(f"{source}: neither an ndae export folder (no {MANIFEST}) nor a run folder (no config.json)")
    from ndae.export.outdir import OutputFolder

    folder = Path(a.out).with_suffix("")
    out = OutputFolder.open(folder.parent / f"{folder.name}_maps", "export", overwrite=a.overwrite)
    loaded, size, times = sample_setup(source, a.size, a.frames)
    require_svbrdf(loaded, "render")
    with out:
        manifest, _ = export_maps(loaded, size, times, a.seed, out)
    return out.root, manifest


def cmd_render(a) -> dict:
    """Mitsuba renders over time of a run or an export folder: the flat flash-lit sample, or the teaser scene;
    MP4 + GIF + a triptych (start, middle, end)."""
    from tqdm import tqdm

    from ndae.export.exr import read_frame
    from ndae.export.media import write_gif, write_mp4
    from ndae.export.outdir import OutputFolder
    from ndae.ode.checkpoint import write_json
    from ndae.scenes.variants import pick_variant

    out = Path(a.out)
    if out.suffix.lower() != ".mp4":
        raise ValueError(f"--out {out}: give a .mp4 file name (the GIF and triptych are written next to it)")
    scene_file = _scene_choice(a)
    names = [out.name, out.with_suffix(".gif").name, f"{out.stem}_triptych.png", out.with_suffix(".json").name]
    files = OutputFolder.open(out.parent, "render", overwrite=a.overwrite, group=names)
    variant = pick_variant(a.variant)
    scalar = variant.startswith("scalar")
    if scalar and not a.variant:
        print(
            "ndae: rendering with scalar_rgb (slow: one Python BSDF call per sample); defaults lowered", file=sys.stderr
        )
    folder, manifest = _frames_of(Path(a.source), a)
    picks = frame_schedule([f["time"] for f in manifest["frames"]], a.frames, loop=a.loop)
    frames = {int(i): read_frame(folder / manifest["frames"][i]["file"]) for i in np.unique(picks)}  # damaged: now
    render, encode, res, spp = _scene_for(a, scene_file, frames[int(picks[0])], manifest, scalar)
    what = Path(a.mesh).name if a.mesh else Path(a.scene).name
    tic = time.perf_counter()
    rendered = {}  # each sequence frame once (a loop or a slowed-down clip shows some twice), seeded by its index
    for i in tqdm(picks, desc=f"render {what} ({variant})", unit="frame", dynamic_ncols=True):
        if int(i) not in rendered:
            rendered[int(i)] = encode(render(frames[int(i)], int(i)))
    seconds = time.perf_counter() - tic
    images = np.stack([rendered[int(i)] for i in picks])
    from PIL import Image

    from ndae.export.media import to_uint8

    thirds = images[[0, len(images) // 2, len(images) - 1]]
    gap = np.ones((res[1], 4, 3), np.float32)
    info = {
        "format": "ndae-render",
        "source": str(folder),
        "scene": str(Path(a.scene).resolve()) if scene_file else a.scene,
        "mesh": str(Path(a.mesh).resolve()) if a.mesh else None,
        "envmap": str(Path(a.envmap).resolve()) if a.envmap else None,
        "bsdf": a.bsdf,
        "variant": variant,
        "res": list(res),
        "spp": spp,
        "frames": len(images),
        "fps": a.fps,
        "loop": a.loop,
        "source_frames": [int(i) for i in picks],
        "times": [manifest["frames"][i]["time"] for i in picks],
        "seconds_per_frame": round(seconds / len(rendered), 4),
        "mp4": str(out),
    }
    with files:
        mp4, gif, triptych, js = (files.path(n) for n in names)
        write_mp4(images, mp4, fps=a.fps)
        write_gif(images, gif, fps=a.fps)
        Image.fromarray(to_uint8(np.concatenate([thirds[0], gap, thirds[1], gap, thirds[2]], axis=1))).save(triptych)
        write_json(js, info)
    print(
        f"rendered {len(images)} frames of {what} at {res[0]}x{res[1]}, {spp} spp, {variant}: "
        f"{info['seconds_per_frame']:.2f} s/frame -> {out} (+ .gif, _triptych.png)"
    )
    return info


def _scene_for(a, scene_file, first, manifest: dict, scalar: bool):
    """The scene ``ndae render`` asked for (a user scene file, a mesh, the teaser or the flat flash sample), built
    once around the first frame's maps: (render(maps, seed), encode to display values, res, spp)."""
    size = manifest["size"]
    if scene_file is not None or a.mesh:
        from ndae.scenes.teaser import srgb
        from ndae.scenes.user import load_mesh_scene, load_user_scene

        if a.mesh:
            res = _parse_res(a.res, (160, 160) if scalar else (320, 320))
            spp = a.spp or (4 if scalar else 32)
            scene = load_mesh_scene(a.mesh, first, res, spp, envmap=a.envmap, uv_scale=a.uv_scale)
        else:
            res = _parse_res(a.res, None)
            scene = load_user_scene(scene_file, a.bsdf, first, spp=a.spp, res=res, uv_scale=a.uv_scale)
            res, spp = scene.res, a.spp or "the scene's"
        return (lambda maps, i: scene.render(maps, seed=i)), srgb, res, spp
    if a.scene == "teaser":
        from ndae.scenes.teaser import TeaserSequence, srgb

        res = _parse_res(a.res, (160, 90) if scalar else (384, 216))
        spp = a.spp or (4 if scalar else 32)
        scene = TeaserSequence(size, res, spp)
        return (lambda maps, i: scene.render(maps, seed=i)), srgb, res, spp
    from ndae.renderer.geometry import parse_light
    from ndae.scenes.flash import FlashSequence, tonemap

    res = _parse_res(a.res, (size, size))
    if res[0] != res[1]:
        raise ValueError(f"--res {a.res}: the flash scene is square (the capture camera), e.g. {res[0]}x{res[0]}")
    spp = a.spp or (4 if scalar else 16)
    _, light = parse_light(a.light)
    scene = FlashSequence(size, manifest["light_intensity"], res=res[0], spp=spp)
    return (lambda maps, i: scene.render(maps, light, seed=i)), tonemap, res, spp
