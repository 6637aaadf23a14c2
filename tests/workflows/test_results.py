"""Results as data (sdp.workflows.results): tables computed from per-episode records, docs regenerated from them."""

import json

import pytest

from sdp.envs.success import DEFAULT_RULE
from sdp.workflows import results as R


def _episodes(seed0, outcomes, hold1=None):
    hold1 = outcomes if hold1 is None else hold1
    return [{"seed": seed0 + i, "success": bool(s), "success_hold1": bool(h), "success_step": 50 if s else None,
             "first_check_step": 40 if h else None, "steps": 50 if s else 200, "tilt_deg": 1.0,
             "tilt_axis_deg": 0.0, "phases": ["grasped"] * bool(h)} for i, (s, h) in enumerate(zip(outcomes, hold1))]


def _policy(label, seed0=200_000, k=(8, 5), n=10, train_seed=0):
    levels = [{"tilt_level_deg": t, "episodes": _episodes(seed0, [1] * ki + [0] * (n - ki), [1] * min(n, ki + 1)
                                                          + [0] * (n - min(n, ki + 1)))}
              for t, ki in zip((0.0, 30.0), k)]
    return {"schema": 1, "kind": "policy", "label": label, "task": "lift", "rule": DEFAULT_RULE.to_dict(),
            "run": {"train_seed": train_seed, "steps": 2400, "cpu_minutes": 12.5},
            "eval": {"seed": seed0, "seed_range": R.check_seeds(seed0, n)}, "levels": levels}


def _chance(control, k=(0, 2), n=100):
    levels = [{"tilt_level_deg": t, "episodes": _episodes(200_000, [1] * ki + [0] * (n - ki))}
              for t, ki in zip((0.0, 30.0), k)]
    return {"schema": 1, "kind": "chance", "label": f"chance: {control}", "task": "lift", "control": control,
            "rule": DEFAULT_RULE.to_dict(), "eval": {"seed": 200_000, "seed_range": "evaluation"}, "levels": levels}


@pytest.fixture
def root(tmp_path):
    R.write_record(tmp_path / "lift" / "sdp_s0.json", _policy("sdp (cpu-small)"))
    R.write_record(tmp_path / "lift" / "sdp_s1.json", _policy("sdp (cpu-small)", k=(9, 7), train_seed=1))
    R.write_record(tmp_path / "chance" / "lift_slam.json", _chance("slam"))
    R.write_record(tmp_path / "chance" / "lift_hold.json", _chance("hold", k=(0, 0)))
    return tmp_path


def test_table_counts_come_from_the_episodes(root):
    table = R.render_table(root / "lift", root / "chance")
    rows = [line for line in table.splitlines() if line.startswith("| lift")]
    assert "80% [49-94] (10)" in rows[0] and "50% [24-76] (10)" in rows[0] and "| 0 |" in rows[0]
    assert "90% [60-98] (10)" in rows[1] and "| 1 |" in rows[1]
    # the chance row: the highest Wilson upper bound over the controls (0/100 -> 3.7 %, 2/100 -> 7.0 %)
    assert rows[2].split("|")[-3].strip() == "<= 4%" and rows[2].split("|")[-2].strip() == "<= 7%"
    hold1 = R.render_table(root / "lift", hold1=True)
    assert "90% [60-98] (10)" in hold1.splitlines()[2] and "hold-1" in hold1


def test_chance_upper_bounds(root):
    bounds = R.chance_upper_bounds("lift", root / "chance")
    assert bounds[0.0] == pytest.approx(R.wilson_interval(0, 100)[1])
    assert bounds[30.0] == pytest.approx(R.wilson_interval(2, 100)[1])
    assert R.chance_upper_bounds("push", root / "chance") == {}


def test_tables_refuse_mixed_seed_ranges(root):
    R.write_record(root / "lift" / "tuned.json", _policy("diffpo", seed0=100_000))
    with pytest.raises(ValueError, match="mix seed ranges"):
        R.render_table(root / "lift")


def test_regenerate_rewrites_blocks_and_check_finds_stale_docs(root, tmp_path):
    doc = tmp_path / "doc.md"
    doc.write_text("intro\n<!-- results:lift -->\nstale\n<!-- /results:lift -->\nmiddle\n"
                   "<!-- results:chance -->\n<!-- /results:chance -->\n<!-- results:lift:hold1 -->\n"
                   "<!-- /results:lift:hold1 -->\nend\n")
    assert R.regenerate([doc], root, check=True) == [doc] and "stale" in doc.read_text()
    assert R.regenerate([doc], root) == [doc]
    text = doc.read_text()
    assert "stale" not in text and text.startswith("intro\n") and text.endswith("end\n") and "| lift | slam |" in text
    assert "instantaneous check at any step (hold-1)" in text
    assert R.regenerate([doc], root, check=True) == []
    # a changed record makes the document stale again
    rec = json.loads((root / "lift" / "sdp_s0.json").read_text())
    rec["levels"][0]["episodes"][0]["success"] = False
    R.write_record(root / "lift" / "sdp_s0.json", rec)
    assert R.regenerate([doc], root, check=True) == [doc]


