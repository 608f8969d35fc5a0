#!/usr/bin/env bash
# Set up, then lint (ruff check + format check) and run the whole test suite (about 27 min on 2 CPU cores).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export NDAE_OFFLINE=${NDAE_OFFLINE:-1}
.venv/bin/ruff check .
.venv/bin/ruff format --check .
exec .venv/bin/python -m pytest "$@"
