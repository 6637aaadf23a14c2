#!/usr/bin/env bash
# The tests (what CI runs after scripts/setup.sh and ruff): every test in .venv (numpy 2; the rs-* tests skip there),
# then the tests of the robosuite tasks in .venv-robosuite when it exists.
set -euo pipefail
cd "$(dirname "$0")/.."
.venv/bin/python -m pytest -q -n 2 tests
if [ -x .venv-robosuite/bin/python ]; then
  .venv-robosuite/bin/python -m pytest -q -n 2 tests/envs/test_robosuite*.py tests/envs/test_tasks.py -k "robosuite or rs-"
fi
