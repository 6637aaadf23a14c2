"""``sdp eval`` on tiny trained runs: JSON records and the PNG plot; runner results normalised into records."""

import json

import numpy as np
import pytest
import torch
from _demo_files import write_demo_file

import sdp.rollouts.records as records
import sdp.workflows.evaluation as evaluate
import sdp.workflows.results as R
from sdp.cli import main
from sdp.rollouts.records import records_from_result
from sdp.training import TrainConfig, train


def scripted_runner(policy, task, tilts, episodes, seed, video=0, video_dir=None, steps=5, **runner_options):
    """A stand-in for the benchmark runner: drives ``policy`` through ``select_action`` on a toy scene (all episodes
    in one batch), then declares success for a fixed, seed-dependent set of episodes that shrinks with the tilt."""
    out = []
    A, N = policy.config.n_arms, policy.config.n_points
    for tilt in tilts:
        rng = np.random.default_rng([seed, int(tilt)])
        policy.reset()
        obs = {"point_cloud": torch.rand(episodes, N, 6, generator=torch.Generator().manual_seed(seed)),
               "ee_pos": torch.zeros(episodes, A, 3), "ee_rot": torch.eye(3).expand(episodes, A, 3, 3).clone(),
               "gripper": torch.full((episodes, A, 1), 0.04)}
        for _ in range(steps):
            act = policy.select_action(obs)
            assert act.shape == (episodes, A, 13)
            obs["ee_pos"] = act[..., :3]
        success = [bool(rng.random() < 1.0 - tilt / 45.0) for _ in range(episodes)]
        out.append({"tilt_deg": tilt, "successes": success, "mean_steps": float(steps)})
        if video and video_dir:
            from pathlib import Path

            Path(video_dir).mkdir(parents=True, exist_ok=True)
            for e in range(min(video, episodes)):
                (Path(video_dir) / f"{task}_tilt{tilt:g}_ep{e}.gif").write_bytes(b"GIF89a")
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    demos = write_demo_file(root / "demos.hdf5", lengths=(12, 15), n_points=32)
    dirs = []
    for seed in (0, 1):
        out = root / f"tiny_seed{seed}"
        from sdp.policies import POLICIES

        POLICIES["tiny"] = "_tiny_policy:TinyPolicy"
        train(TrainConfig(data=[str(demos)], out=str(out), policy="tiny", steps=10, batch_size=4, seed=seed,
                          progress=False))
        dirs.append(out)
    return dirs


