"""Quality per CPU minute: train a preset on each exemplar from scratch, sample, and print the quality figures
(metrics.figures) with Gram / SWD / non-straightness, solver steps and wall time, next to baselines measured in
the same run: exemplar frame 0 repeated (static) and, with ``--framewise``, the frame-wise baseline in the same
model (``--kind svbrdf``: each frame's maps optimised through the capture flash's render).

    python benchmarks/quality.py EXEMPLAR [EXEMPLAR ...] [--kind rgb|svbrdf] [--preset quick]
                                 [--seeds K [--first-seed S]] [--iters N] [--set FIELD=VALUE]...
                                 [--framewise [--framewise-frames K]] [--samples K] [--out DIR] [--json]
    python benchmarks/quality.py --rescore RUN [RUN ...] [--samples K] [--json]

Frames are sampled at the training size (svBRDF: centre-flash renders at the exemplar size) with as many frames
as the exemplar has, and paired with the exemplar resized to that size. ``--framewise-frames K`` optimises the
frame-wise baseline on K frames evenly spaced in time (scored against the same K exemplar frames): Gram and SWD are
means over frames, so K of 100 estimate them at K/100 of the cost (about 40 minutes for 100 frames at 64^2).

``--samples K`` scores K sampled sequences of each run (sampling seeds 1..K) and reports each figure's mean, with
the spread of Gram and SWD: one sequence's Gram varies by about a tenth from one sampling seed to the next, as much
as two settings often differ. ``--seeds K`` (K > 1) adds a row of each figure's mean over the K training seeds, with
Gram's and SWD's spread across them and the wall-time spread: a training seed moves Gram by more than a sampling
seed does (melting_honey's long preset: by a third). ``--rescore`` scores trained run folders instead of training
(the exemplar is the one the run trained on).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from ndae.metrics import by_time, non_straightness, realism  # noqa: E402
from ndae.metrics.figures import COLUMNS as FIGURE_COLUMNS  # noqa: E402
from ndae.metrics.figures import Figures, figures  # noqa: E402
from ndae.ode.config import TrainConfig, preset, with_brdf  # noqa: E402
from ndae.ode.exemplar import load_exemplar  # noqa: E402
from ndae.ode.features import WeightsSource, load_features  # noqa: E402
from ndae.ode.sample import frame_times, load_run, sample_images  # noqa: E402
from ndae.ode.train import train  # noqa: E402
from ndae.pipeline.cli import _positive  # noqa: E402

COLUMNS = [
    *FIGURE_COLUMNS,
    ("gram", "Gram"),
    ("swd", "SWD"),
    ("gram_std", "Gram sd"),
    ("swd_std", "SWD sd"),
    ("non_straightness", "non-str"),
    ("solver_steps", "steps"),
    ("train_s", "train s"),
    ("steps_per_iter_last", "steps/it"),
]


def scores(features, frames: np.ndarray, exemplar: np.ndarray) -> dict:
    r = realism(features, frames, exemplar)
    return {
        **figures(frames, exemplar).to_dict(),
        "gram": r["gram"],
        "swd": r["swd"],
        "gram_by_time": by_time(r["gram_per_frame"]),
        "non_straightness": non_straightness(features, frames),
    }


def _override(text: str) -> tuple[str, object]:
    key, eq, value = text.partition("=")
    if not eq or key not in {f.name for f in dataclasses.fields(TrainConfig)}:
        raise argparse.ArgumentTypeError(f"expected FIELD=VALUE with a TrainConfig field, got {text!r}")
    return key, json.loads(value)


def with_overrides(kind: str, preset_name: str, overrides: dict, seed: int = 0) -> TrainConfig:
    """The preset with ``overrides`` (plain JSON values, so ``phases`` can be a list of phase objects), checked; a
    ``brdf`` override also sets the latent's channel count (``with_brdf``)."""
    base = preset(kind, preset_name)
    if "brdf" in overrides:
        base = with_brdf(base, overrides["brdf"])
    cfg = TrainConfig.from_dict({**base.to_dict(), "seed": seed, **overrides})
    cfg.check()
    return cfg


def _tag(overrides: dict) -> str:
    """The overrides in a run's name and its table row (a structured value by its field name only)."""
    return "".join(f" {k}={v}" if not isinstance(v, (list, dict)) else f" {k}=..." for k, v in overrides.items())


