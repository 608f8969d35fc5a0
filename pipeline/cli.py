"""The ``ndae`` command line: train, sample, relight, demo. Every expected failure is one line on stderr and exit
code 2."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

BUNDLED = {"rgb": Path(__file__).parent / "data" / "rusting_steel.webp",
           "svbrdf": Path(__file__).parent / "data" / "copper_patinating.webp"}
from renderer.geometry import NOVEL_LIGHTS

# the demo's training stops here at the latest, so that the whole demo fits 15 min (RGB) / 20 min (svBRDF)
DEMO_TRAIN_BUDGET_S = {"rgb": 11 * 60, "svbrdf": 16 * 60}


def _positive(v: str) -> int:
    n = int(v)
    if n <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {v}")
    return n


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ndae", description="Neural Differential Appearance Equations: learn and "
                                "synthesise time-varying textures as neural ODEs.")
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser("train", help="learn an appearance ODE from an exemplar time-lapse")
    t.add_argument("exemplar", help="GIF / animated WebP / MP4, or a folder of PNG/JPG/EXR frames")
    t.add_argument("--kind", choices=["rgb", "svbrdf"], default="rgb")
    t.add_argument("--out", required=True, help="run folder (config.json, checkpoint.ndae, log.jsonl, previews/)")
    t.add_argument("--preset", choices=["quick", "paper"], default="quick")
    t.add_argument("--iters", type=_positive, help="total iterations (default: the preset's; with --resume: "
                   "continue up to this many)")
    t.add_argument("--size", type=_positive, help="training resolution (default: the preset's)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--features", choices=["auto", "vgg19", "random"], help="feature network (default: the preset's)")
    t.add_argument("--brdf", choices=["anisotropic", "isotropic"], help="svBRDF model (default: anisotropic)")
    t.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint, "
                   "with its saved config")

    s = sub.add_parser("sample", help="synthesise a new instance from a trained run")
    s.add_argument("run")
    s.add_argument("--out", required=True)
    s.add_argument("--size", type=_positive, help="spatial size (default: the training size)")
    s.add_argument("--frames", type=_positive, help="frames over [t_S, t_E] (default: as many as the exemplar)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--warmup", action="store_true", help="also write the warm-up frames from t_I")
    s.add_argument("--fps", type=float, default=20.0)

    r = sub.add_parser("relight", help="render a trained svBRDF run's maps under novel flash positions")
    r.add_argument("run")
    r.add_argument("--out", required=True, help="one folder of numbered PNGs (and an MP4) per light")
    r.add_argument("--light", nargs="+", default=list(NOVEL_LIGHTS), metavar="L",
                   help="top, left, bottom-right, centre or X,Y in the z = 1 plane (default: top left bottom-right)")
    r.add_argument("--rotating", action="store_true", help="also a video under a light circling the camera")
    r.add_argument("--renderer", choices=["jax"], default="jax", help="the in-house renderer (renderer/)")
    r.add_argument("--size", type=_positive, help="spatial size (default: the exemplar size)")
    r.add_argument("--frames", type=_positive, help="frames over [t_S, t_E] (default: as many as the exemplar)")
    r.add_argument("--seed", type=int, default=0, help="the same seed, size and frames as `ndae sample` give its maps")
    r.add_argument("--fps", type=float, default=20.0)

    e = sub.add_parser("export", help="write a trained svBRDF run's maps as an EXR sequence + manifest")
    e.add_argument("run")
    e.add_argument("--out", required=True, help="folder: frame_NNNN.exr, manifest.json (and png/ with --png)")
    e.add_argument("--size", type=_positive, help="spatial size (default: the exemplar size)")
    e.add_argument("--frames", type=_positive, help="frames over [t_S, t_E] (default: as many as the exemplar)")
    e.add_argument("--seed", type=int, default=0, help="the same seed, size and frames as `ndae sample` give its maps")
    e.add_argument("--half", action="store_true", help="half-float channels instead of float32")
    e.add_argument("--png", type=int, choices=[8, 16], help="also write 8- or 16-bit PNG map sets per frame")

    d = sub.add_parser("demo", help="the whole pipeline on a bundled exemplar, sized for a CPU")
    d.add_argument("--out", default="demo_out")
    d.add_argument("--kind", choices=["rgb", "svbrdf"], default="rgb",
                   help="rgb: rusting steel texture; svbrdf: flash-lit patinating copper, relit")
    d.add_argument("--iters", type=_positive, help="override the quick preset's iteration count")
    d.add_argument("--size", type=_positive, help=argparse.SUPPRESS)
    d.add_argument("--exemplar", help=argparse.SUPPRESS)
    return p


def cmd_train(a) -> dict:
    from ode.checkpoint import check_kind
    from ode.config import preset, with_brdf
    from ode.train import train

    if a.resume and (Path(a.out) / "config.json").exists():
        check_kind(Path(a.out), a.kind)
    cfg = preset(a.kind, a.preset)
    changes = {"seed": a.seed}
    if a.size:
        changes["size"] = a.size
        if cfg.kind == "svbrdf":  # keep the preset's crop : frame ratio
            changes["crop"] = max(cfg.unet.multiple, round(a.size * cfg.crop / cfg.size / cfg.unet.multiple) * cfg.unet.multiple)
    if a.features:
        changes["features"] = a.features
    cfg = dataclasses.replace(cfg, **changes)
    if a.brdf:
        cfg = with_brdf(cfg, a.brdf)
    if a.iters:
        cfg = cfg.with_iters(a.iters)
    res = train(a.exemplar, a.out, cfg, resume=a.resume, extend_to=a.iters if a.resume else None)
    print(f"trained {res['iters_done']}/{res['iters_total']} iterations, final loss {res['final_loss']}, "
          f"features {res['features']}; run in {a.out}")
    return res


def _sample_setup(a):
    """The run, frame times and size shared by sample and relight (the same defaults, so they agree)."""
    from ode.sample import frame_times, load_run

    loaded = load_run(a.run)
    cfg = loaded.config
    size = a.size or cfg.size
    n = a.frames or len(loaded.meta.get("exemplar_times", [])) or cfg.frames
    return loaded, size, frame_times(cfg, n, warmup=getattr(a, "warmup", False))


def _write_sequence(images, folder: Path, video: Path, fps: float) -> None:
    from export.media import write_mp4, write_png_sequence

    write_png_sequence(images, folder)
    write_mp4(images, video, fps=fps, upscale=max(1, 256 // images.shape[1]))


def cmd_sample(a) -> dict:
    from export.media import write_gif
    from ode.checkpoint import write_json
    from ode.sample import sample_images

    loaded, size, times = _sample_setup(a)
    out = Path(a.out)
    tic = time.perf_counter()
    info = {"run": str(Path(a.run).resolve()), "kind": loaded.config.kind, "iteration": loaded.iteration,
            "size": size, "seed": a.seed, "times": [round(float(t), 6) for t in times]}
    if loaded.config.kind == "svbrdf":
        info.update(_sample_svbrdf(loaded, size, times, a, out))
    else:
        images, steps = sample_images(loaded, size, times, seed=a.seed)
        _write_sequence(images, out / "frames", out / "sample.mp4", a.fps)
        write_gif(images, out / "sample.gif", fps=a.fps, upscale=max(1, 256 // size))
        info.update(solver_steps=steps, frames=str(out / "frames"), video=str(out / "sample.mp4"))
    info["seconds"] = round(time.perf_counter() - tic, 3)
    write_json(out / "sample.json", info)
    where = "centre/, maps/" if loaded.config.kind == "svbrdf" else "frames/"
    print(f"sampled {len(times)} frames at {size}x{size} in {info['seconds']:.1f} s ({info['solver_steps']} solver "
          f"steps) -> {out}/ ({where} and videos)")
    return info


def _sample_svbrdf(loaded, size, times, a, out: Path) -> dict:
    """Maps and centre-flash renders: DIR/centre/, DIR/maps/ (sheets D, S, Ru, Rv, N) and their MP4s."""
    from export.maps import SHEET_ORDER, map_sheets
    from ode.sample import normals, render_frames, sample_maps

    maps, steps = sample_maps(loaded, size, times, seed=a.seed)
    centre = render_frames(loaded, maps, (0.0, 0.0))
    _write_sequence(centre, out / "centre", out / "centre.mp4", a.fps)
    sheets = map_sheets(maps.diffuse, maps.specular, maps.roughness, normals(maps))
    _write_sequence(sheets, out / "maps", out / "maps.mp4", a.fps)
    return {"solver_steps": steps, "brdf": loaded.config.brdf, "light_intensity": _intensity(loaded),
            "centre": str(out / "centre"), "maps": str(out / "maps"), "map_sheet_order": list(SHEET_ORDER)}


def _intensity(loaded) -> float:
    return round(float(loaded.variant.intensity(loaded.model)), 6)


def cmd_relight(a) -> dict:
    """Novel-flash renders of exactly the maps `ndae sample` produces for the same seed, size and frames."""
    import numpy as np

    from ode.checkpoint import write_json
    from ode.sample import render_frames, require_svbrdf, sample_maps
    from renderer.geometry import parse_light, rotating_lights

    lights = [parse_light(spec) for spec in a.light]  # bad specs fail before any work
    loaded, size, times = _sample_setup(a)
    require_svbrdf(loaded, "relight")
    out = Path(a.out)
    tic = time.perf_counter()
    maps, steps = sample_maps(loaded, size, times, seed=a.seed)
    written = {}
    for name, xy in lights:
        _write_sequence(render_frames(loaded, maps, xy), out / name, out / f"{name}.mp4", a.fps)
        written[name] = list(xy)
    if a.rotating:
        path = np.asarray(rotating_lights(len(times)))
        _write_sequence(render_frames(loaded, maps, path), out / "rotating", out / "rotating.mp4", a.fps)
        written["rotating"] = "circle of radius 0.8 tan(25deg), one turn over the frames"
    info = {"run": str(Path(a.run).resolve()), "renderer": a.renderer, "size": size, "seed": a.seed,
            "times": [round(float(t), 6) for t in times], "lights": written, "light_intensity": _intensity(loaded),
            "solver_steps": steps, "seconds": round(time.perf_counter() - tic, 3)}
    write_json(out / "relight.json", info)
    print(f"relit {len(times)} frames at {size}x{size} under {', '.join(written)} in {info['seconds']:.1f} s -> {out}/")
    return info


def cmd_export(a) -> dict:
    """One EXR per frame (named channels) and a manifest; any size and frame count."""
    import numpy as np

    import renderer
    from export.exr import CHANNELS, frame_name, write_frame, write_manifest, write_png_maps
    from ode import __version__
    from ode.sample import normals, require_svbrdf, sample_maps

    loaded, size, times = _sample_setup(a)
    require_svbrdf(loaded, "export")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    tic = time.perf_counter()
    maps, steps = sample_maps(loaded, size, times, seed=a.seed)
    ns = normals(maps)
    frames = []
    from tqdm import tqdm

    for i in tqdm(range(len(times)), desc="export", unit="frame", dynamic_ncols=True):
        m = {"diffuse": maps.diffuse[i], "specular": maps.specular[i], "roughness": maps.roughness[i],
             "height": maps.height[i], "normal": ns[i]}
        write_frame(out / frame_name(i), m, half=a.half)
        rec = {"file": frame_name(i), "time": round(float(times[i]), 6),
               "height_range": [float(maps.height[i].min()), float(maps.height[i].max())]}
        if a.png:
            write_png_maps(out / "png", i, m, bits=a.png)
        frames.append(rec)
    for old in out.glob("frame_*.exr"):  # a longer earlier export in the same folder
        if old.name not in {f["file"] for f in frames}:
            old.unlink()
    cfg = loaded.config
    manifest = {
        "ndae_version": __version__, "run": str(Path(a.run).resolve()), "iteration": loaded.iteration,
        "seed": a.seed, "size": size, "t_start": cfg.t_start, "t_end": cfg.t_end, "frames": frames,
        "channels": list(CHANNELS), "pixel_type": "half" if a.half else "float32",
        "brdf": {"model": "lambert + cook-torrance", "distribution": "ggx", "anisotropy": cfg.brdf,
                 "masking": "separable smith-ggx", "fresnel": "schlick, F0 = specular",
                 "alpha": f"roughness used directly as GGX alpha, clamped to [{renderer.ALPHA_MIN}, 1]",
                 "tangent": "texture +u (image right) orthogonalised against the normal; bitangent = n x t",
                 "normal": "from height: central differences per pixel, edge padding, n = normalize(-dh/dx, -dh/dy, 1)"},
        "light_intensity": float(loaded.variant.intensity(loaded.model)),
        "camera": {"type": "pinhole", "fov_deg": renderer.geometry.FOV_DEG, "position": list(renderer.geometry.CAMERA),
                   "look_at": [0.0, 0.0, 0.0], "up": [0.0, 1.0, 0.0],
                   "plane": f"z = 0, x and y in [-{renderer.HALF_EXTENT:.6f}, {renderer.HALF_EXTENT:.6f}]"},
        "flash": {"type": "point", "z": renderer.geometry.LIGHT_Z, "capture_position": [0.0, 0.0],
                  "falloff": "inverse square", "tonemap": "clip(x, 1e-6, 1) ** (1 / 2.2)"},
        "colour_space": "linear Rec.709 / sRGB primaries; albedos are BRDF parameters (no gamma)",
        "orientation": "row 0 is the top of the image (+y, texture +v)",
        "png_maps": f"{a.png}-bit in png/" if a.png else None,
    }
    write_manifest(out, manifest)
    seconds = time.perf_counter() - tic
    print(f"exported {len(times)} frames at {size}x{size} ({manifest['pixel_type']}) in {seconds:.1f} s -> {out}/")
    return {"out": str(out), "frames": len(times), "seconds": round(seconds, 3), "solver_steps": steps}


def _demo_train(a, kind: str):
    from ode.checkpoint import CONFIG
    from ode.config import preset
    from ode.train import train

    exemplar = Path(a.exemplar) if a.exemplar else BUNDLED[kind]
    run = Path(a.out) / "run"
    cfg = preset(kind, "quick")
    if a.size:
        cfg = dataclasses.replace(cfg, size=a.size, crop=a.size // 2 if kind == "svbrdf" else 0)
    if a.iters:
        cfg = cfg.with_iters(a.iters)
    print(f"ndae demo: training the quick {kind} preset ({cfg.iters} iterations at {cfg.size}x{cfg.size}) on "
          f"{exemplar.name}")
    budget = DEMO_TRAIN_BUDGET_S[kind]
    res = train(exemplar, run, cfg, resume=(run / CONFIG).exists(), time_budget=budget)
    if res["iters_done"] < res["iters_total"]:
        print(f"ndae demo: stopped training at {res['iters_done']}/{res['iters_total']} iterations after "
              f"{budget // 60} min (this machine is slower than the preset assumes); "
              f"`ndae demo` again resumes it")
    return exemplar, run, cfg


def _strip(top, bottom, picks):
    import numpy as np

    return np.concatenate([np.concatenate(list(top[picks]), axis=1), np.concatenate(list(bottom[picks]), axis=1)], axis=0)


def _save_png(image, path: Path, scale: int) -> None:
    from PIL import Image

    from export.media import to_uint8

    h, w = image.shape[:2]
    Image.fromarray(to_uint8(image)).resize((w * scale, h * scale), Image.NEAREST).save(path)


def cmd_demo(a) -> dict:
    import numpy as np

    from export.media import side_by_side, write_gif, write_mp4, write_png_sequence
    from ode.exemplar import load_exemplar
    from ode.sample import frame_times, load_run, sample_images

    tic = time.perf_counter()
    out = Path(a.out)
    exemplar, run, cfg = _demo_train(a, a.kind)
    loaded = load_run(run)
    n = len(loaded.meta["exemplar_times"])
    times = frame_times(cfg, n)
    picks = np.linspace(0, n - 1, 6).round().astype(int)
    summary = {"kind": a.kind, "run": str(run), "train_iterations": loaded.iteration,
               "features": loaded.meta["feature_net"]["features"]}
    lines = [f"run folder (config, checkpoint, log, previews): {run}"]
    if a.kind == "svbrdf":
        size = cfg.size  # the exemplar's own size: the flash geometry (and so the highlight) is comparable
        ex = load_exemplar(exemplar, size, n, cfg.t_start, cfg.t_end)
        info = cmd_sample(argparse.Namespace(run=str(run), out=str(out / "sample"), size=size, frames=n, seed=1, fps=20.0))
        relit = cmd_relight(argparse.Namespace(run=str(run), out=str(out / "relit"), light=list(NOVEL_LIGHTS),
                                               rotating=True, renderer="jax", size=size, frames=n, seed=1, fps=20.0))
        from PIL import Image

        read = lambda folder: np.stack([np.asarray(Image.open(folder / f"frame_{i:04d}.png"), np.float32) / 255 for i in range(n)])
        centre = read(out / "sample" / "centre")
        both = side_by_side(ex.frames[ex.index_at(times)], centre)
        up = max(1, 256 // size)
        mp4, gif = write_mp4(both, out / "side_by_side.mp4", upscale=up), write_gif(both, out / "side_by_side.gif", upscale=up)
        rows = [ex.frames[ex.index_at(times[picks])], centre[picks]] + [read(out / "relit" / l)[picks] for l in NOVEL_LIGHTS]
        _save_png(np.concatenate([np.concatenate(list(r), axis=1) for r in rows], axis=0), out / "strip.png", 2)
        _save_png(read(out / "sample" / "maps")[picks[-1]], out / "maps_last_frame.png", 2)
        summary.update(sample_size=size, solver_steps=info["solver_steps"], light_intensity=info["light_intensity"],
                       side_by_side_mp4=str(mp4), side_by_side_gif=str(gif), strip=str(out / "strip.png"),
                       relit=str(out / "relit"), maps=str(out / "sample" / "maps"))
        lines += [f"centre-flash renders and map sheets (D, S, Ru, Rv, N): {out / 'sample'}",
                  f"novel flashes (top, left, bottom-right) and a rotating light: {out / 'relit'}",
                  f"exemplar | centre render video: {mp4}  (and {gif.name})",
                  f"rows: exemplar, centre render, top, left, bottom-right at six times: {out / 'strip.png'}",
                  f"maps of the last frame: {out / 'maps_last_frame.png'}"]
    else:
        size = 2 * cfg.size
        images, steps = sample_images(loaded, size, times, seed=1)
        sample_dir = out / "sample"
        write_png_sequence(images, sample_dir / "frames")
        ex = load_exemplar(exemplar, size, n, cfg.t_start, cfg.t_end)
        both = side_by_side(ex.frames[ex.index_at(times)], images)
        up = max(1, 256 // size)
        mp4, gif = write_mp4(both, out / "side_by_side.mp4", upscale=up), write_gif(both, out / "side_by_side.gif", upscale=up)
        _save_png(np.tile(images[-1], (2, 2, 1)), out / "tiled_last_frame.png", up)
        _save_png(_strip(ex.frames[ex.index_at(times)], images, picks), out / "strip.png", 2)
        summary.update(sample_size=size, solver_steps=steps, sample_frames=str(sample_dir / "frames"),
                       side_by_side_mp4=str(mp4), side_by_side_gif=str(gif), tiled=str(out / "tiled_last_frame.png"),
                       strip=str(out / "strip.png"))
        lines += [f"synthesised frames ({size}x{size}, twice the training size): {sample_dir / 'frames'}",
                  f"exemplar | synthesis video: {mp4}  (and {gif.name})",
                  f"2x2 tiling of the last frame (seamless): {out / 'tiled_last_frame.png'}",
                  f"exemplar (top) vs synthesis (bottom) at six times: {out / 'strip.png'}"]
    wall = time.perf_counter() - tic
    summary["wall_seconds"] = round(wall, 1)
    (out / "demo.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"\nndae demo ({a.kind}) finished in {wall / 60:.1f} min. Results:")
    for line in lines:
        print(f"  {line}")
    return summary


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from ode.checkpoint import RunError
    from ode.exemplar import ExemplarError
    from ode.features import WeightsError
    from ode.solve import StiffODEError
    from ode.train import NaNLossError
    from export.exr import ExportError

    try:
        {"train": cmd_train, "sample": cmd_sample, "relight": cmd_relight, "export": cmd_export,
         "demo": cmd_demo}[args.command](args)
    except (ExemplarError, ExportError, RunError, StiffODEError, NaNLossError, WeightsError, ValueError, FileNotFoundError) as e:
        print(f"ndae: error: {str(e).splitlines()[0] if str(e) else e.__class__.__name__}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\nndae: interrupted; the last checkpoint is kept (continue with --resume)", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
