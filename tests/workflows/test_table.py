"""The benchmark table as data (``sdp compare --table``): a cell collected, trained with in-training selection and
evaluated into a records file, run again without work, resumed from a trained run, bad table files refused with the
entry and the key; and the shipped benchmarks/table.json says truly how every committed record was made."""

import json
import re
from pathlib import Path

import pytest

from sdp.envs.seeds import EVAL_SEEDS
from sdp.policies import policy_class
from sdp.stats import format_rate
from sdp.workflows.compare.table import cell_status, load_table, run_table, select_cells
from sdp.workflows.results import level_counts, load_records

ROOT = Path(__file__).resolve().parents[2]
TINY = {"n_points": 32, "encoder_channels": [8, 16], "encoder_out_channels": 8, "unet_dims": [8, 16],
        "time_channels": 8, "horizon": 8, "n_action_steps": 4}


def _table(path: Path, cells: list, defaults: dict | None = None) -> Path:
    path.write_text(json.dumps({"defaults": defaults or {}, "cells": cells}))
    return path


def test_a_cell_runs_into_a_records_file_and_a_second_run_does_no_work(tmp_path, monkeypatch):
    cell = {"task": "lift", "policy": "diffpo", "label": "DiffPo-C tiny", "steps": 4, "eval_every": 2,
            "tune_episodes": 1, "tune_tilts": [0], "record": "lift/diffpo_seed0.json", "preset": None,
            "overrides": TINY, "demos": 2, "demo_seed": 5, "episodes": 1, "tilts": [0, 30], "n_envs": 1}
    cells = load_table(_table(tmp_path / "table.json", [cell]))
    results, work = tmp_path / "results", tmp_path / "work"
    assert cell_status(cells[0], results, work) == "pending"
    assert run_table(cells, results, work, progress=False) == [(cells[0], "pending")]
    (rec,) = load_records(results)
    assert rec["kind"] == "policy" and rec["task"] == "lift" and rec["label"] == "DiffPo-C tiny"
    assert [lv["tilt_level_deg"] for lv in rec["levels"]] == [0.0, 30.0]
    assert all(len(lv["episodes"]) == 1 for lv in rec["levels"])
    assert rec["eval"]["seed"] == EVAL_SEEDS.start and rec["eval"]["seed_range"] == "evaluation"
    assert rec["run"]["policy_dir"] == "policy_best" and rec["run"]["steps"] == 4  # chosen on the tuning seeds
    assert rec["run"]["demos"][0]["env_args"]["seed"] == 5 and rec["run"]["demos"][0]["demos"] == 2
    assert (work / "demos" / "lift2_t15_s5.hdf5").is_file() and cell_status(cells[0], results, work) == "done"
    calls = []

    def spy(*args, **kwargs):
        calls.append(args)

    assert run_table(cells, results, work, progress=False, train_fn=spy, evaluate_fn=spy, collect_fn=spy) == \
        [(cells[0], "done")]
    assert calls == []
    # the collected file is kept as it is when asked again for as many demos (nothing is collected)
    import sdp.rollouts.collect as collect

    demos = work / "demos" / "lift2_t15_s5.hdf5"
    before = demos.read_bytes()
    monkeypatch.setattr(collect, "collect_demos", lambda *a, **k: pytest.fail("collected again"))
    assert collect.ensure_demos("lift", 2, 15.0, demos, seed=5) == 2 and demos.read_bytes() == before


