"""Peak memory of training next to the memory guard's estimate (ode.memory.train_bytes), at a few sizes.

    python benchmarks/memory.py [--iters 3]

Each row trains a preset for a few iterations in a fresh process at one size and prints its peak resident memory
(ru_maxrss) beside the estimate; the guard refuses a size whose estimate exceeds the available memory, so the
estimate should stay above the measured peak.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from ndae.ode.config import configured  # noqa: E402
from ndae.ode.memory import train_bytes  # noqa: E402

CHILD = r"""
import dataclasses, resource, sys
from ndae.ode.config import configured
from ndae.ode.train import train
kind, name, size, iters = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
cfg = configured(kind, name, size=size, iters=iters)
train(sys.argv[5], sys.argv[6], dataclasses.replace(cfg, eval_every=iters), progress=False)
print("RSS", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
"""
EXEMPLARS = {
    "rgb": ROOT / "pipeline" / "data" / "rusting_steel.webp",
    "svbrdf": ROOT / "pipeline" / "data" / "copper_patinating.webp",
}
ROWS = [
    ("rgb", "quick", 32),
    ("rgb", "quick", 64),
    ("rgb", "quick", 128),
    ("svbrdf", "quick", 64),
    ("svbrdf", "quick", 128),
    ("rgb", "paper", 32),
    ("rgb", "paper", 64),
]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iters", type=int, default=3)
    a = p.parse_args()
    print(f"{'kind':7s} {'preset':6s} {'size':>5s} {'measured GB':>12s} {'estimate GB':>12s} {'ratio':>6s}")
    for kind, name, size in ROWS:
        with tempfile.TemporaryDirectory() as d:
            r = subprocess.run(
                [
                    sys.executable,
                    "-c",
                    CHILD,
                    kind,
                    name,
                    str(size),
                    str(a.iters),
                    str(EXEMPLARS[kind]),
                    str(Path(d) / "run"),
                ],
                capture_output=True,
                text=True,
                cwd=ROOT,
                env={**os.environ, "NDAE_OFFLINE": "1"},
            )
        if r.returncode:
            print(f"{kind} {name} {size}: failed: {r.stderr.strip().splitlines()[-1]}")
            continue
        peak = int(next(line for line in r.stdout.splitlines() if line.startswith("RSS")).split()[1])
        est = train_bytes(configured(kind, name, size=size))
        print(f"{kind:7s} {name:6s} {size:5d} {peak / 1e9:12.2f} {est / 1e9:12.2f} {est / peak:6.2f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
