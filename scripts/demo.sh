#!/usr/bin/env bash
# Set up, then run `ndae demo`: train the quick RGB preset on the bundled exemplar and synthesise (about 15 minutes).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/ndae demo --out "${1:-demo_out}"
