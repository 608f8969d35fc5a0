"""Relighting against known truth: a synthetic svBRDF material (``ndae synth``), the svBRDF quick preset (with
``--set`` overrides) and the frame-wise svBRDF baseline trained on its centre-flash renders, then scored under the
capture flash and three novel ones (Gram / SWD against the true renders, ``ndae evaluate --relit-gt``) and on the
maps themselves: each map's per-frame mean against the truth's, as a mean absolute error over frames (the textures
are synthesised, not aligned with the truth, so per-pixel errors say nothing) and the first and last frames'.

    python benchmarks/relight.py [--material patina] [--size 64] [--frames 100] [--seed 0]
                                 [--set FIELD=VALUE]... [--baseline-frames K | --no-baseline] [--out DIR] [--json]

A flash next to the lens sees little of a rough specular lobe and almost nothing of a near-mirror's, so a model can
fit the capture flash with maps that relight wrongly; this is the benchmark that shows it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from quality import _override, with_overrides  # noqa: E402

from ndae.export.exr import read_frame  # noqa: E402
from ndae.export.outdir import OutputError, OutputFolder, written_by_ndae  # noqa: E402
from ndae.ode.features import WeightsSource  # noqa: E402
from ndae.ode.framewise import framewise  # noqa: E402
from ndae.ode.projection import SVBRDFVariant  # noqa: E402
from ndae.ode.sample import load_run, sample_maps  # noqa: E402
from ndae.ode.train import train  # noqa: E402
from ndae.pipeline.cli import _positive  # noqa: E402
from ndae.pipeline.evaluation import evaluate_runs  # noqa: E402
from ndae.scenes.synthetic import MATERIALS, write_dataset  # noqa: E402

MAPS = {"diffuse": slice(0, 3), "specular": slice(3, 6), "roughness": slice(6, 8)}


def map_means(diffuse, specular, roughness) -> np.ndarray:
    """Per frame: the mean diffuse RGB, specular RGB and roughness (u, v) over the frame (N, 8)."""
    return np.concatenate([np.asarray(m, np.float32).mean(axis=(1, 2)) for m in (diffuse, specular, roughness)], -1)


def map_errors(means: np.ndarray, truth: np.ndarray) -> dict:
    """Each map's mean absolute error over frames and channels, and its first and last frames' means."""
    out = {}
    for name, sl in MAPS.items():
        out[f"{name}_error"] = float(np.abs(means[:, sl] - truth[:, sl]).mean())
        out[f"{name}_first"] = np.round(means[0, sl].astype(float), 3).tolist()
        out[f"{name}_last"] = np.round(means[-1, sl].astype(float), 3).tolist()
    return out


def fresh_folders(out: Path) -> tuple[Path, Path, Path]:
    """The benchmark's own folders under ``out`` (the truth, the run, the baseline), each removed so that a run starts
    afresh; nothing else under ``out`` is touched, and a path of those names that ndae did not write (an output
    marker or a run's config: ``written_by_ndae``) stops it before anything is removed."""
    own = (out / "truth", out / "run", out / "framewise")
    for folder in own:
        empty = folder.is_dir() and not any(folder.iterdir())
        if folder.exists() and not empty and not written_by_ndae(folder):
            raise OutputError(
                f"--out {out}: '{folder.name}' was not written by ndae; not removed (choose another --out)"
            )
    for folder in own:
        shutil.rmtree(folder, ignore_errors=True)
    return own


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--material", choices=sorted(MATERIALS), default="patina")
    p.add_argument("--size", type=_positive, default=64)
    p.add_argument("--frames", type=_positive, default=100)
    p.add_argument("--seed", type=int, default=0, help="the training seed (the material's is 0)")
    p.add_argument("--iters", type=int, help="override the preset's iteration count")
    p.add_argument("--set", type=_override, action="append", default=[], metavar="FIELD=VALUE")
    p.add_argument("--baseline-frames", type=_positive, default=20, metavar="K")
    p.add_argument("--no-baseline", action="store_true", help="skip the frame-wise baseline (about 3 min at 64^2)")
    p.add_argument("--out", default="/tmp/ndae_relight")
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    weights = WeightsSource.from_environ(os.environ)
    try:
        truth_dir, run, base = fresh_folders(Path(a.out))
    except OutputError as e:
        p.exit(2, f"relight.py: {e}\n")
    with OutputFolder.open(truth_dir, "synth") as folder:
        info = write_dataset(a.material, folder, size=a.size, frames=a.frames, progress=False)
    truth = [read_frame(truth_dir / "maps" / f"frame_{i:04d}.exr") for i in range(a.frames)]
    true_means = map_means([m.diffuse for m in truth], [m.specular for m in truth], [m.roughness for m in truth])

    overrides = dict(a.set)
    cfg = with_overrides("svbrdf", "quick", overrides, a.seed)
    if a.size != cfg.size:
        cfg = SVBRDFVariant.with_size(cfg, a.size)
    if a.iters:
        cfg = cfg.with_iters(a.iters)
    tic = time.perf_counter()
    train(truth_dir / "exemplar", run, cfg, progress=False, weights=weights)
    train_s = time.perf_counter() - tic
    loaded = load_run(run)
    unit = np.linspace(0.0, 1.0, a.frames)
    maps, _ = sample_maps(loaded, a.size, cfg.t_start + unit * (cfg.t_end - cfg.t_start))
    rows_maps = {
        str(run): {
            "train_s": round(train_s, 1),
            "intensity": float(np.exp(loaded.model.extra["log_intensity"])),
            **map_errors(map_means(maps.diffuse, maps.specular, maps.roughness), true_means),
        }
    }

    runs = [run]
    if not a.no_baseline:
        tic = time.perf_counter()
        with OutputFolder.open(base, "baseline") as folder:
            fw = framewise(
                truth_dir / "exemplar",
                folder,
                size=a.size,
                frames=min(a.baseline_frames, a.frames),
                features=cfg.features,
                fallback=cfg.fallback_features,
                progress=False,
                weights=weights,
                kind="svbrdf",
                brdf=cfg.brdf,
                config=cfg,
            )
        saved = np.load(base / "maps.npz")
        idx = np.rint(np.asarray(fw["exemplar_times"]) * (a.frames - 1)).astype(int)
        rows_maps[str(base)] = {
            "train_s": round(time.perf_counter() - tic, 1),
            **map_errors(map_means(saved["diffuse"], saved["specular"], saved["roughness"]), true_means[idx]),
        }
        runs.append(base)

    result = evaluate_runs(runs, truth_dir / "exemplar", relit_gt=truth_dir / "relit", features="random")
    rows = [
        {
            **{k: v for k, v in r.items() if k != "novel_per_light"},
            **rows_maps[r["run"]],
            "novel_gram_per_light": {light: v["gram"] for light, v in r["novel_per_light"].items()},
        }
        for r in result["rows"]
        if r.get("run") in rows_maps
    ]
    report = {"material": a.material, "size": a.size, "frames": a.frames, "truth": info, "set": overrides, "rows": rows}
    if a.json:
        print(json.dumps(report, indent=2))
        return
    cols = ["gram", "swd", "gram_novel", "swd_novel", "diffuse_error", "specular_error", "roughness_error", "train_s"]
    print(f"{a.material} {a.size}^2, {a.frames} frames, true flash intensity {info['light_intensity']}")
    print("| method | " + " | ".join(cols) + " |")
    print("|---|" + "---|" * len(cols))
    for r in rows:
        print(f"| {r['method']} | " + " | ".join(f"{r[c]:.4g}" for c in cols) + " |")
    first_last = lambda r: ", ".join(f"{m} {r[m + '_first']} -> {r[m + '_last']}" for m in MAPS)
    print(f"truth: {first_last(map_errors(true_means, true_means))}")
    for r in rows:
        print(f"{r['method']}: {first_last(r)}; novel Gram per light {r['novel_gram_per_light']}")


if __name__ == "__main__":
    main()