def test_load_records_refuses_other_files(tmp_path):
    (tmp_path / "x.json").write_text(json.dumps({"schema": 0}))
    with pytest.raises(ValueError, match="not a records file"):
        R.load_records(tmp_path)


def test_plot_table_draws_a_png(root, tmp_path):
    path = R.plot_table(root / "lift", tmp_path / "lift.png")
    assert path.read_bytes()[:4] == b"\x89PNG"


def test_sdp_results_chance_writes_records_the_tables_read(tmp_path, capsys):
    from sdp.cli import main

    out = tmp_path / "results"
    assert main(["results", "chance", "--task", "lift", "--episodes", "2", "--tilt", "0", "30", "--controls", "replay",
                 "frozen-gripper", "--results", str(out), "--no-progress"]) == 0
    recs = R.load_records(out / "chance")
    assert sorted(r["control"] for r in recs) == ["frozen-gripper", "replay"]
    assert all(r["eval"]["seed_range"] == "evaluation" and len(r["levels"]) == 2 for r in recs)
    bounds = R.chance_upper_bounds("lift", out / "chance")
    assert set(bounds) == {0.0, 30.0} and all(0 < b <= 1 for b in bounds.values())
    assert "| lift | replay |" in R.render_chance(out / "chance")
    with pytest.raises(SystemExit, match="unknown controls"):
        main(["results", "chance", "--task", "lift", "--controls", "nope", "--results", str(out)])


def test_failures_table_groups_failed_episodes_by_phase(root):
    text = R.render_block("lift:failures", root)
    row = next(line for line in text.splitlines() if line.startswith("| lift | sdp (cpu-small) | 0 | 0 |"))
    # 2 failures at tilt 0; the first of them passed hold-1 (and so reached "grasped" in the fixture)
    assert "| 2 of 10 | grasped: 1; none: 1 | 1 |" in row


def test_realtime_records_render_one_row_per_mode(tmp_path):
    def episodes(successes, n=10):
        return [{"seed": 100000 + e, "success": e < successes, "ticks": 100, "policy_actions": 80, "held": 20,
                 "seconds": 5.0, "tilt_deg": 0.0} for e in range(n)]

    rows = [{"mode": "sync", "ddim_steps": 8, "round_trip_ms": 250.0, "same_noise": False, "episodes": episodes(7)},
            {"mode": "rtc-replace", "ddim_steps": 8, "round_trip_ms": 250.0, "same_noise": False,
             "episodes": episodes(9)}]
    rec = R.realtime_record(tmp_path / "run", "lift", 0.0, 100000, rows, "SDP", commit="abc")
    assert rec["kind"] == "realtime" and rec["eval"]["seed_range"] == "tuning"
    R.write_record(tmp_path / "async" / "lift.json", rec)
    text = R.render_block("async:realtime", tmp_path)
    assert "| lift | SDP | 8 | 250 | sync | 7/10 = 70% [40-89] | 16.0 | 20 % |" in text
    assert "| rtc-replace | 9/10 = 90%" in text and "tuning range from 100000" in text
    with pytest.raises(ValueError, match="no realtime records"):
        R.render_realtime(tmp_path / "nothing")


def test_sdp_tasks_check_experts_writes_records_the_experts_table_reads(tmp_path, capsys):
    from sdp.cli import main

    assert main(["tasks", "--check-experts", "2", "--task", "lift", "--records", str(tmp_path / "experts")]) == 0
    rec = json.loads((tmp_path / "experts" / "lift.json").read_text())
    assert rec["kind"] == "expert" and rec["eval"]["seed_range"] == "demo" and len(rec["levels"]) == 3
    text = R.render_block("experts", tmp_path)
    assert "| lift | expert | 100% [34-100] (2) | 100% [34-100] (2) | 100% [34-100] (2) |" in text
    assert R.chance_upper_bounds("lift", tmp_path / "chance") == {}  # an expert is never a chance level


def test_plot_survives_rates_of_0_and_100_percent(tmp_path):
    recs = [{"task": "lift", "tilt_deg": t, "successes": k, "episodes": 50, "success_rate": k / 50}
            for t, k in ((0.0, 50), (15.0, 49), (30.0, 0))]  # Wilson ends equal to the rate up to rounding
    assert R.plot_success_vs_tilt({"a": recs}, tmp_path / "p.png").stat().st_size > 0


