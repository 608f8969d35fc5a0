"""A strip of trained runs next to their exemplars: for each run, the exemplar at six times (top) and the run's
sample at the same times (below; svBRDF runs: the centre-flash render), as the quality figures pair them.

    python scripts/runs_strip.py RUN [RUN ...] --out docs/direct_strip.png [--size 64] [--seed 1] [--frames 6]
"""

from __future__ import annotations

import argparse

import numpy as np
from PIL import Image

from ndae.export.media import to_uint8
from ndae.ode.exemplar import load_exemplar
from ndae.ode.sample import frame_times, load_run, sample


def pair(run: str, size: int, frames: int, seed: int) -> np.ndarray:
    """Two rows (exemplar, sample) of ``frames`` frames evenly over [t_S, t_E], ``size`` pixels high."""
    loaded = load_run(run)
    cfg = loaded.config
    times = frame_times(cfg, frames, clock=loaded.clock)
    made = sample(loaded, size, times, seed=seed).images()
    n = len(loaded.meta["exemplar_times"])
    whole = load_exemplar(loaded.meta["exemplar"], size, n, cfg.t_start, cfg.t_end).frames
    truth = whole[np.round(np.linspace(0, n - 1, frames)).astype(int)]
    gap = np.ones((size, 2, 3), np.float32)
    row = lambda images: np.concatenate([x for im in images for x in (im, gap)][:-1], axis=1)
    return np.concatenate([row(truth), np.ones((2, row(truth).shape[1], 3), np.float32), row(made)], axis=0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+")
    p.add_argument("--out", required=True)
    p.add_argument("--size", type=int, default=64)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--frames", type=int, default=6)
    a = p.parse_args()
    pairs = [pair(run, a.size, a.frames, a.seed) for run in a.runs]
    sep = np.ones((6, pairs[0].shape[1], 3), np.float32)
    strip = np.concatenate([x for pr in pairs for x in (pr, sep)][:-1], axis=0)
    Image.fromarray(to_uint8(strip)).save(a.out)
    print(f"wrote {a.out} ({len(a.runs)} runs, {a.frames} frames each)")


if __name__ == "__main__":
    main()
