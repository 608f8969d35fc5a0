"""Train the quick RGB preset on exemplars and report what a user of `ndae demo` would check.

For each exemplar: wall time of training and sampling, seconds per iteration, solver steps, loss at the start and
end, and the time-order score: the fraction of sampled frames whose colour statistics (per-channel mean and std)
are closer to the exemplar frame at the same time than to the frame at the mirrored time (t_S + t_E - t).
A model that ignores time scores about 0.5 on an asymmetric process.

    python benchmarks/quick_preset.py EXEMPLAR [EXEMPLAR ...] [--out DIR] [--iters N] [--json]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ode.config import preset  # noqa: E402
from ode.exemplar import load_exemplar  # noqa: E402
from ode.sample import frame_times, load_run, sample_images  # noqa: E402
from ode.train import train  # noqa: E402


def colour_stats(images: np.ndarray) -> np.ndarray:
    return np.concatenate([images.mean(axis=(1, 2)), images.std(axis=(1, 2))], axis=-1)


def time_order_score(samples: np.ndarray, same: np.ndarray, mirrored: np.ndarray) -> float:
    s, a, b = colour_stats(samples), colour_stats(same), colour_stats(mirrored)
    da = np.linalg.norm(s - a, axis=-1)
    db = np.linalg.norm(s - b, axis=-1)
    informative = np.linalg.norm(a - b, axis=-1) > 1e-3  # the middle frame is its own mirror
    return float(np.mean(da[informative] < db[informative]))


def run_one(exemplar: str, out: Path, iters: int | None) -> dict:
    cfg = preset("rgb", "quick")
    if iters:
        cfg = cfg.with_iters(iters)
    run = out / Path(exemplar).stem
    shutil.rmtree(run, ignore_errors=True)
    tic = time.perf_counter()
    train(exemplar, run, cfg, progress=False)
    train_s = time.perf_counter() - tic
    log = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    loaded = load_run(run)
    n = len(loaded.meta["exemplar_times"])
    times = frame_times(cfg, n)
    tic = time.perf_counter()
    samples, steps = sample_images(loaded, 2 * cfg.size, times, seed=1)
    sample_s = time.perf_counter() - tic
    ex = load_exemplar(exemplar, 2 * cfg.size, n, cfg.t_start, cfg.t_end)
    same = ex.frames[ex.index_at(times)]
    mirrored = ex.frames[ex.index_at(cfg.t_start + cfg.t_end - times)]
    losses = [r["loss"] for r in log]
    evals = [r["eval_loss"] for r in log if "eval_loss" in r]
    return {
        "exemplar": Path(exemplar).name, "iters": len(log), "train_s": round(train_s, 1),
        "s_per_iter_median": round(float(np.median([r["seconds"] for r in log[1:]])), 3),
        "steps_median": float(np.median([r["steps"] for r in log])), "loss_start": round(float(np.mean(losses[:6])), 4),
        "loss_end": round(float(np.mean(losses[-60:])), 5), "eval_loss_first": evals[0], "eval_loss_last": evals[-1],
        "sample_s": round(sample_s, 2), "sample_steps": steps, "time_order_score": time_order_score(samples, same, mirrored),
        "features": loaded.meta["feature_net"]["features"],
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("exemplars", nargs="+")
    p.add_argument("--out", default="/tmp/ndae_quick_bench")
    p.add_argument("--iters", type=int)
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    rows = [run_one(e, Path(a.out), a.iters) for e in a.exemplars]
    if a.json:
        print(json.dumps(rows, indent=2))
        return
    cols = ["exemplar", "iters", "train_s", "s_per_iter_median", "steps_median", "loss_start", "loss_end",
            "sample_s", "sample_steps", "time_order_score"]
    print(" | ".join(cols))
    for r in rows:
        print(" | ".join(str(r[c]) for c in cols))


if __name__ == "__main__":
    main()
