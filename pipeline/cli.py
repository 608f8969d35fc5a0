"""The ``ndae`` command line: train, sample, relight, demo. Every expected failure is one line on stderr and exit
code 2."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from ndae.ode.config import PRESET_NAMES
from ndae.renderer.geometry import NOVEL_LIGHTS

from .commands import sample_args, sample_run, write_relit

BUNDLED = {
    "rgb": Path(__file__).parent / "data" / "rusting_steel.webp",
    "svbrdf": Path(__file__).parent / "data" / "copper_patinating.webp",
}

# the demo's training stops here at the latest, so that the whole demo fits 15 min (RGB) / 20 min (svBRDF); the
# quick RGB preset trains in about 10 min on 2 cores
DEMO_TRAIN_BUDGET_S = {"rgb": 13 * 60, "svbrdf": 18 * 60}
DEMO_FPS = 20.0


def _positive(v: str) -> int:
    n = int(v)
    if n <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {v}")
    return n


def _seed(v: str) -> int:
    n = int(v)
    if n < 0:
        raise argparse.ArgumentTypeError(f"must be zero or a positive integer, got {v}")
    return n


def _keyframes(v: str) -> int:
    n = int(v)
    if n < 2:
        raise argparse.ArgumentTypeError(f"must be at least 2 (the first and the last frame), got {v}")
    return n


def _fraction(v: str) -> float:
    x = float(v)
    if not math.isfinite(x) or not 0 < x <= 1:
        raise argparse.ArgumentTypeError(f"must be a fraction in (0, 1], got {v}")
    return x


def _share(v: str) -> float:
    x = float(v)
    if not math.isfinite(x) or not 0 <= x < 1:
        raise argparse.ArgumentTypeError(f"must be a share in [0, 1), got {v}")
    return x


def _odd(v: str) -> int:
    n = int(v)
    if n < 1 or n % 2 == 0:
        raise argparse.ArgumentTypeError(f"must be an odd number of frames (1, 3, 5, ...), got {v}")
    return n


def _cap(v: str) -> float:
    x = float(v)
    if not math.isfinite(x) or not (x == 0 or x >= 1):
        raise argparse.ArgumentTypeError(f"must be 0 (no bound) or at least 1, got {v}")
    return x


def _port(v: str) -> int:
    n = int(v)
    if not 0 <= n <= 65535:
        raise argparse.ArgumentTypeError(f"must be a port number 0-65535 (0: a free one), got {v}")
    return n


def _positive_float(v: str) -> float:
    x = float(v)
    if not math.isfinite(x) or x <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {v}")
    return x


def _nonnegative_float(v: str) -> float:
    x = float(v)
    if not math.isfinite(x) or x < 0:
        raise argparse.ArgumentTypeError(f"must be zero or a positive number, got {v}")
    return x


def _fps(v: str) -> float:
    x = float(v)
    if not math.isfinite(x) or x <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number of frames per second, got {v}")
    return x


class _Parser(argparse.ArgumentParser):
    """Usage errors are one line too (the usage itself is in --help)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="ndae",
        description="Neural Differential Appearance Equations: learn and "
        "synthesise time-varying textures as neural ODEs.",
    )
    sub = p.add_subparsers(dest="command", required=True)
    shared = _shared_options()
    for add in (_add_train, _add_sampling, _add_svbrdf_outputs, _add_evaluation, _add_view, _add_batch, _add_demo):
        add(sub, shared)
    return p


