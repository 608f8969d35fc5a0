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

# apt_install PACKAGE PURPOSE CONSEQUENCE: a system package, installed where we can (root, Debian; one apt-get
# update for all), otherwise a line saying what happens without it
apt_updated=
apt_install() {
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing $1 $2"
    { [ -n "$apt_updated" ] || { apt-get update -qq && apt_updated=1; }; } \
      && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$1" >/dev/null \
      || echo "setup: could not install $1; $3"
  else
    echo "setup: $1 not found and apt-get unavailable; $3"
  fi
}

if ! ldconfig -p 2>/dev/null | grep -q 'libLLVM-19\|libLLVM.so.19'; then
  apt_install libllvm19 "for Mitsuba's llvm_ad_rgb variant" "Mitsuba will use scalar_rgb"
fi

# the viewer's browser tests drive a real headless Chromium (Playwright comes with the test extra)
if ! command -v chromium >/dev/null 2>&1 && ! command -v chromium-browser >/dev/null 2>&1 && [ -z "${NDAE_CHROMIUM:-}" ]; then
  apt_install chromium "for the viewer's browser tests" "the viewer's browser tests will be skipped"
fi
