"""``sdp compare``: policy specs, the budget plan, the Markdown table and plot from given results, the orchestration."""

import json

import numpy as np
import pytest

from sdp.workflows.compare import (
    VARIANTS,
    CompareConfig,
    Plan,
    compare,
    measure_policy,
    parse_policy_spec,
    plan_budget,
    plot_results,
    results_table,
)

TINY_DIFFPO = "dp=diffpo,n_points=32,encoder_channels=8,16,encoder_out_channels=8,unet_dims=8,16,time_channels=8"
TINY_EQUIBOT = ("eb=equibot-abs,n_points=32,encoder_channels=4,8,encoder_out_channels=4,encoder_k=4,unet_dims=8,16,"
                "time_channels=8,cond_invariants=4")


def fake_records():
    rates = {("sdp", "lift"): (0.6, 0.5, 0.4), ("diffpo", "lift"): (0.3, 0.1, 0.0),
             ("sdp", "push"): (0.2, 0.2, 0.1), ("diffpo", "push"): (0.4, 0.0, 0.0)}
    recs = []
    for (label, task), vals in rates.items():
        for tilt, v in zip((0.0, 15.0, 30.0), vals):
            for seed, delta in ((0, -0.1), (1, 0.1)):  # two seeds average to v
                recs.append({"label": label, "task": task, "tilt_deg": tilt, "success_rate": v + delta,
                             "train_seed": seed})
    return recs


def test_policy_specs():
    assert parse_policy_spec("dp3-canonical").overrides == {"canonical": True}
    assert parse_policy_spec("sdp-l1").overrides == {"lmax": 1}
    s = parse_policy_spec("small=equibot-abs,unet_dims=16,32,sampler=ddim")
    assert (s.label, s.policy) == ("small", "equibot")
    assert s.overrides == {"relative_actions": False, "unet_dims": "16,32", "sampler": "ddim"}
    with pytest.raises(ValueError, match="unknown policy variant"):
        parse_policy_spec("diffusion")
    with pytest.raises(ValueError, match="unknown policy"):
        parse_policy_spec("x=nonesuch")
    with pytest.raises(ValueError, match="unique"):
        CompareConfig(policies=("sdp", "a=sdp", "a=dp3"))
    assert set(VARIANTS) >= {"sdp", "sdp-abs", "sdp-l1", "sdp-l3", "diffpo", "dp3", "dp3-canonical", "equibot",
                             "equibot-abs"}