def _shared_options() -> dict[str, argparse.ArgumentParser]:
    """Options several commands take, as argparse parents: ``writes`` (every command that writes a folder or file),
    ``sampling`` (the run, size, frames and seed that fix a sampled sequence), ``video`` and ``mitsuba``."""
    writes = _Parser(add_help=False)
    writes.add_argument(
        "--overwrite",
        action="store_true",
        help="write into a non-empty folder (or over a file) ndae did not write; only ndae's own file "
        "names are replaced, nothing else there is touched",
    )
    sampling = _Parser(add_help=False)
    sampling.add_argument("--size", type=_positive, help="spatial size (default: the exemplar size)")
    sampling.add_argument("--frames", type=_positive, help="frames over [t_S, t_E] (default: as many as the exemplar)")
    sampling.add_argument(
        "--seed", type=_seed, default=0, help="the sampling seed: the same seed, size and frames give the same maps"
    )
    video = _Parser(add_help=False)
    video.add_argument("--fps", type=_fps, default=20.0, help="frames per second of the videos (default 20)")
    mitsuba = _Parser(add_help=False)
    mitsuba.add_argument(
        "--variant",
        choices=["scalar_rgb", "llvm_ad_rgb"],
        help="Mitsuba variant (default: llvm_ad_rgb where libLLVM works, else scalar_rgb)",
    )
    return {"writes": writes, "sampling": sampling, "video": video, "mitsuba": mitsuba}


def _add_train(sub, shared) -> None:
    t = sub.add_parser("train", help="learn an appearance ODE from an exemplar time-lapse")
    t.add_argument("exemplar", help="GIF / animated WebP / MP4, or a folder of PNG/JPG/EXR frames")
    t.add_argument("--kind", choices=["rgb", "svbrdf"], default="rgb")
    t.add_argument("--out", required=True, help="run folder (config.json, checkpoint.ndae, log.jsonl, previews/)")
    t.add_argument(
        "--preset",
        choices=PRESET_NAMES,
        default="quick",
        help="quick: ~10 min on 2 CPU cores; long: more work, ~20 min (RGB: twice the quick size) / ~25 min (svBRDF: "
        "twice the width) on 2 cores; direct: the zeroth-order model (no ODE: no warm-up frames, no transfer), ~3-5 "
        "min on 2 cores; paper: the paper's, for a GPU",
    )
    t.add_argument(
        "--iters",
        type=_positive,
        help="total iterations (default: the preset's; with --resume: continue up to this many)",
    )
    t.add_argument("--size", type=_positive, help="training resolution (default: the preset's)")
    t.add_argument("--seed", type=_seed, default=0)
    t.add_argument(
        "--features",
        choices=["auto", "vgg19", "random", "pca"],
        help="feature network (default: the preset's; pca: built from the exemplar's patches)",
    )
    t.add_argument("--brdf", choices=["anisotropic", "isotropic"], help="svBRDF model (default: anisotropic)")
    t.add_argument(
        "--order",
        type=int,
        choices=[0, 1],
        help="1: the appearance ODE (every preset's but direct); 0: the same network maps noise and time straight to "
        "the appearance",
    )
    t.add_argument(
        "--keyframes",
        type=_keyframes,
        default=0,
        metavar="K",
        help="train on K frames evenly spaced in time (first and last kept), with their true times",
    )
    t.add_argument(
        "--until",
        type=_fraction,
        default=1.0,
        metavar="U",
        help="train on the frames up to this fraction of the time range only (e.g. 0.6; default 1)",
    )
    t.add_argument(
        "--retime",
        type=_share,
        metavar="SHARE",
        help="spread the frames over the run's time by how much they change as well as by their own times (e.g. "
        "0.5: half and half; for time-lapses that change in bursts); sampled sequences keep the exemplar's timing "
        "(default: the preset's: 0.5 for RGB quick and long unless --keyframes / --until, else 0)",
    )
    t.add_argument(
        "--retime-window",
        type=_odd,
        metavar="W",
        help="measure the retiming's change on each pixel's running median over W frames (odd), so that a flash or "
        "a dark frame shorter than W//2+1 frames takes no time from the rest (default: the preset's, 1: the frames "
        "as captured)",
    )
    t.add_argument(
        "--retime-cap",
        type=_cap,
        metavar="X",
        help="bound each frame interval of the retiming at X times its own share of the time (X >= 1), so one jump "
        "(a first frame unlike the rest) leaves the process its time (default: the preset's, 0: no bound)",
    )
    t.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its last checkpoint, with its saved config",
    )


