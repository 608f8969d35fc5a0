"""Fuzz ndae's readers with a large budget: the targets of tests/fuzzing.py (exemplar loader, run config, export
manifest, checkpoint, EXR frame, restricted unpickler), each either loading or raising ndae's own error type.

    python benchmarks/fuzz.py [--examples N] [--target NAME ...] [--seed K]

Prints one row per target: cases tried, seconds, and cases per second; exits non-zero on the first failure (with the
shrunk failing case hypothesis prints).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import fuzzing  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--examples", type=int, default=2000, help="cases per target (default 2000)")
    p.add_argument("--target", nargs="+", choices=list(fuzzing.TARGETS), default=list(fuzzing.TARGETS))
    p.add_argument("--seed", type=int, default=None, help="derandomise (default: a fresh random run)")
    a = p.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as d:
        fx = fuzzing.make_fixtures(Path(d))
        for name in a.target:
            rows.append(fuzzing.run_target(name, fx, a.examples, seed=a.seed))
            r = rows[-1]
            print(
                f"{r['target']:12s} {r['cases']:7d} cases {r['seconds']:8.1f} s {r['cases'] / r['seconds']:8.0f}/s",
                flush=True,
            )
    total = sum(r["cases"] for r in rows)
    print(
        f"{'all':12s} {total:7d} cases {sum(r['seconds'] for r in rows):8.1f} s; no reader raised anything but its "
        f"own error type, and no fuzzed pickle ran code"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