def test_a_record_of_policy_best_names_it_and_its_step(tmp_path):
    """Evaluating ``policy_best`` (chosen on the tuning seeds during training) is said in the record, with the step it
    was saved at: the best mean over the levels, the first of equals."""
    run = tmp_path / "run"
    (run / "eval").mkdir(parents=True)
    evals = [{"train_step": s, "tilt_deg": t, "success_rate": r} for s, rates in
             ((1200, (0.5, 0.1)), (2400, (0.7, 0.4)), (3600, (0.4, 0.7)), (4800, (0.6, 0.3))) for t, r in
             zip((0.0, 30.0), rates)]
    (run / "eval" / "during_training.json").write_text(json.dumps(evals))
    assert R.best_step(run) == 2400  # 2400 and 3600 tie at 0.55: the first
    records = [{"task": "lift", "tilt_deg": 0.0, "seed": 200000,
                "per_episode": [{"seed": 200000, "success": True, "steps": 50}]}]
    rec = R.policy_record(run, "lift", records, policy_subdir="policy_best")
    assert rec["run"]["policy_dir"] == "policy_best" and rec["run"]["selected_step"] == 2400
    assert "policy_dir" not in R.policy_record(run, "lift", records)["run"]
    assert R.best_step(tmp_path / "none") is None


def test_records_carry_the_training_curve_and_the_curves_table_marks_the_evaluated_step(tmp_path):
    """The closed-loop evaluations during training go into the record (``curve``), and the curves table shows each
    level's successes by step with the step of the evaluated policy in bold."""
    run = tmp_path / "run"
    (run / "eval").mkdir(parents=True)
    evals = [{"train_step": s, "tilt_deg": t, "successes": k, "episodes": 10, "success_rate": k / 10,
              "seed": 100000} for s, ks in ((1200, (2, 0)), (2400, (6, 3)), (3600, (9, 3))) for t, k in
             zip((0.0, 30.0), ks)]
    (run / "eval" / "during_training.json").write_text(json.dumps(evals))
    (run / "train_config.json").write_text(json.dumps({"policy": "sdp", "steps": 3600, "seed": 0}))
    records = [{"task": "lift", "tilt_deg": 0.0, "seed": 200000,
                "per_episode": [{"seed": 200000, "success": True, "steps": 50}]}]
    for subdir, bold in (("policy", "**3600: 9/10**"), ("policy_best", "**3600: 9/10**")):
        rec = R.policy_record(run, "lift", records, label="SDP", policy_subdir=subdir)
        assert [(c["train_step"], c["tilt_deg"], c["successes"]) for c in rec["curve"]][:3] == [
            (1200, 0.0, 2), (1200, 30.0, 0), (2400, 0.0, 6)]
        R.write_record(tmp_path / "res" / "lift" / f"{subdir}.json", rec)
        table = R.render_block("lift:curves", tmp_path / "res")
        assert "| lift | SDP | 0 | 0 | 1200: 2/10, 2400: 6/10, " + bold + " |" in table
        assert "| lift | SDP | 0 | 30 | 1200: 0/10, 2400: 3/10, **3600: 3/10** |" in table
        assert "from 100000 (tuning range)" in table
        (tmp_path / "res" / "lift" / f"{subdir}.json").unlink()
    rec = R.policy_record(run, "lift", records, label="SDP")
    rec["run"].update(policy_dir="policy_best", selected_step=2400)
    R.write_record(tmp_path / "res" / "lift" / "best.json", rec)
    assert "**2400: 6/10**, 3600: 9/10" in R.render_block("lift:curves", tmp_path / "res")
    (run / "eval" / "during_training.json").unlink()
    assert "curve" not in R.policy_record(run, "lift", records)


def test_sdp_results_warns_about_records_that_git_does_not_track(root, tmp_path, capsys):
    import shutil
    import subprocess

    from sdp.cli import main

    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    git = ["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(git[:3] + ["init", "-q"], check=True)
    subprocess.run(git + ["add", "lift/sdp_s0.json", "chance"], check=True)
    subprocess.run(git + ["commit", "-q", "-m", "records"], check=True)
    doc = tmp_path / "doc.md"
    doc.write_text("<!-- results:lift -->\n<!-- /results:lift -->\n")
    assert main(["results", "--results", str(tmp_path), "--docs", str(doc), "--figures", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "1 records file(s)" in err and "sdp_s1.json" in err and "sdp_s0.json" not in err
    subprocess.run(git + ["add", "lift/sdp_s1.json"], check=True)
    assert main(["results", "--results", str(tmp_path), "--docs", str(doc), "--figures", str(tmp_path)]) == 0
    assert "not tracked" not in capsys.readouterr().err