def _add_sampling(sub, shared) -> None:
    s = sub.add_parser(
        "sample",
        parents=[shared["writes"], shared["sampling"], shared["video"]],
        help="synthesise a new instance from a trained run",
    )
    s.add_argument("run")
    s.add_argument("--out", required=True)
    s.add_argument("--warmup", action="store_true", help="also write the warm-up frames from t_I")

    x = sub.add_parser(
        "transfer",
        parents=[shared["writes"], shared["video"]],
        help="run a trained process on a new picture (dynamics transfer, no retraining)",
    )
    x.add_argument("run")
    x.add_argument("image", help="the picture the process starts from at t_S (PNG, JPG, EXR, ...)")
    x.add_argument("--out", required=True, help="folder as `ndae sample` writes, plus target.png and transfer.json")
    x.add_argument(
        "--size",
        type=_positive,
        help="resize the picture's centre square to this (default: its own side, centre-cropped to a multiple the "
        "network accepts)",
    )
    x.add_argument("--frames", type=_positive, help="frames over [t_S, t_E] (default: as many as the exemplar)")
    x.add_argument("--seed", type=_seed, default=0, help="the noise of the latent channels (as in `ndae sample`)")


def _add_svbrdf_outputs(sub, shared) -> None:
    r = sub.add_parser(
        "relight",
        parents=[shared["writes"], shared["sampling"], shared["video"], shared["mitsuba"]],
        help="render a trained svBRDF run's maps under novel flash positions",
    )
    r.add_argument("run")
    r.add_argument("--out", required=True, help="one folder of numbered PNGs (and an MP4) per light")
    r.add_argument(
        "--light",
        nargs="+",
        default=list(NOVEL_LIGHTS),
        metavar="L",
        help="top, left, bottom-right, centre or X,Y in the z = 1 plane (default: top left bottom-right)",
    )
    r.add_argument("--rotating", action="store_true", help="also a video under a light circling the camera")
    r.add_argument(
        "--renderer",
        choices=["jax", "mitsuba"],
        default="jax",
        help="jax: the in-house renderer; mitsuba: the ndae BSDF plugin from exported EXR maps",
    )
    r.add_argument("--spp", type=_positive, default=16, help="Mitsuba samples per pixel")

    e = sub.add_parser(
        "export",
        parents=[shared["writes"], shared["sampling"]],
        help="write a trained svBRDF run's maps as an EXR sequence + manifest",
    )
    e.add_argument("run")
    e.add_argument("--out", required=True, help="folder: frame_NNNN.exr, manifest.json (and png/ with --png)")
    e.add_argument("--half", action="store_true", help="half-float channels instead of float32")
    e.add_argument("--png", type=int, choices=[8, 16], help="also write 8- or 16-bit PNG map sets per frame")
    e.add_argument(
        "--mitsuba-xml",
        action="store_true",
        help="also write ndae_bsdf.xml: a Mitsuba fragment with the ndae BSDF of any frame (parameter 'frame')",
    )

    g = sub.add_parser(
        "render",
        parents=[shared["writes"], shared["video"], shared["mitsuba"]],
        help="Mitsuba renders over time: the flat flash-lit sample or a teaser 3D scene",
    )
    g.add_argument("source", metavar="RUN_OR_EXPORT", help="an svBRDF run folder or an `ndae export` folder")
    g.add_argument(
        "--scene",
        default="teaser",
        help="teaser (default), flash (the flat sample under a flash) or a Mitsuba 3 scene file FILE.xml (with --bsdf)",
    )
    g.add_argument("--bsdf", metavar="ID", help="scene file: the BSDF (or the shape whose BSDF) the material replaces")
    g.add_argument("--mesh", help="any mesh with UVs trimesh reads (OBJ, PLY, glTF/GLB), framed automatically")
    g.add_argument("--envmap", help="--mesh: an EXR or HDR environment map to light it (default: a soft key light)")
    g.add_argument(
        "--uv-scale", type=_positive_float, default=1.0, help="scene file or mesh: repeat the maps K times per UV unit"
    )
    g.add_argument("--loop", action="store_true", help="play forward then back, for a clip that loops")
    g.add_argument("--out", required=True, help="FILE.mp4 (FILE.gif, FILE_triptych.png and FILE.json next to it)")
    g.add_argument("--spp", type=_positive, help="samples per pixel (default: 32 teaser / 16 flash; 4 in scalar_rgb)")
    g.add_argument(
        "--frames", type=_positive, help="output frames, evenly in time over the sequence (default: one per frame)"
    )
    g.add_argument("--res", help="WxH (default: 384x216 teaser, 160x90 in scalar_rgb; flash: the map size)")
    g.add_argument("--light", default="centre", help="flash scene: the light, as for relight (default: centre)")
    g.add_argument("--size", type=_positive, help="from a run: map size to export (default: the exemplar size)")
    g.add_argument("--seed", type=_seed, default=0, help="from a run: the sampling seed")