def mean_scores(rows: list[dict]) -> dict:
    """The mean of several samples' scores: every number and ``gram_by_time`` part averaged, ``solver_steps`` the
    most any sample took, ``first_frame_passes`` judged on the mean first frame; with more than one sample, the
    spread (standard deviation) of Gram and SWD and each sample's own figures."""
    out = {}
    for key, value in rows[0].items():
        values = [r[key] for r in rows]
        if key == "solver_steps":
            out[key] = max(values)
        elif isinstance(value, bool):
            continue
        elif isinstance(value, list):
            out[key] = np.mean(values, axis=0).tolist()
        else:
            out[key] = float(np.mean(values))
    fields = {f.name for f in dataclasses.fields(Figures)}
    out["first_frame_passes"] = Figures(**{k: out[k] for k in fields}).first_frame_passes
    if len(rows) > 1:
        out["samples"] = len(rows)
        out["gram_std"], out["swd_std"] = (float(np.std([r[k] for r in rows])) for k in ("gram", "swd"))
        keep = [k for k, _ in COLUMNS if k in rows[0]] + ["gram", "swd"]
        out["per_sample"] = [{k: r[k] for k in dict.fromkeys(keep)} for r in rows]
    return out


def seed_mean(rows: list[dict]) -> dict:
    """Several training seeds' rows of one exemplar and method as one row: each figure's mean over the seeds (each
    seed's own row may already be a mean over samples), the spread (standard deviation) of Gram and SWD across the
    seeds, the most solver steps any seed took and the wall-time spread (slowest over fastest run): a training seed
    moves Gram by more than most settings do, so presets are compared on these rows."""

    def number(v) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    skip = {"seed", "samples", "gram_std", "swd_std"}
    kept = [
        {k: v for k, v in r.items() if k not in skip and (number(v) or (isinstance(v, list) and all(map(number, v))))}
        for r in rows
    ]
    out = mean_scores(kept)
    seeds = [r["seed"] for r in rows]
    out["per_seed"] = [{"seed": s, **one} for s, one in zip(seeds, out.pop("per_sample", []))]
    out.pop("samples", None)
    times = [r["train_s"] for r in rows if r.get("train_s")]
    return {
        "exemplar": rows[0]["exemplar"],
        "method": f"{rows[0]['method']}, mean of {len(rows)} seeds (Gram / SWD sd across seeds)",
        "seed": f"{min(seeds)}-{max(seeds)}",
        "seeds": len(rows),
        **out,
        **({"train_spread": round(max(times) / min(times), 3)} if len(times) == len(rows) else {}),
    }


def score_run(run: Path, features, samples: int = 1) -> tuple[dict, np.ndarray]:
    """Sample a trained run at its training size (sampling seeds 1..samples, as many frames as its exemplar has)
    and score every sample against the exemplar it trained on; returns the mean scores and the exemplar frames."""
    loaded = load_run(run)
    cfg = loaded.config
    n = len(loaded.meta["exemplar_times"])
    ex = load_exemplar(loaded.meta["exemplar"], cfg.size, n, cfg.t_start, cfg.t_end).frames
    tic = time.perf_counter()
    rows = []
    for seed in range(1, samples + 1):
        frames, steps = sample_images(loaded, cfg.size, frame_times(cfg, n, clock=loaded.clock), seed=seed)
        rows.append({"solver_steps": steps, **scores(features, frames, ex)})
    return {"sample_s": round(time.perf_counter() - tic, 1), **mean_scores(rows)}, ex


def train_and_score(
    exemplar: str,
    kind: str,
    preset_name: str,
    seed: int,
    iters: int | None,
    out: Path,
    features,
    overrides: dict | None = None,
    samples: int = 1,
) -> tuple[dict, np.ndarray]:
    cfg = with_overrides(kind, preset_name, overrides or {}, seed)
    if iters:
        cfg = cfg.with_iters(iters)
    tag = _tag(overrides or {}).replace(" ", "_").replace("=", "").replace("...", "")
    run = out / f"{Path(exemplar).stem}_{kind}_{preset_name}{tag}_s{cfg.seed}"
    shutil.rmtree(run, ignore_errors=True)
    tic = time.perf_counter()
    done = train(exemplar, run, cfg, progress=False, weights=WeightsSource.from_environ(os.environ))
    train_s = time.perf_counter() - tic
    log = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    scored, ex = score_run(run, features, samples)
    row = {
        "exemplar": Path(exemplar).stem,
        "method": f"ndae {kind} {preset_name}" + _tag(overrides or {}),
        "seed": cfg.seed,
        "iters": len(log),
        "train_s": round(train_s, 1),
        "teacher_s": done["teacher"]["seconds"] if "teacher" in done else None,  # part of train_s
        "steps_per_iter_last": float(np.median([r["steps"] for r in log[-50:]])),
        **scored,
    }
    return row, ex


def rescore(runs: list[str], features, samples: int) -> list[dict]:
    """The rows of trained run folders (each then its exemplar's static baseline, once per exemplar and size)."""
    rows, statics = [], {}
    for run in runs:
        scored, ex = score_run(Path(run), features, samples)
        meta = json.loads((Path(run) / "config.json").read_text())
        name = Path(meta["exemplar"]).stem
        rows.append({"exemplar": name, "method": f"run {Path(run).name}", "seed": meta.get("seed"), **scored})
        statics.setdefault((name, ex.shape), ex)
    for (name, _), ex in statics.items():
        rows.append({"exemplar": name, "method": "static (frame 0 repeated)", **_static(features, ex)})
    return rows


