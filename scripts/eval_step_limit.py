"""`sdp eval` with the task's episode step limit replaced: a diagnostic of whether failures are time-outs.

    python scripts/eval_step_limit.py STEPS [sdp eval arguments ...]

Every environment the evaluation makes gets ``max_episode_steps = STEPS`` (the registered limit otherwise); nothing
else changes. Use it on tuning seeds and label the records with the limit: a rate under another limit is not a cell of
the benchmark's table (the table's limits are the tasks' own, docs/benchmark.md).
"""

from __future__ import annotations

import sys

from sdp.cli import main
from sdp.envs.env import TableEnvBase


def with_limit(steps: int):
    """Every environment class below :class:`TableEnvBase` sets ``max_episode_steps = steps`` after its task, in this
    process; returns a function that undoes it."""
    original = TableEnvBase._set_task

    def _set_task(self, *args, **kwargs):
        original(self, *args, **kwargs)
        self.max_episode_steps = steps

    TableEnvBase._set_task = _set_task

    def undo() -> None:
        TableEnvBase._set_task = original

    return undo


if __name__ == "__main__":
    if len(sys.argv) < 2 or not sys.argv[1].isdigit() or int(sys.argv[1]) < 1:
        sys.exit("usage: python scripts/eval_step_limit.py STEPS [sdp eval arguments ...] (STEPS an integer >= 1)")
    with_limit(int(sys.argv[1]))
    sys.exit(main(["eval", *sys.argv[2:]]))