def _add_evaluation(sub, shared) -> None:
    v = sub.add_parser(
        "evaluate",
        parents=[shared["writes"]],
        help="the paper's metrics (Gram, SWD, non-straightness) for one or more runs",
    )
    v.add_argument("runs", nargs="+", metavar="RUN", help="ndae runs (rgb, svbrdf) and/or frame-wise baseline runs")
    v.add_argument("--exemplar", required=True, help="the exemplar the runs were trained on")
    v.add_argument("--relit-gt", help="svBRDF: folder with top/, left/, bottom-right/ ground-truth relit frames")
    v.add_argument("--out", required=True, help="metrics JSON file")
    v.add_argument("--features", choices=["auto", "vgg19", "random"], help="feature network (default: auto)")
    v.add_argument("--seed", type=_seed, default=0)
    v.add_argument(
        "--table",
        choices=["runs", "ablation"],
        default="runs",
        help="runs: one row per run (default); ablation: the supplement's Tab. S1 (ours, zeroth order, key frames, "
        "isotropic; RGB and svBRDF blocks, centre and novel columns) as Markdown",
    )

    y = sub.add_parser(
        "synth", parents=[shared["writes"]], help="a synthetic dynamic material with relit ground truth (see --list)"
    )
    y.add_argument("name", nargs="?", help="rust, varnish or patina")
    y.add_argument("--list", action="store_true", help="list the materials")
    y.add_argument("--out", help="folder: exemplar/, relit/{top,left,bottom-right}/, maps/ (EXR), synth.json")
    y.add_argument("--size", type=_positive, default=128)
    y.add_argument("--frames", type=_positive, default=100)
    y.add_argument("--seed", type=_seed, default=0)

    b = sub.add_parser(
        "baseline",
        parents=[shared["writes"]],
        help="baselines to compare with; `framewise`: per-frame texture optimisation",
    )
    b.add_argument("method", choices=["framewise"])
    b.add_argument("exemplar")
    b.add_argument(
        "--out", required=True, help="baseline run folder (config.json, frames/; svbrdf: relit/<light>/, maps.npz)"
    )
    b.add_argument(
        "--kind",
        choices=["rgb", "svbrdf"],
        default="rgb",
        help="rgb: optimise each frame's image; svbrdf: each frame's maps and flash intensity, rendered under the "
        "capture flash against a flash-lit exemplar (a per-frame svBRDF capture that relights)",
    )
    b.add_argument("--brdf", choices=["anisotropic", "isotropic"], default="anisotropic", help="svbrdf: the BRDF")
    b.add_argument(
        "--resume",
        action="store_true",
        help="go on with the frames an interrupted baseline in --out finished (same settings); its result is the "
        "uninterrupted one's",
    )
    b.add_argument("--size", type=_positive, default=32)
    b.add_argument("--frames", type=_positive, help="frames (default: the exemplar's, at most 100)")
    b.add_argument("--iters", type=_positive, default=200, help="optimisation steps per frame")
    b.add_argument(
        "--features",
        choices=["auto", "vgg19", "random", "pca"],
        help="the loss's features (default auto: VGG-19, else the random fallback; pca: the exemplar's own, as the "
        "quick RGB preset's fallback)",
    )
    b.add_argument("--seed", type=_seed, default=0)