def test_plan_without_budget_and_with_budget():
    step_s = {"sdp": 1.0, "dp3": 0.1}
    episode_s = {(p, t): 2.0 for p in step_s for t in ("lift", "push")}
    free = plan_budget(None, step_s, episode_s, n_tilts=3, n_seeds=1, steps=None, episodes=10)
    assert (free.steps, free.episodes) == (300, 10)
    # 1 h budget: evaluation 10 episodes x 3 tilts x 4 settings x 2 s = 240 s; training gets the rest at 2.2 s/step
    plan = plan_budget(3600, step_s, episode_s, n_tilts=3, n_seeds=1, steps=None, episodes=10)
    assert plan.episodes == 10 and plan.eval_s == pytest.approx(240)
    assert plan.steps == int((3600 - 240) // 2.2)
    assert plan.train_s + plan.eval_s <= 3600
    # a small budget: evaluation is cut to its share, training to the minimum (with a note)
    tight = plan_budget(200, step_s, episode_s, n_tilts=3, n_seeds=1, steps=None, episodes=10, eval_fraction=0.4)
    assert tight.episodes == 3 and tight.eval_s <= 0.4 * 200
    assert tight.steps == int((200 - tight.eval_s) // 2.2)
    low = plan_budget(100, step_s, episode_s, n_tilts=3, n_seeds=2, steps=None, episodes=10, min_steps=50)
    assert low.steps == 50 and any("minimum" in n for n in low.notes)
    fixed = plan_budget(3600, step_s, episode_s, n_tilts=3, n_seeds=1, steps=123, episodes=10)
    assert fixed.steps == 123
    careful = plan_budget(3600, step_s, episode_s, n_tilts=3, n_seeds=1, steps=None, episodes=10, safety=1.5)
    assert careful.eval_s == pytest.approx(360) and careful.steps == int((3600 - 360) // 3.3)


def test_table_matches_the_papers_layout():
    table = results_table(fake_records())
    lines = table.splitlines()
    assert lines[0] == ("| policy | lift 0° | lift 15° | lift 30° | push 0° | push 15° | push 30° | average 0° | "
                        "average 15° | average 30° |")
    assert lines[2] == "| sdp | **60** | **50** | **40** | 20 | **20** | **10** | **40** | **35** | **25** |"
    assert lines[3] == "| diffpo | 30 | 10 | 0 | **40** | 0 | 0 | 35 | 5 | 0 |"
    ties = [{**r, "success_rate": 0.0} for r in fake_records()]
    assert "**" not in results_table(ties)  # nothing is best when every value is the same
    assert len(lines) == 4
    partial = results_table(fake_records()[:6], labels=["sdp", "diffpo"], tasks=["lift"])
    assert partial.splitlines()[-1] == "| diffpo | - | - | - |"


def test_plot_is_a_png(tmp_path):
    path = plot_results(fake_records(), tmp_path / "r.png", title="t")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000


def _write_demos(path, n_demos=2, T=24, n_points=32):
    from sdp.data.demos import DemoWriter

    rng = np.random.default_rng(0)
    w = DemoWriter(path, {"task": "synthetic", "tilt_deg": 0.0})
    for _ in range(n_demos):
        pos = np.array([0.5, 0.0, 0.1]) + np.cumsum(rng.normal(0, 0.005, (T, 3)), 0)
        obs = {"point_cloud": np.concatenate([rng.uniform(-0.2, 0.2, (T, n_points, 3)) + [0.5, 0, 0],
                                              rng.uniform(0, 1, (T, n_points, 3))], -1),
               "robot0_eef_pos": pos, "robot0_eef_quat": np.tile([1.0, 0, 0, 0], (T, 1)),
               "robot0_gripper_qpos": np.tile([0.02, -0.02], (T, 1))}
        actions = np.concatenate([pos + 0.01, np.tile([np.pi, 0, 0], (T, 1)),
                                  np.where(np.arange(T)[:, None] > T / 2, 1.0, -1.0)], -1)
        w.add(obs, actions)
    w.finish()
    return path


def test_measure_policy_on_a_small_file(tmp_path):
    data = _write_demos(tmp_path / "d.hdf5")
    c = measure_policy(parse_policy_spec(TINY_DIFFPO), None, data, batch_size=4, n_envs=3)
    assert c["params"] > 1000 and c["n_points"] == 32 and c["n_action_steps"] == 8
    assert 0 < c["step_s"] < 5 and 0 < c["chunk1_s"] < 5 and 0 < c["chunk_s"] < 5


def test_compare_trains_every_policy_on_the_same_data_and_seeds(tmp_path):
    calls = {"train": [], "eval": [], "collect": []}

    def collect(config, task, n_points, path):
        calls["collect"].append((task, n_points))
        if not path.exists():
            _write_demos(path, n_points=n_points)

    def evaluate(run_dir, task, tilts, episodes, seed, **kw):
        calls["eval"].append((str(run_dir), task, tuple(tilts), episodes, seed, kw["n_envs"]))
        base = 0.5 if "dp" in str(run_dir) else 0.2
        return [{"task": task, "tilt_deg": float(t), "episodes": episodes, "successes": 1, "seed": seed,
                 "success_rate": max(0.0, base - t / 100)} for t in tilts]

    from sdp.training import train

    def train_fn(cfg):
        calls["train"].append(cfg)
        return train(cfg)

    config = CompareConfig(policies=(TINY_DIFFPO, TINY_EQUIBOT), tasks=("lift", "push"), tilts=(0, 30), demos=2,
                           preset=None, seeds=(3,), episodes=4, n_envs=2, out=str(tmp_path / "cmp"),
                           progress=False, command="sdp compare ...")
    plan = Plan(steps=2, episodes=4, train_s=0, eval_s=0, notes=[])
    result = compare(config, train_fn=train_fn, evaluate_fn=evaluate, collect_fn=collect, plan=plan)
    assert [c[0] for c in calls["collect"]] == ["lift", "push"] and {c[1] for c in calls["collect"]} == {32}
    assert len(calls["train"]) == 4
    for task in ("lift", "push"):
        cfgs = [c for c in calls["train"] if task in c.data[0]]
        assert {c.policy for c in cfgs} == {"diffpo", "equibot"}
        assert len({(c.data, c.seed, c.steps, c.batch_size, c.lr, c.max_demos) for c in cfgs}) == 1  # same for all
    assert all(c.seed == 3 and c.steps == 2 for c in calls["train"])
    assert {(e[2], e[3], e[4], e[5]) for e in calls["eval"]} == {((0.0, 30.0), 4, config.eval_seed, 2)}
    for c in calls["train"]:
        saved = json.loads((tmp_path / "cmp" / "runs").joinpath(*c.out.split("/runs/")[1].split("/"), "policy",
                                                                 "config.json").read_text())
        assert saved["policy"] == c.policy
    assert len(result.records) == 2 * 2 * 2
    text = result.markdown.read_text()
    # rates with the 95 % interval of the recorded successes (1 of 4 here); the average columns without one
    assert "| dp | **50 [5-70]** | **20 [5-70]** | **50 [5-70]** | **20 [5-70]** | **50** | **20** |" in text
    assert "| eb | 20 [5-70] | 0 [5-70] | 20 [5-70] | 0 [5-70] | 20 | 0 |" in text and "sdp compare ..." in text
    assert json.loads(result.json.read_text()) == result.records
    assert result.plot.is_file()
    # a second run in the same folder reuses the trained policies and the evaluation records
    calls["train"].clear()
    calls["eval"].clear()
    again = compare(config, train_fn=train_fn, evaluate_fn=evaluate, collect_fn=collect, plan=plan)
    assert calls["train"] == [] and calls["eval"] == []
    assert again.table == result.table


def test_cli_redraws_from_results(tmp_path, capsys):
    from sdp.cli import build_parser, main

    path = tmp_path / "results.json"
    path.write_text(json.dumps(fake_records()))
    assert main(["compare", "--from-results", str(path)]) == 0
    out = capsys.readouterr().out
    assert "| sdp | **60** |" in out and (tmp_path / "results.png").is_file()
    from sdp.cli.compare import config_from_args

    args = build_parser().parse_args(["compare", "--policies", "sdp", "dp3-canonical", "--budget", "30"])
    config = config_from_args(args)
    assert config.policies == ("sdp", "dp3-canonical") and config.budget_minutes == 30.0
    # the options come from CompareConfig: the default command line is its defaults (threads 1, as the CLI had)
    default = config_from_args(build_parser().parse_args(["compare"]))
    assert default == CompareConfig(command=default.command) and default.threads == 1
    assert config_from_args(build_parser().parse_args(["compare", "--preset", "none"])).preset is None
    with pytest.raises(SystemExit, match="unknown policy variant"):
        main(["compare", "--policies", "nonesuch", "--out", str(tmp_path / "x")])


def test_equal_time_steps_give_each_policy_the_same_minutes():
    from sdp.workflows.compare import equal_time_steps

    steps = equal_time_steps(10.0, {"sdp": 0.9, "diffpo": 0.06}, safety=1.2, min_steps=20, max_steps=50000)
    assert steps == {"sdp": int(600 // (1.2 * 0.9)), "diffpo": int(600 // (1.2 * 0.06))}
    assert equal_time_steps(1.0, {"slow": 100.0}, min_steps=20)["slow"] == 20
    plan = Plan(steps=5, episodes=2, train_s=0, eval_s=0, notes=[], steps_per_policy={"sdp": 7})
    assert plan.steps_for("sdp") == 7 and plan.steps_for("other") == 5
    with pytest.raises(ValueError, match="train_minutes"):
        CompareConfig(train_minutes=5, steps=10)


def test_compare_with_per_policy_steps_trains_each_for_its_own_steps(tmp_path):
    seen = {}

    def collect(config, task, n_points, path):
        _write_demos(path, n_points=n_points)

    def train_fn(cfg):
        seen[cfg.policy] = cfg.steps

    def evaluate(run_dir, task, tilts, episodes, seed, **kw):
        return [{"task": task, "tilt_deg": float(t), "episodes": episodes, "successes": 0, "success_rate": 0.0}
                for t in tilts]

    config = CompareConfig(policies=(TINY_DIFFPO, TINY_EQUIBOT), tasks=("lift",), tilts=(0,), demos=2, preset=None,
                           episodes=2, n_envs=2, out=str(tmp_path / "cmp"), progress=False, train_minutes=1.0)
    plan = Plan(steps=2, episodes=2, train_s=0, eval_s=0, notes=[], steps_per_policy={"dp": 30, "eb": 3})
    result = compare(config, train_fn=train_fn, evaluate_fn=evaluate, collect_fn=collect, plan=plan)
    assert seen == {"diffpo": 30, "equibot": 3}
    assert {r["label"]: r["train_steps"] for r in result.records} == {"dp": 30, "eb": 3}
    assert "dp 30, eb 3" in result.markdown.read_text()