def test_a_trained_run_is_only_evaluated_and_a_started_one_resumes(tmp_path):
    cells = load_table(_table(tmp_path / "t.json", [
        {"task": "push", "policy": "sdp", "label": "a", "steps": 10, "record": "push/a.json"},
        {"task": "push", "policy": "sdp", "label": "b", "steps": 10, "record": "push/b.json"}]))
    work, results = tmp_path / "work", tmp_path / "results"
    trained = work / "runs" / cells[0].run_name
    trained.mkdir(parents=True)
    (trained / "train_summary.json").write_text(json.dumps({"steps": 10}))
    started = work / "runs" / cells[1].run_name / "checkpoints"
    started.mkdir(parents=True)
    (started / "last.pt").write_bytes(b"")
    assert [cell_status(c, results, work) for c in cells] == ["trained", "started"]
    seen = {"train": [], "eval": [], "collect": []}

    def evaluate(runs, task, tilts, episodes, seed, **kw):
        seen["eval"].append((runs[0].name, kw["policy_subdir"], kw["label"], tuple(tilts), episodes, seed))

    run_table(cells, results, work, progress=False, train_fn=seen["train"].append, evaluate_fn=evaluate,
              collect_fn=lambda cell, path, progress: seen["collect"].append(path.name))
    (cfg,) = seen["train"]
    assert cfg.resume and cfg.out.endswith(cells[1].run_name) and cfg.eval_task is None and cfg.steps == 10
    assert seen["collect"] == ["push50_t15_s7000.hdf5"]
    assert [e[0] for e in seen["eval"]] == [cells[0].run_name, cells[1].run_name]
    assert seen["eval"][0][1:] == ("policy", "a", (0.0, 15.0, 30.0), 50, EVAL_SEEDS.start)