def _add_view(sub, shared) -> None:
    w = sub.add_parser(
        "view",
        parents=[shared["writes"], shared["sampling"]],
        help="an interactive WebGL2 viewer (time, light, maps, tiling) in the browser",
    )
    w.add_argument(
        "source", metavar="RUN_OR_EXPORT", help="a run folder, an `ndae export` folder, or a viewer folder to serve"
    )
    w.add_argument("--out", help="viewer folder: index.html, view.js, view.json, maps/ (default: SOURCE_view)")
    w.add_argument("--serve", action="store_true", help="serve the folder on 127.0.0.1 until Ctrl-C")
    w.add_argument("--port", type=_port, default=0, help="port for --serve (default: a free one)")


def _add_batch(sub, shared) -> None:
    bt = sub.add_parser("batch", help="train (sample, export, evaluate) many exemplars as Ray tasks, resumably")
    bt.add_argument("source", help="a folder of exemplars (files, frame folders) or a manifest (.json / .toml)")
    bt.add_argument("--out", required=True, help="batch root: ROOT/<name>/{run,sample,export}, ROOT/summary.json")
    bt.add_argument(
        "--kind",
        choices=["auto", "rgb", "svbrdf"],
        default="auto",
        help="for exemplars without their own (auto: the manifest must say; a folder cannot)",
    )
    bt.add_argument("--preset", choices=PRESET_NAMES, default="quick")
    bt.add_argument(
        "--address", default="local", help="local (start Ray here), auto (the running cluster) or HOST:PORT"
    )
    bt.add_argument("--iters", type=_positive, help="as in `ndae train`, for exemplars without their own")
    bt.add_argument("--size", type=_positive, help="as in `ndae train`, for exemplars without their own")
    bt.add_argument("--seed", type=_seed, help="as in `ndae train`, for exemplars without their own")
    bt.add_argument("--cpus-per-run", type=_positive_float, default=1.0, help="Ray CPUs per task (default 1)")
    bt.add_argument("--gpus-per-run", type=_nonnegative_float, default=0.0, help="Ray GPUs per task (default 0)")
    bt.add_argument("--max-retries", type=_seed, default=2, help="retries of a task whose worker dies (default 2)")
    bt.add_argument(
        "--export", action="store_true", help="svBRDF exemplars: also the EXR sequence (ROOT/<name>/export)"
    )
    bt.add_argument("--evaluate", action="store_true", help="also `ndae evaluate` each run (ROOT/<name>/metrics.json)")
    bt.add_argument("--dry-run", action="store_true", help="print the plan and each exemplar's state; run nothing")


def _add_demo(sub, shared) -> None:
    d = sub.add_parser(
        "demo", parents=[shared["writes"]], help="the whole pipeline on a bundled exemplar, sized for a CPU"
    )
    d.add_argument("--out", default="demo_out")
    d.add_argument(
        "--kind",
        choices=["rgb", "svbrdf"],
        default="rgb",
        help="rgb: rusting steel texture; svbrdf: flash-lit patinating copper, relit",
    )
    d.add_argument("--iters", type=_positive, help="override the quick preset's iteration count")
    d.add_argument("--size", type=_positive, help=argparse.SUPPRESS)
    d.add_argument("--exemplar", help=argparse.SUPPRESS)


