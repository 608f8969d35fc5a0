"""The supplement's ablation (its Tab. S1), measured: train the variants of a preset on one RGB and one flash-lit
exemplar, evaluate them together and print the table (``ndae evaluate --table ablation``).

    python benchmarks/ablation.py [--rgb EXEMPLAR] [--svbrdf EXEMPLAR] [--preset quick] [--iters N]
                                  [--keyframes 5] [--out DIR] [--readme README.md]

RGB: ours, the zeroth-order model, five key frames. svBRDF: ours, five key frames, the isotropic BRDF. Runs already
finished in ``--out`` are reused and unfinished ones resumed, so the script can be stopped and started again.
``--readme`` replaces the table between ``<!-- ablation:begin -->`` and ``<!-- ablation:end -->``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from pathlib import Path

from ndae.ode.checkpoint import CHECKPOINT, checkpoint_iteration
from ndae.ode.config import configured
from ndae.ode.features import WeightsSource
from ndae.ode.train import train
from ndae.pipeline.cli import BUNDLED, _positive
from ndae.pipeline.cli import main as ndae


def variants(kind: str, keyframes: int) -> dict[str, dict]:
    """Run name -> the options of ``ndae train`` that make the variant."""
    third = {"zeroth": {"order": 0}} if kind == "rgb" else {"isotropic": {"brdf": "isotropic"}}
    return {"ours": {}, "keyframes": {"keyframes": keyframes}, **third}


def train_variant(exemplar: Path, kind: str, options: dict, run: Path, preset: str, iters: int | None) -> float:
    """Train (or finish) one run; returns the seconds this call trained."""
    cfg = configured(kind, preset, iters=iters, **options)
    done = checkpoint_iteration(run / CHECKPOINT) if (run / CHECKPOINT).exists() else None
    if done is not None and done >= cfg.iters:
        return 0.0
    tic = time.perf_counter()
    train(exemplar, run, cfg, resume=(run / "config.json").exists(), weights=WeightsSource.from_environ(os.environ))
    return time.perf_counter() - tic


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rgb", default=str(BUNDLED["rgb"]))
    p.add_argument("--svbrdf", default=str(BUNDLED["svbrdf"]))
    p.add_argument("--preset", default="quick")
    p.add_argument("--iters", type=_positive)
    p.add_argument("--keyframes", type=_positive, default=5)
    p.add_argument("--out", default="ablation_out")
    p.add_argument("--readme")
    a = p.parse_args()
    out = Path(a.out)
    seconds, tables = {}, []
    for kind, exemplar in (("rgb", a.rgb), ("svbrdf", a.svbrdf)):
        runs = []
        for name, options in variants(kind, a.keyframes).items():
            run = out / f"{kind}_{name}"
            seconds[run.name] = round(train_variant(Path(exemplar), kind, options, run, a.preset, a.iters), 1)
            runs.append(str(run))
        metrics = out / f"{kind}_metrics.json"
        code = ndae(
            ["evaluate", *runs, "--exemplar", exemplar, "--out", str(metrics), "--table", "ablation", "--overwrite"]
        )
        if code:
            sys.exit(code)
        tables.append((kind, Path(exemplar).name, json.loads(metrics.read_text())["ablation_markdown"]))
    text = "\n\n".join(f"**{kind}** on {name} ({a.preset} preset):\n\n{table}" for kind, name, table in tables)
    (out / "ablation.md").write_text(text + "\n")
    (out / "train_seconds.json").write_text(json.dumps(seconds, indent=2) + "\n")
    print(text)
    if a.readme:
        readme = Path(a.readme)
        block = f"<!-- ablation:begin -->\n{text}\n<!-- ablation:end -->"
        new, n = re.subn(
            r"<!-- ablation:begin -->.*?<!-- ablation:end -->", lambda _: block, readme.read_text(), flags=re.S
        )
        if n != 1:
            sys.exit(f"{readme}: no <!-- ablation:begin --> ... <!-- ablation:end --> block to replace")
        readme.write_text(new)


if __name__ == "__main__":
    main()