def test_sdp_eval_writes_json_records_and_png(runs, monkeypatch, capsys):
    monkeypatch.setattr(records, "run_episodes", scripted_runner)
    code = main(["eval", "--run", *map(str, runs), "--task", "toy", "--tilt", "0", "15", "30", "--episodes", "6",
                 "--seed", "7", "--video", "1"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "tilt 15" in printed and "tiny (tiny_seed0)" in printed and "tiny (tiny_seed1)" in printed
    for run in runs:
        recs = [json.loads((run / "eval" / f"toy_tilt{t}.json").read_text()) for t in (0, 15, 30)]
        for r, t in zip(recs, (0.0, 15.0, 30.0)):
            assert r["task"] == "toy" and r["tilt_deg"] == t and r["episodes"] == 6 and r["seed"] == 7
            assert r["policy"] == "tiny" and r["checkpoint_step"] == 10 and r["mean_steps"] == 5.0
            assert r["success_rate"] == pytest.approx(r["successes"] / 6)
        assert recs[0]["success_rate"] == 1.0  # tilt 0: the scripted runner always succeeds
        png = run / "eval" / "toy_success_vs_tilt.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
        assert (run / "eval" / "videos" / "toy_tilt0_ep0.gif").is_file()
    # the same seeds for every run: same scripted outcomes
    a, b = (json.loads((r / "eval" / "toy_tilt30.json").read_text())["successes"] for r in runs)
    assert a == b


def test_eval_of_a_run_without_policy_says_so(tmp_path, monkeypatch):
    monkeypatch.setattr(records, "run_episodes", scripted_runner)
    with pytest.raises(FileNotFoundError, match="holds no saved policy"):
        evaluate.evaluate_run(tmp_path, "toy", [0], 2, 0)


def test_records_from_the_accepted_runner_results():
    tilts = [0.0, 15.0]
    forms = [
        [{"tilt_deg": 0, "success_rate": 0.5, "episodes": 4}, {"tilt_deg": 15, "successes": [1, 0, 0, 0]}],
        {0: 0.5, 15.0: [True, False, False, False]},
        {"results": [{"tilt": 0, "success_rate": 0.5}, {"tilt": 15, "success_rate": 0.25, "successes": 1}]},
        {0.0: {"success_rate": 0.5, "successes": 2, "episodes": 4}, 15.0: {"successes": [0, 1, 0, 0]}},
    ]
    for result in forms:
        recs = records_from_result(result, "lift", tilts, episodes=4, seed=3)
        assert [(r["tilt_deg"], r["success_rate"], r["successes"], r["episodes"]) for r in recs] == [
            (0.0, 0.5, 2, 4), (15.0, 0.25, 1, 4)], result
    with pytest.raises(ValueError, match="no entry for tilt 30"):
        records_from_result({0: 1.0}, "lift", [30.0], 4, 0)
    with pytest.raises(TypeError, match="unexpected runner result"):
        records_from_result(0.5, "lift", [0.0], 4, 0)


def test_format_table():
    res = {"sdp (a)": [{"task": "lift", "tilt_deg": 0.0, "success_rate": 0.62},
                       {"task": "lift", "tilt_deg": 30.0, "success_rate": 0.35}]}
    table = evaluate.format_table(res)
    lines = table.splitlines()
    assert "tilt 0" in lines[0] and "tilt 30" in lines[0]
    assert "62%" in lines[2] and "35%" in lines[2] and lines[2].startswith("sdp (a)")
    # with counts: the 95 % Wilson interval; with a chance level: its row
    res = {"sdp (a)": [{"task": "lift", "tilt_deg": 0.0, "success_rate": 0.62, "successes": 31, "episodes": 50}]}
    lines = evaluate.format_table(res, {"lift": {0.0: 0.06}}).splitlines()
    assert "62% [48-74]" in lines[2]
    assert lines[3].startswith("chance (scripted controls)") and "<= 6%" in lines[3]
    assert evaluate.chance_levels("toy") == {}
    assert "rule: success held 10 control steps (0.5 s)" in evaluate.format_table(res, rule=evaluate.DEFAULT_RULE)


def test_sdp_eval_with_the_benchmark_runner(runs, capsys):
    """The real runner on a real task: records carry the runner's per-episode results; videos on request."""
    run = runs[0]
    code = main(["eval", "--run", str(run), "--task", "lift", "--tilt", "0", "30", "--episodes", "2", "--n-envs", "2",
                 "--video", "1", "--no-progress"])
    assert code == 0
    assert "lift" in capsys.readouterr().out
    for t in (0, 30):
        r = json.loads((run / "eval" / f"lift_tilt{t}.json").read_text())
        assert r["episodes"] == 2 and r["seed"] == 200_000 and r["policy"] == "tiny" and "mean_steps" in r
        assert [e["seed"] for e in r["per_episode"]] == [200_000, 200_001]
        assert r["successes"] == sum(e["success"] for e in r["per_episode"])
    assert sorted(p.suffix for p in (run / "eval" / "videos").glob("lift_*")) == [".gif", ".gif", ".mp4", ".mp4",
                                                                                    ".png", ".png"]
    assert (run / "eval" / "lift_success_vs_tilt.png").is_file()
    # the run's records file: per episode under the rule and hold-1, the run's facts, the seed range
    full = json.loads((run / "eval" / "records_lift.json").read_text())
    assert full["kind"] == "policy" and full["task"] == "lift" and full["rule"]["name"] == "hold-10+supported"
    assert full["eval"]["seed_range"] == "evaluation" and full["run"]["policy"] == "tiny"
    assert full["run"]["demos"][0]["sha256"] and full["run"]["parameters"] > 0
    assert [lv["tilt_level_deg"] for lv in full["levels"]] == [0.0, 30.0]
    ep = full["levels"][0]["episodes"][0]
    assert set(ep) == set(R.EPISODE_FIELDS) and ep["seed"] == 200_000


def test_sdp_eval_refuses_seeds_outside_the_named_range(runs, tmp_path):
    with pytest.raises(SystemExit, match="span the tuning and evaluation ranges"):
        main(["eval", "--run", str(runs[0]), "--task", "lift", "--episodes", "5", "--seed", "199998",
              "--no-progress"])
    out = tmp_path / "copy.json"
    assert main(["eval", "--run", str(runs[0]), "--task", "lift", "--tilt", "0", "--episodes", "1", "--seeds",
                 "tuning", "--records", str(out), "--no-progress"]) == 0
    assert json.loads(out.read_text())["eval"]["seed_range"] == "tuning"


def test_sdp_eval_with_changed_inference_settings_keeps_the_default_records(runs, monkeypatch, capsys):
    monkeypatch.setattr(records, "run_episodes", scripted_runner)
    run = runs[0]
    assert main(["eval", "--run", str(run), "--task", "toy2", "--tilt", "0", "--episodes", "3"]) == 0
    default = (run / "eval" / "toy2_tilt0.json").read_text()
    assert main(["eval", "--run", str(run), "--task", "toy2", "--tilt", "0", "--episodes", "3",
                 "--set", "n_action_steps=1"]) == 0
    tagged = json.loads((run / "eval" / "toy2_tilt0_n_action_steps-1.json").read_text())
    assert tagged["inference"] == {"n_action_steps": 1}
    assert (run / "eval" / "toy2_tilt0.json").read_text() == default
    assert (run / "eval" / "toy2_success_vs_tilt_n_action_steps-1.png").is_file()


def test_sdp_eval_refuses_settings_that_need_retraining(runs, monkeypatch):
    monkeypatch.setattr(records, "run_episodes", scripted_runner)
    with pytest.raises(ValueError, match=r"cannot change \['horizon'\] after training"):
        main(["eval", "--run", str(runs[0]), "--task", "toy", "--tilt", "0", "--episodes", "2", "--set", "horizon=8"])
    with pytest.raises(SystemExit, match="KEY=VALUE"):
        main(["eval", "--run", str(runs[0]), "--task", "toy", "--tilt", "0", "--episodes", "2", "--set", "horizon"])


def test_set_inference_on_sdp_changes_the_sampler():
    from sdp import SDPConfig, SphericalDiffusionPolicy

    policy = SphericalDiffusionPolicy(SDPConfig.preset("cpu-small"))
    policy.set_inference({"sampler": "ddpm", "num_inference_steps": "100", "clip_sample": "false"})
    assert (policy.config.sampler, policy.config.num_inference_steps, policy.config.clip_sample) == ("ddpm", 100, False)
    with pytest.raises(ValueError, match="sampler"):
        policy.set_inference({"sampler": "euler"})