def cmd_train(a) -> dict:
    from ndae.ode.checkpoint import check_resumable
    from ndae.ode.config import configured, preset_order
    from ndae.ode.train import train

    identity = dict(order=preset_order(a.kind, a.preset) if a.order is None else a.order)
    identity.update(keyframes=a.keyframes, until=a.until)
    if a.resume and (Path(a.out) / "config.json").exists():  # another kind of run fails before the preset is built
        check_resumable(Path(a.out), argparse.Namespace(kind=a.kind, **identity))
    cfg = configured(
        a.kind,
        a.preset,
        size=a.size,
        seed=a.seed,
        features=a.features,
        brdf=a.brdf,
        iters=a.iters,
        retime=a.retime,
        retime_window=a.retime_window,
        retime_cap=a.retime_cap,
        **identity,
    )
    res = train(a.exemplar, a.out, cfg, resume=a.resume, extend_to=a.iters if a.resume else None, weights=a.weights)
    if "teacher" in res:
        t = res["teacher"]
        print(f"teacher (zeroth order): {t['iters_done']}/{t['iters_total']} iterations in {t['run']}")
    print(
        f"trained {res['iters_done']}/{res['iters_total']} iterations, final loss {res['final_loss']}, "
        f"features {res['features']}; run in {a.out}"
    )
    return res


def cmd_sample(a) -> dict:
    from ndae.export.outdir import OutputFolder

    out = OutputFolder.open(a.out, "sample", overwrite=a.overwrite)
    loaded, size, times = sample_args(a)
    with out:
        info, _ = sample_run(loaded, size, times, a.seed, out, a.fps)
    where = ", ".join(f"{name}/" for name in ("frames", "centre", "maps") if name in info)
    print(
        f"sampled {len(times)} frames at {size}x{size} in {info['seconds']:.1f} s ({info['solver_steps']} solver "
        f"steps) -> {out.root}/ ({where} and videos)"
    )
    return info


def _demo_train(a, kind: str):
    from ndae.ode.checkpoint import CONFIG
    from ndae.ode.config import configured
    from ndae.ode.train import train

    exemplar = Path(a.exemplar) if a.exemplar else BUNDLED[kind]
    run = Path(a.out) / "run"
    cfg = configured(kind, "quick", size=a.size, iters=a.iters)
    print(
        f"ndae demo: training the quick {kind} preset ({cfg.iters} iterations at {cfg.size}x{cfg.size}) on "
        f"{exemplar.name}"
    )
    budget = DEMO_TRAIN_BUDGET_S[kind]
    res = train(exemplar, run, cfg, resume=(run / CONFIG).exists(), time_budget=budget, weights=a.weights)
    if res["iters_done"] < res["iters_total"]:
        print(
            f"ndae demo: stopped training at {res['iters_done']}/{res['iters_total']} iterations after "
            f"{budget // 60} min (this machine is slower than the preset assumes); "
            f"`ndae demo` again resumes it"
        )
    return exemplar, run, cfg


def _strip(rows, picks):
    """One row per sequence, the frames at ``picks`` side by side."""
    import numpy as np

    return np.concatenate([np.concatenate(list(r[picks]), axis=1) for r in rows], axis=0)


def _save_png(image, path: Path, scale: int) -> None:
    from PIL import Image

    from ndae.export.media import to_uint8

    h, w = image.shape[:2]
    Image.fromarray(to_uint8(image)).resize((w * scale, h * scale), Image.NEAREST).save(path)


def cmd_demo(a) -> dict:
    from ndae.export.outdir import OutputFolder

    tic = time.perf_counter()
    with OutputFolder.open(a.out, "demo", overwrite=a.overwrite) as files:
        return _demo(a, files, tic)


