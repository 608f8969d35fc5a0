#!/usr/bin/env bash
# Set up (or update) the project's virtual environment in .venv: Python 3.11+, the package and its test/Mitsuba
# extras. Idempotent; safe to run before every command. Mitsuba's llvm_ad_rgb variant needs a shared libLLVM 19:
# installed with apt-get where we can (root, Debian), otherwise Mitsuba falls back to scalar_rgb; likewise Chromium
# for the viewer's browser tests (skipped without it).
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-}
if [ -z "$PY" ]; then
  for c in python3.11 python3.12 python3.13 python3; do
    if command -v "$c" >/dev/null 2>&1 && "$c" -c 'import sys; sys.exit(0 if (3, 11) <= sys.version_info[:2] < (3, 14) else 1)'; then
      PY=$c; break
    fi
  done
fi
[ -n "$PY" ] || { echo "setup: need Python 3.11-3.13 (set PYTHON=...)" >&2; exit 1; }

if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $PY"
  "$PY" -m venv .venv
fi
stamp=.venv/.ndae-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  .venv/bin/python -m pip install --quiet --upgrade pip
  .venv/bin/python -m pip install --quiet -e '.[test,mitsuba,cluster]'
  touch "$stamp"
fi

if ! ldconfig -p 2>/dev/null | grep -q 'libLLVM-19\|libLLVM.so.19'; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing libllvm19 for Mitsuba's llvm_ad_rgb variant"
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libllvm19 >/dev/null) \
      || echo "setup: could not install libllvm19; Mitsuba will use scalar_rgb"
  else
    echo "setup: libLLVM 19 not found and apt-get unavailable; Mitsuba will use scalar_rgb"
  fi
fi

# the viewer's browser tests drive a real headless Chromium (Playwright comes with the test extra)
if ! command -v chromium >/dev/null 2>&1 && ! command -v chromium-browser >/dev/null 2>&1 && [ -z "${NDAE_CHROMIUM:-}" ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing chromium for the viewer's browser tests"
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
      || echo "setup: could not install chromium; the viewer's browser tests will be skipped"
  else
    echo "setup: chromium not found and apt-get unavailable; the viewer's browser tests will be skipped"
  fi
fi
