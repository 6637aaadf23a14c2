"""``sdp compare``: several policies trained and evaluated on the same demos and seeds (:mod:`.run`), planned to fit a
time budget (:mod:`.plan`), reported as a paper-style table and a plot (:mod:`.report`); the benchmark table's cells run
resumably into records files (:mod:`.table`)."""

from .plan import (
    VARIANTS,
    CompareConfig,
    Plan,
    PolicySpec,
    equal_time_steps,
    measure_env_step,
    measure_policy,
    parse_policy_spec,
    plan_budget,
)
from .report import aggregate, plot_results, results_table
from .run import CompareResult, compare

__all__ = ["VARIANTS", "PolicySpec", "parse_policy_spec", "CompareConfig", "CompareResult", "Plan", "plan_budget",
           "compare", "results_table", "plot_results", "aggregate", "equal_time_steps", "measure_policy",
           "measure_env_step"]
