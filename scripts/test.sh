#!/usr/bin/env bash
# Set up, then run the whole test suite (about 10 minutes on 2 CPU cores).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export NDAE_OFFLINE=${NDAE_OFFLINE:-1}
exec .venv/bin/python -m pytest "$@"