@pytest.mark.parametrize("cells, defaults, message", [
    ([{"task": "lift", "policy": "sdp", "label": "x", "steps": 5, "record": "lift/x.json", "stpes": 3}], {},
     "cell 0: unknown key(s) ['stpes']"),
    ([{"task": "lift", "policy": "sdp", "label": "x", "record": "lift/x.json"}], {},
     "cell 0: missing key(s) ['steps']"),
    ([{"task": "lift", "label": "x", "steps": 5, "record": "lift/x.json"}], {"policy": "sdp", "demos": 0},
     "cell 0: 'demos' must be an integer >= 1, got 0"),
    ([{"task": "lift", "policy": "sdp", "label": "x", "steps": 5, "record": "lift/x"}], {}, "must name a .json"),
    ([{"task": "lift", "policy": "sdp", "label": "x", "steps": 5, "record": "lift/x.json"},
      {"task": "lift", "policy": "dp3", "label": "y", "steps": 5, "record": "lift/x.json"}], {},
     "cells 0 and 1 both write lift/x.json"),
])
def test_bad_table_files_name_the_cell_and_the_key(tmp_path, cells, defaults, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        load_table(_table(tmp_path / "t.json", cells, defaults))


def test_cells_are_picked_by_task_policy_or_records_path(tmp_path):
    cells = load_table(_table(tmp_path / "t.json", [
        {"task": "lift", "policy": "sdp", "label": "x", "steps": 5, "record": "lift/sdp.json"},
        {"task": "lift", "policy": "dp3", "label": "y", "steps": 5, "record": "lift/dp3.json"},
        {"task": "push", "policy": "sdp", "label": "x", "steps": 5, "record": "push/sdp.json"}]))
    assert [c.record for c in select_cells(cells, ["lift:dp3", "push"])] == ["lift/dp3.json", "push/sdp.json"]
    assert len(select_cells(cells, ["lift"])) == 2 and select_cells(cells, None) == cells
    with pytest.raises(ValueError, match="'stack' names no cell"):
        select_cells(cells, ["stack"])


FROM_THE_DATA = {"n_arms"}  # set by `sdp train` from the demos file unless overridden


def cell_config(cell):
    """The policy config a cell builds today: its policy's preset (or defaults) with the cell's overrides."""
    cls = policy_class(cell.policy).config_class
    return (cls.preset(cell.preset) if cell.preset else cls()).with_overrides(cell.overrides)


def assert_config_remakes(rec, cell):
    """The policy config a record was trained with is the one its cell builds today: a change of a preset's
    defaults that would silently remake a committed cell differently fails here. Fields set from the data, and fields
    added after the record with the default it ran with implicitly, are not compared."""
    now = cell_config(cell).to_dict()
    then = rec["run"]["policy_config"]["config"]
    assert set(then) <= set(now), (cell.record, sorted(set(then) - set(now)))
    default = policy_class(cell.policy).config_class().to_dict()
    differ = {k: (then.get(k, "absent"), v) for k, v in now.items() if k not in FROM_THE_DATA
              and then.get(k, default[k]) != v}
    assert not differ, f"{cell.record}: the cell now builds another config (record, cell): {differ}"


def test_the_shipped_table_says_how_every_committed_record_was_made():
    cells = load_table(ROOT / "benchmarks" / "table.json")
    by_record = {c.record: c for c in cells}
    for c in cells:  # every cell's overrides are fields of its policy's config
        cell_config(c)
    checked = 0
    for rec in load_records(ROOT / "results"):
        if rec["kind"] != "policy" or rec["eval"]["seed_range"] != "evaluation" or "quickstart" in rec["_path"]:
            continue  # screens (tuning seeds) and the quickstart's own records are not cells of the table
        name = Path(rec["_path"]).relative_to(ROOT / "results").as_posix()
        assert name in by_record, f"{name}: no cell of benchmarks/table.json makes this record"
        c, run = by_record[name], rec["run"]
        tc = run["train_config"]
        assert (rec["task"], rec["label"], tc["policy"], tc["seed"], tc["steps"], tc["preset"]) == \
            (c.task, c.label, c.policy, c.seed, c.steps, c.preset), name
        assert (tc["batch_size"], tc["lr"], tc["eval_every"]) == (c.batch_size, c.lr, c.eval_every), name
        # every override the record was made with is the cell's; the cell may name more, where a preset's default
        # changed after the record (cpu-small's horizon 16 -> 32): what is equal is the config, checked next
        assert {k: c.overrides.get(k) for k in tc["policy_overrides"]} == tc["policy_overrides"], name
        assert_config_remakes(rec, c)
        (demos,) = run["demos"]
        assert (demos["demos"], demos["env_args"]["tilt_deg"], demos["env_args"]["seed"]) == \
            (c.demos, c.demo_tilt, c.demo_seed), name
        assert [lv["tilt_level_deg"] for lv in rec["levels"]] == list(c.tilts), name
        assert all(len(lv["episodes"]) == c.episodes for lv in rec["levels"]), name
        assert rec["eval"]["seed"] == EVAL_SEEDS.start, name
        checked += 1
    assert checked >= 20


def test_cli_lists_the_cells_and_their_state(tmp_path, capsys):
    from sdp.cli import main

    table = _table(tmp_path / "t.json", [
        {"task": "lift", "policy": "sdp", "label": "x", "steps": 5, "record": "lift/sdp.json"},
        {"task": "push", "policy": "dp3", "label": "y", "steps": 5, "record": "push/dp3.json"}])
    (tmp_path / "results" / "lift").mkdir(parents=True)
    (tmp_path / "results" / "lift" / "sdp.json").write_text("{}")
    assert main(["compare", "--table", str(table), "--results", str(tmp_path / "results"),
                 "--out", str(tmp_path / "work"), "--status"]) == 0
    out = capsys.readouterr().out
    assert "| lift/sdp.json | lift | sdp | x | 0 | 5 | done | (unreadable: KeyError) |" in out
    assert "| push/dp3.json | push | dp3 | y | 0 | 5 | pending |  |" in out
    shipped = ["compare", "--table", str(ROOT / "benchmarks" / "table.json"), "--results", str(ROOT / "results"),
               "--out", str(tmp_path / "work"), "--only", "push:sdp", "--status"]
    assert main(shipped) == 0
    levels = json.loads((ROOT / "results" / "push" / "sdp_seed0.json").read_text())["levels"]
    rates = "; ".join(f"{lv['tilt_level_deg']:g}: {format_rate(*level_counts(lv))} (50)" for lv in levels)
    assert f"| push/sdp_seed0.json | push | sdp | SDP (cpu-small recipe) | 0 | 4800 | done | {rates} |" in \
        capsys.readouterr().out
    with pytest.raises(SystemExit, match="--only 'stack' names no cell"):
        main(["compare", "--table", str(table), "--only", "stack", "--status"])
    with pytest.raises(SystemExit, match="not a readable JSON table file"):
        main(["compare", "--table", str(tmp_path / "missing.json"), "--status"])
