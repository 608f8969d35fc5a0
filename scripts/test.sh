#!/usr/bin/env bash
# Set up, then lint (ruff check + format check) and run the whole test suite (about 15 min on 2 CPU cores).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export NDAE_OFFLINE=${NDAE_OFFLINE:-1}
.venv/bin/ruff check .
.venv/bin/ruff format --check .
# one pytest-xdist worker per CPU, at most 8 (each holds its own JAX; NDAE_TEST_WORKERS=N to choose, 0 runs in this
# process), whole test modules per worker so that their module fixtures (trained tiny runs) are made once
cpus=$(nproc)
exec .venv/bin/python -m pytest -n "${NDAE_TEST_WORKERS:-$((cpus < 8 ? cpus : 8))}" --dist loadfile "$@"
