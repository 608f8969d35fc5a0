#!/usr/bin/env bash
# Set up, then run `ndae demo` (RGB by default; `--kind svbrdf` for the relightable variant), about 10-15 minutes.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/ndae demo --out demo_out "$@"  # e.g. --kind svbrdf --out demo_svbrdf
