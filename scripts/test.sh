#!/usr/bin/env bash
# Install hybrid-cola with its test extras (pytest, ruff, ...) into .venv (fresh machine OK) and run the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
. .venv/bin/activate
python -m pip install -q --upgrade pip
# torch first: the local CPU build; a bare `torch` would pull a multi-GB CUDA build
python -m pip install -q torch==2.13.0
python -m pip install -q -e ".[test]"
# headless Chromium renders the meshcat recording in tests/viz/test_viz.py
if ! command -v chromium >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) >/dev/null 2>&1 \
    || echo "warning: could not install chromium; the render test will be skipped" >&2
fi
export MPLBACKEND=Agg
python -m pytest -p no:cacheprovider "$@"
