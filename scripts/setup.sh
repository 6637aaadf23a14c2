#!/usr/bin/env bash
# Sets up a fresh machine: a virtual environment in .venv with the CPU build of PyTorch and this package.
# GPU users: install the torch build you want into .venv first; the package accepts torch>=2.4.
# On a Linux x86-64 machine PyPI's torch wheel is the CUDA build (several GB); for the CPU build there, run
#   TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu bash scripts/setup.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -c "import torch" 2>/dev/null || \
  .venv/bin/python -m pip install -q torch==2.13.0 ${TORCH_INDEX_URL:+--index-url "$TORCH_INDEX_URL"}
.venv/bin/python -m pip install -q -e ".[dev,robosuite]"  # robosuite: the optional rs-* tasks, tested in CI