def _static(features, ex: np.ndarray) -> dict:
    return scores(features, np.repeat(ex[:1], len(ex), axis=0), ex)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("exemplars", nargs="+", help="exemplar files (with --rescore: trained run folders)")
    p.add_argument("--rescore", action="store_true", help="score the trained run folders given instead of training")
    p.add_argument(
        "--samples",
        type=_positive,
        default=1,
        metavar="K",
        help="score K sampled sequences of each run (sampling seeds 1..K) and report the means (default 1)",
    )
    p.add_argument("--kind", choices=["rgb", "svbrdf"], default="rgb")
    p.add_argument("--preset", default="quick")
    p.add_argument(
        "--seeds",
        type=_positive,
        default=1,
        metavar="K",
        help="train K seeds of each exemplar (K > 1: and a row of their means)",
    )
    p.add_argument("--first-seed", type=int, default=0, metavar="S", help="the first of them (default 0)")
    p.add_argument("--iters", type=int, help="override the preset's iteration count")
    p.add_argument(
        "--set",
        type=_override,
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a config field (JSON value), e.g. --set order=0 --set keyframes=5 or --set phases='[...]'",
    )
    p.add_argument("--framewise", action="store_true", help="also the frame-wise baseline (slow: ~10 min at 32^2)")
    p.add_argument(
        "--framewise-frames",
        type=_positive,
        metavar="K",
        help="the frame-wise baseline on K evenly spaced frames (default: all)",
    )
    p.add_argument("--out", default="/tmp/ndae_quality")
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    weights = WeightsSource.from_environ(os.environ)
    features = load_features("auto", seed=0, quiet=True, weights=weights)  # one fixed feature net for every row
    if a.rescore and (a.framewise or a.set or a.iters):
        p.error("--rescore scores trained runs: --framewise, --set and --iters do not apply")
    rows = rescore(a.exemplars, features, a.samples) if a.rescore else []
    for exemplar in [] if a.rescore else a.exemplars:
        ex = None
        for seed in range(a.first_seed, a.first_seed + a.seeds):
            row, ex = train_and_score(
                exemplar, a.kind, a.preset, seed, a.iters, Path(a.out), features, dict(a.set), a.samples
            )
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
        if a.seeds > 1:
            rows.append(seed_mean(rows[-a.seeds :]))
        name = Path(exemplar).stem
        rows.append(
            {
                "exemplar": name,
                "method": "static (frame 0 repeated)",
                **_static(features, ex),
            }
        )
        if a.framewise:
            from ndae.export.outdir import OutputFolder
            from ndae.ode.framewise import framewise, load_framewise

            folder = Path(a.out) / f"{name}_framewise"
            shutil.rmtree(folder, ignore_errors=True)
            k = min(a.framewise_frames or len(ex), len(ex))
            # the baseline optimises the loss the measured runs trained on (the preset with its --set overrides)
            cfg = with_overrides(a.kind, a.preset, dict(a.set))
            with OutputFolder.open(folder, "baseline") as out:
                info = framewise(
                    exemplar,
                    out,
                    size=ex.shape[1],
                    frames=k,
                    features=cfg.features,
                    fallback=cfg.fallback_features,
                    progress=False,
                    weights=weights,
                    kind=a.kind,
                    brdf=cfg.brdf,
                    config=cfg,
                )
            target = ex if k == len(ex) else load_exemplar(exemplar, ex.shape[1], k, 0.0, 1.0).frames
            rows.append(
                {
                    "exemplar": name,
                    "method": f"frame-wise {a.kind} ({info['feature_net']['features']}"
                    + (")" if k == len(ex) else f", {k} of {len(ex)} frames)"),
                    "train_s": info["seconds"],
                    **scores(features, load_framewise(folder)[1], target),
                }
            )
    if a.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"features: {features.info['features']}")
    fmt = lambda v: "-" if v is None else (f"{v:.3g}" if isinstance(v, float) else str(v))
    table = [["exemplar", "method", "seed"] + [c[1] for c in COLUMNS]]
    table += [[r["exemplar"], r["method"], fmt(r.get("seed"))] + [fmt(r.get(k)) for k, _ in COLUMNS] for r in rows]
    widths = [max(len(t[i]) for t in table) for i in range(len(table[0]))]
    for i, t in enumerate(table):
        print(" | ".join(c.ljust(w) for c, w in zip(t, widths)))
        if i == 0:
            print("-|-".join("-" * w for w in widths))


if __name__ == "__main__":
    main()
