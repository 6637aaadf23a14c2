"""``sdp quickstart`` end to end on a real benchmark task, with the tiny test policy so that it stays fast."""

import json

import h5py
import pytest

from sdp.cli import build_parser, main


def test_quickstart_collects_trains_evaluates_and_reuses_its_stages(tmp_path, capsys):
    out = tmp_path / "qs"
    argv = ["quickstart", "--task", "lift", "--demos", "2", "--steps", "6", "--batch-size", "4", "--policy", "tiny",
            "--preset", "test", "--episodes", "1", "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "tiny (test)" in printed and "tilt 30" in printed and "total" in printed and "chance" in printed
    data = out / "demos_lift_tilt15.hdf5"
    with h5py.File(data) as f:
        assert len([k for k in f["data"] if k.startswith("demo")]) == 2
        assert f["data/demo_0/obs/point_cloud"].shape[1] == 32  # collected at the policy's point count
        assert json.loads(f["data"].attrs["env_args"])["tilt_deg"] == 15.0
    for t in (0, 15, 30):
        rec = json.loads((out / "run" / "eval" / f"lift_tilt{t}.json").read_text())
        assert rec["task"] == "lift" and rec["tilt_deg"] == t and rec["episodes"] == 1 and 0 <= rec["success_rate"] <= 1
        assert rec["seed"] == 200_000 and len(rec["per_episode"]) == 1
    assert (out / "run" / "eval" / "lift_success_vs_tilt.png").read_bytes()[:4] == b"\x89PNG"
    mtime = data.stat().st_mtime_ns
    assert main(argv) == 0  # a second run reuses the demos and the finished training
    assert data.stat().st_mtime_ns == mtime
    assert "reusing" not in capsys.readouterr().out  # (logged, not printed)


def test_quickstart_arguments():
    from sdp.cli.quickstart import config_from_args
    from sdp.workflows.quickstart import QuickstartConfig

    assert config_from_args(build_parser().parse_args(["quickstart"])) == QuickstartConfig()
    given = config_from_args(build_parser().parse_args([
        "quickstart", "--task", "push", "--demos", "5", "--collect-tilt", "0", "--steps", "3", "--batch-size", "2",
        "--lr", "0.01", "--policy", "diffpo", "--preset", "paper", "--set", "n_points=64", "--tilts", "0", "30",
        "--episodes", "4", "--eval-envs", "2", "--out", "q", "--seed", "7", "--workers", "1", "--threads", "2",
        "--no-progress"]))
    assert given == QuickstartConfig(task="push", demos=5, collect_tilt=0.0, steps=3, batch_size=2, lr=0.01,
                                     policy="diffpo", preset="paper", policy_overrides={"n_points": "64"},
                                     eval_tilts=(0.0, 30.0), eval_episodes=4, eval_envs=2, out="q", seed=7,
                                     workers=1, threads=2, progress=False)
    with pytest.raises(SystemExit):
        build_parser().parse_args(["quickstart", "--set", "novalue"])
    with pytest.raises(SystemExit, match="demos must be >= 1"):
        config_from_args(build_parser().parse_args(["quickstart", "--demos", "0"]))
