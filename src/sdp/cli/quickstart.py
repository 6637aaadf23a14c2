"""``sdp quickstart``: collect demos at tilt 0-15, train the cpu-small SDP, evaluate at tilt 0 / 15 / 30, print a table
of success rates with 95 % intervals and the task's chance level.

Everything goes into ``--out`` (default ``quickstart/``); running it again reuses the finished stages.
"""

from __future__ import annotations

import argparse

from ._args import key_value

COMMAND = "quickstart"
HELP = "collect demos, train the cpu-small SDP and evaluate it under table tilts, in one command"
DESCRIPTION = __doc__


# Options whose name is not the field's.
RENAMED = {"policy_overrides": "--set", "eval_tilts": "--tilts", "eval_episodes": "--episodes"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """One option per :class:`~sdp.workflows.quickstart.QuickstartConfig` field (its help and default)."""
    from sdp.workflows.quickstart import QuickstartConfig

    from ._config_args import add_config_options

    options = add_config_options(parser, QuickstartConfig, flags=RENAMED, key_value=key_value,
                                 extra={"policy_overrides": {"metavar": "KEY=VALUE"}})
    parser.set_defaults(_config_options=options)


def config_from_args(args):
    """The :class:`~sdp.workflows.quickstart.QuickstartConfig` of the command line (the config's defaults for the
    rest)."""
    from sdp.workflows.quickstart import QuickstartConfig

    from ._config_args import given_values

    try:
        return QuickstartConfig(**given_values(args, args._config_options))
    except ValueError as e:
        raise SystemExit(f"sdp quickstart: {e}") from e


def run(args) -> int:
    import logging

    from sdp.envs.success import DEFAULT_RULE
    from sdp.workflows.evaluation import chance_levels, format_table
    from sdp.workflows.quickstart import quickstart

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s", datefmt="%H:%M:%S")
    config = config_from_args(args)
    res = quickstart(config)
    label = f"{config.policy} ({config.preset or 'default'})"
    print()
    t = res.train
    print(f"{config.task}: trained on {config.demos} demos at tilt <= {config.collect_tilt:g} deg, "
          f"{config.steps} steps of batch {t.get('batch_size')}, lr {t.get('lr')}; {config.eval_episodes} evaluation "
          f"episodes per tilt level (unseen placements), success rate [95 % interval]")
    print(format_table({label: res.records}, {config.task: chance_levels(config.task)}, rule=DEFAULT_RULE))
    s = res.seconds
    print(f"time: collect {s['collect']:.0f} s, train {s['train']:.0f} s, evaluate {s['evaluate']:.0f} s, "
          f"total {s['total'] / 60:.1f} min")
    print(f"plot: {res.plot}")
    print(f"run folder: {res.run_dir} (evaluate again: sdp eval --run {res.run_dir} --task {config.task})")
    return 0