def _demo(a, files, tic: float) -> dict:
    import numpy as np

    from ndae.ode.checkpoint import write_json
    from ndae.ode.sample import frame_times, load_run

    exemplar, run, cfg = _demo_train(a, a.kind)
    loaded = load_run(run)
    n = len(loaded.meta["exemplar_times"])
    times = frame_times(cfg, n, clock=loaded.clock)
    picks = np.linspace(0, n - 1, 6).round().astype(int)
    summary = {
        "kind": a.kind,
        "run": str(run),
        "train_iterations": loaded.iteration,
        "features": loaded.meta["feature_net"]["features"],
    }
    lines = [f"run folder (config, checkpoint, log, previews): {run}"]
    more, more_lines = DEMO_OUTPUTS[a.kind](loaded, exemplar, cfg, times, picks, files)
    summary.update(more)
    lines += more_lines
    wall = time.perf_counter() - tic
    summary["wall_seconds"] = round(wall, 1)
    write_json(files.path("demo.json"), summary)
    print(f"\nndae demo ({a.kind}) finished in {wall / 60:.1f} min. Results:")
    for line in lines:
        print(f"  {line}")
    return summary


def _demo_svbrdf(loaded, exemplar, cfg, times, picks, files) -> tuple[dict, list[str]]:
    """The svBRDF demo's outputs: sample/ and relit/ as `ndae sample` and `ndae relight` write them, the exemplar |
    centre-render video and the strip of exemplar, centre and novel flashes."""
    import numpy as np

    from ndae.export.media import side_by_side, video_upscale, write_gif, write_mp4
    from ndae.ode.exemplar import load_exemplar
    from ndae.renderer.geometry import LIGHTS, rotating_lights

    out, n = files.root, len(times)
    size = cfg.size  # the exemplar's own size: the flash geometry (and so the highlight) is comparable
    ex = load_exemplar(exemplar, size, n, cfg.t_start, cfg.t_end)
    info, sampled = sample_run(loaded, size, times, 1, files.within("sample"), DEMO_FPS)
    named = [(l, np.broadcast_to(np.asarray(LIGHTS[l], np.float32), (n, 2))) for l in NOVEL_LIGHTS]
    named.append(("rotating", np.asarray(rotating_lights(n))))
    relit = write_relit(loaded, sampled["maps"], named, files.within("relit"), DEMO_FPS)
    centre = sampled["centre"]
    both = side_by_side(ex.frames[ex.index_at(times)], centre)
    up = video_upscale(size)
    mp4 = write_mp4(both, files.path("side_by_side.mp4"), upscale=up)
    gif = write_gif(both, files.path("side_by_side.gif"), upscale=up)
    rows = [ex.frames[ex.index_at(times)], centre] + [relit[l] for l in NOVEL_LIGHTS]
    _save_png(_strip(rows, picks), files.path("strip.png"), 2)
    _save_png(sampled["sheets"][picks[-1]], files.path("maps_last_frame.png"), 2)
    summary = dict(
        sample_size=size,
        solver_steps=info["solver_steps"],
        light_intensity=info["light_intensity"],
        side_by_side_mp4=str(mp4),
        side_by_side_gif=str(gif),
        strip=str(out / "strip.png"),
        relit=str(out / "relit"),
        maps=str(out / "sample" / "maps"),
    )
    lines = [
        f"centre-flash renders and map sheets (D, S, Ru, Rv, N): {out / 'sample'}",
        f"novel flashes (top, left, bottom-right) and a rotating light: {out / 'relit'}",
        f"exemplar | centre render video: {mp4}  (and {gif.name})",
        f"rows: exemplar, centre render, top, left, bottom-right at six times: {out / 'strip.png'}",
        f"maps of the last frame: {out / 'maps_last_frame.png'}",
    ]
    return summary, lines


