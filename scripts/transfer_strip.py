"""The README's dynamics-transfer strip: a trained rusting_steel run's process on three new plates (another piece of
steel, a gold plate and a silver plate made from the bundled exemplar's first frame), one row each.

    python scripts/transfer_strip.py RUN --out docs/transfer_strip.png [--size 64] [--work DIR]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

from ndae.ode.exemplar import load_exemplar
from ndae.pipeline.cli import BUNDLED
from ndae.pipeline.cli import main as ndae


def plates(size: int) -> dict[str, np.ndarray]:
    """Three metal-like pictures from the bundled exemplar's clean first frame."""
    steel = load_exemplar(BUNDLED["rgb"], size, 2, 0.0, 1.0).frames[0]
    grey = steel.mean(axis=-1, keepdims=True)
    return {
        "steel (rotated)": np.rot90(steel).copy(),
        "gold": np.clip(grey * np.asarray([0.95, 0.78, 0.42]) + np.asarray([0.1, 0.06, 0.0]), 0, 1),
        "silver": np.clip((grey - grey.mean()) * 1.4 + 0.78, 0, 1) * np.ones(3),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run")
    p.add_argument("--out", required=True)
    p.add_argument("--size", type=int, default=64)
    p.add_argument("--work", help="keep the transfer folders here (default: a temporary folder)")
    a = p.parse_args()
    work = Path(a.work or tempfile.mkdtemp())
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    for i, (name, picture) in enumerate(plates(a.size).items()):
        target = work / f"plate_{i}.png"
        Image.fromarray((picture * 255 + 0.5).astype(np.uint8)).save(target)
        out = work / f"transfer_{i}"
        code = ndae(["transfer", a.run, str(target), "--out", str(out), "--frames", "6", "--overwrite"])
        if code:
            raise SystemExit(code)
        frames = [np.asarray(Image.open(out / "frames" / f"frame_{k:04d}.png")) for k in range(6)]
        gap = np.full((a.size, 4, 3), 255, np.uint8)
        rows.append(np.concatenate([np.asarray(Image.open(target)), gap, *frames], axis=1))
        print(f"{name}: {out}")
    strip = np.concatenate(rows, axis=0)
    Image.fromarray(strip).resize((strip.shape[1] * 2, strip.shape[0] * 2), Image.NEAREST).save(a.out)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
