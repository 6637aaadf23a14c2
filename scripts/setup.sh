#!/usr/bin/env bash
# Sets up a fresh machine: a virtual environment in .venv with the CPU build of PyTorch and this package (numpy 2),
# and a second one in .venv-robosuite with the robosuite extra too (the rs-* tasks: robosuite 1.5.2 holds numpy at
# 1.26 and MuJoCo under 3.10). SDP_ROBOSUITE=0 skips the second.
# GPU users: install the torch build you want into .venv first; the package accepts torch>=2.4.
# On a Linux x86-64 machine PyPI's torch wheel is the CUDA build (several GB); for the CPU build there, run
#   TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu bash scripts/setup.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}

make_env() {  # make_env DIR EXTRAS
  [ -x "$1/bin/python" ] || "$PY" -m venv "$1"
  "$1/bin/python" -m pip install -q --upgrade pip
  "$1/bin/python" -c "import torch" 2>/dev/null || \
    "$1/bin/python" -m pip install -q torch==2.13.0 ${TORCH_INDEX_URL:+--index-url "$TORCH_INDEX_URL"}
  "$1/bin/python" -m pip install -q -e ".[$2]"
}

make_env .venv dev
if [ "${SDP_ROBOSUITE:-1}" != 0 ]; then
  make_env .venv-robosuite dev,robosuite
fi