def _demo_rgb(loaded, exemplar, cfg, times, picks, files) -> tuple[dict, list[str]]:
    """The RGB demo's outputs: frames at twice the training size, the exemplar | synthesis video, a 2x2 tiling and
    the strip."""
    import numpy as np

    from ndae.export.media import side_by_side, video_upscale, write_gif, write_mp4, write_png_sequence
    from ndae.ode.exemplar import load_exemplar
    from ndae.ode.sample import sample_images

    out, n = files.root, len(times)
    size = 2 * cfg.size
    images, steps = sample_images(loaded, size, times, seed=1)
    sample_dir = out / "sample"
    write_png_sequence(images, files.sequence("sample/frames", len(images)))
    # the exemplar at the training size, shown twice as large: the same texture scale as the synthesis, which
    # covers four times the area (the exemplar resized to 64^2 would show its features at twice the scale)
    ex = load_exemplar(exemplar, cfg.size, n, cfg.t_start, cfg.t_end)
    ex_frames = np.repeat(np.repeat(ex.frames[ex.index_at(times)], 2, axis=1), 2, axis=2)
    both = side_by_side(ex_frames, images)
    up = video_upscale(size)
    mp4 = write_mp4(both, files.path("side_by_side.mp4"), upscale=up)
    gif = write_gif(both, files.path("side_by_side.gif"), upscale=up)
    _save_png(np.tile(images[-1], (2, 2, 1)), files.path("tiled_last_frame.png"), up)
    _save_png(_strip([ex_frames, images], picks), files.path("strip.png"), 2)
    summary = dict(
        sample_size=size,
        solver_steps=steps,
        sample_frames=str(sample_dir / "frames"),
        side_by_side_mp4=str(mp4),
        side_by_side_gif=str(gif),
        tiled=str(out / "tiled_last_frame.png"),
        strip=str(out / "strip.png"),
    )
    lines = [
        f"synthesised frames ({size}x{size}, twice the training size): {sample_dir / 'frames'}",
        f"exemplar | synthesis video: {mp4}  (and {gif.name})",
        f"2x2 tiling of the last frame (seamless): {out / 'tiled_last_frame.png'}",
        f"exemplar (top) vs synthesis (bottom) at six times: {out / 'strip.png'}",
    ]
    return summary, lines


DEMO_OUTPUTS = {"rgb": _demo_rgb, "svbrdf": _demo_svbrdf}  # what the demo writes after training, by kind


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from ndae.ode.features import WeightsSource

    args.weights = WeightsSource.from_environ(os.environ)  # the environment is read here, at the edge, only
    from ndae.export.exr import ExportError
    from ndae.ode.checkpoint import RunError
    from ndae.ode.exemplar import ExemplarError
    from ndae.ode.features import WeightsError
    from ndae.ode.solve import StiffODEError
    from ndae.ode.train import NaNLossError

    from .batch import cmd_batch
    from .evaluation import cmd_baseline, cmd_evaluate, cmd_synth
    from .svbrdf import cmd_export, cmd_relight, cmd_render
    from .transfer import cmd_transfer
    from .view import cmd_view

    try:
        {
            "train": cmd_train,
            "sample": cmd_sample,
            "transfer": cmd_transfer,
            "relight": cmd_relight,
            "export": cmd_export,
            "render": cmd_render,
            "evaluate": cmd_evaluate,
            "synth": cmd_synth,
            "baseline": cmd_baseline,
            "demo": cmd_demo,
            "view": cmd_view,
            "batch": cmd_batch,
        }[args.command](args)
    except (ExemplarError, ExportError, RunError, StiffODEError, NaNLossError, WeightsError, ValueError) as e:
        print(f"ndae: error: {str(e).splitlines()[0] if str(e) else e.__class__.__name__}", file=sys.stderr)
        return 2
    except OSError as e:  # a disk that is full or read-only, a path that vanished while ndae wrote
        where = f"{e.filename}: " if e.filename else ""
        print(f"ndae: error: {where}{e.strerror or str(e).splitlines()[0] or e.__class__.__name__}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\nndae: interrupted; the last checkpoint is kept (continue with --resume)", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
