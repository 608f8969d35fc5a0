"""The ``ndae`` command line: train, sample, demo. Every expected failure is one line on stderr and exit code 2."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

BUNDLED_EXEMPLAR = Path(__file__).parent / "data" / "rusting_steel.webp"
DEMO_TRAIN_BUDGET_S = 11 * 60  # the demo's training stops here at the latest, so that the whole demo fits 15 min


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

    d = sub.add_parser("demo", help="the whole pipeline on the bundled exemplar, sized for a CPU")
    d.add_argument("--out", default="demo_out")
    d.add_argument("--iters", type=_positive, help="override the quick preset's iteration count")
    d.add_argument("--size", type=_positive, help=argparse.SUPPRESS)
    d.add_argument("--exemplar", default=str(BUNDLED_EXEMPLAR), help=argparse.SUPPRESS)
    return p


def cmd_train(a) -> dict:
    from ode.checkpoint import check_kind
    from ode.config import preset
    from ode.train import train

    if a.resume and (Path(a.out) / "config.json").exists():
        check_kind(Path(a.out), a.kind)
    cfg = preset(a.kind, a.preset)
    changes = {"seed": a.seed}
    if a.size:
        m = cfg.unet.multiple
        if a.size % m:
            raise ValueError(f"--size {a.size} must be a multiple of {m} for this network")
        changes["size"] = a.size
    if a.features:
        changes["features"] = a.features
    cfg = dataclasses.replace(cfg, **changes)
    if a.iters:
        cfg = cfg.with_iters(a.iters)
    res = train(a.exemplar, a.out, cfg, resume=a.resume, extend_to=a.iters if a.resume else None)
    print(f"trained {res['iters_done']}/{res['iters_total']} iterations, final loss {res['final_loss']}, "
          f"features {res['features']}; run in {a.out}")
    return res


def cmd_sample(a) -> dict:
    from export.media import write_gif, write_mp4, write_png_sequence
    from ode.checkpoint import write_json
    from ode.sample import frame_times, load_run, sample_images

    loaded = load_run(a.run)
    cfg = loaded.config
    size = a.size or cfg.size
    n = a.frames or len(loaded.meta.get("exemplar_times", [])) or cfg.frames
    times = frame_times(cfg, n, warmup=a.warmup)
    tic = time.perf_counter()
    images, steps = sample_images(loaded, size, times, seed=a.seed)
    seconds = time.perf_counter() - tic
    out = Path(a.out)
    write_png_sequence(images, out / "frames")
    up = max(1, 256 // size)
    write_mp4(images, out / "sample.mp4", fps=a.fps, upscale=up)
    write_gif(images, out / "sample.gif", fps=a.fps, upscale=up)
    info = {"run": str(Path(a.run).resolve()), "iteration": loaded.iteration, "size": size, "seed": a.seed,
            "times": [round(float(t), 6) for t in times], "solver_steps": steps, "seconds": round(seconds, 3)}
    write_json(out / "sample.json", info)
    print(f"sampled {len(times)} frames at {size}x{size} in {seconds:.1f} s ({steps} solver steps) -> {out}/frames, "
          f"{out}/sample.mp4, {out}/sample.gif")
    return info


def cmd_demo(a) -> dict:
    import numpy as np

    from export.media import side_by_side, write_gif, write_mp4, write_png_sequence
    from ode.checkpoint import CONFIG
    from ode.config import preset
    from ode.exemplar import load_exemplar
    from ode.sample import frame_times, load_run, sample_images
    from ode.train import train

    tic = time.perf_counter()
    out = Path(a.out)
    run = out / "run"
    cfg = preset("rgb", "quick")
    if a.size:
        cfg = dataclasses.replace(cfg, size=a.size)
    if a.iters:
        cfg = cfg.with_iters(a.iters)
    print(f"ndae demo: training the quick RGB preset ({cfg.iters} iterations at {cfg.size}x{cfg.size}) on "
          f"{Path(a.exemplar).name}")
    res = train(a.exemplar, run, cfg, resume=(run / CONFIG).exists(), time_budget=DEMO_TRAIN_BUDGET_S)
    if res["iters_done"] < res["iters_total"]:
        print(f"ndae demo: stopped training at {res['iters_done']}/{res['iters_total']} iterations after "
              f"{DEMO_TRAIN_BUDGET_S // 60} min (this machine is slower than the preset assumes); "
              f"`ndae demo` again resumes it")
    loaded = load_run(run)
    n = len(loaded.meta["exemplar_times"])
    times = frame_times(cfg, n)
    size = 2 * cfg.size
    images, steps = sample_images(loaded, size, times, seed=1)
    sample_dir = out / "sample"
    write_png_sequence(images, sample_dir / "frames")
    ex = load_exemplar(a.exemplar, size, n, cfg.t_start, cfg.t_end)
    both = side_by_side(ex.frames[ex.index_at(times)], images)
    up = max(1, 256 // size)
    mp4 = write_mp4(both, out / "side_by_side.mp4", upscale=up)
    gif = write_gif(both, out / "side_by_side.gif", upscale=up)
    from PIL import Image

    from export.media import to_uint8

    tiled = np.tile(images[-1], (2, 2, 1))
    Image.fromarray(to_uint8(tiled)).resize((2 * size * up, 2 * size * up), Image.NEAREST).save(out / "tiled_last_frame.png")
    picks = np.linspace(0, n - 1, 6).round().astype(int)
    strip = np.concatenate([np.concatenate(list(ex.frames[ex.index_at(times[picks])]), axis=1),
                            np.concatenate(list(images[picks]), axis=1)], axis=0)
    Image.fromarray(to_uint8(strip)).resize((strip.shape[1] * 2, strip.shape[0] * 2), Image.NEAREST).save(out / "strip.png")
    wall = time.perf_counter() - tic
    summary = {"wall_seconds": round(wall, 1), "run": str(run), "sample_frames": str(sample_dir / "frames"),
               "side_by_side_mp4": str(mp4), "side_by_side_gif": str(gif), "tiled": str(out / "tiled_last_frame.png"),
               "strip": str(out / "strip.png"), "train_iterations": loaded.iteration,
               "sample_size": size, "solver_steps": steps, "features": loaded.meta["feature_net"]["features"]}
    (out / "demo.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"\nndae demo finished in {wall / 60:.1f} min. Results:")
    print(f"  run folder (config, checkpoint, log, previews): {run}")
    print(f"  synthesised frames ({size}x{size}, twice the training size): {sample_dir / 'frames'}")
    print(f"  exemplar | synthesis video: {mp4}  (and {gif.name})")
    print(f"  2x2 tiling of the last frame (seamless): {out / 'tiled_last_frame.png'}")
    print(f"  exemplar (top) vs synthesis (bottom) at six times: {out / 'strip.png'}")
    return summary


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from ode.checkpoint import RunError
    from ode.exemplar import ExemplarError
    from ode.features import WeightsError
    from ode.solve import StiffODEError
    from ode.train import NaNLossError

    try:
        {"train": cmd_train, "sample": cmd_sample, "demo": cmd_demo}[args.command](args)
    except (ExemplarError, RunError, StiffODEError, NaNLossError, WeightsError, ValueError, FileNotFoundError) as e:
        print(f"ndae: error: {str(e).splitlines()[0] if str(e) else e.__class__.__name__}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\nndae: interrupted; the last checkpoint is kept (continue with --resume)", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
