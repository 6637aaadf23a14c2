"""``sdp viz``: the recording's entity paths (read back from the .rrd), the PNG snapshot, the rollout wrapper that
records what a policy sees and predicts, and the message without rerun-sdk."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent / "policies"))
sys.path.insert(0, str(Path(__file__).resolve().parent / "training"))
from _demo_files import write_demo_file  # noqa: E402
from policy_fixtures import SMALL_SDP, make_batch  # noqa: E402

from sdp.cli import main  # noqa: E402
from sdp.workflows import viz  # noqa: E402


def entity_paths(path) -> dict[str, int]:
    """Entity path (without the leading ``/``) -> rows logged, read back from a recording file."""
    rows: dict[str, int] = {}
    try:
        from rerun.chunk import RrdReader  # rerun-sdk >= 0.46
    except ImportError:
        import rerun.dataframe as df  # older rerun-sdk

        schema = df.load_recording(str(path)).schema()
        return {c.entity_path.lstrip("/"): 1 for c in schema.component_columns()}
    for chunk in RrdReader(path).stream():
        key = chunk.entity_path.lstrip("/")
        rows[key] = rows.get(key, 0) + chunk.num_rows
    return rows


@pytest.fixture(scope="module")
def demo_file(tmp_path_factory):
    return write_demo_file(tmp_path_factory.mktemp("demos") / "two.hdf5", lengths=(6, 9), n_points=32)


def test_demo_recording_and_snapshot(demo_file, tmp_path, capsys):
    pytest.importorskip("rerun")
    assert main(["viz", "--data", str(demo_file), "--demo", "1", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    rrd, png = tmp_path / "two_demo1.rrd", tmp_path / "two_demo1.png"
    assert f"snapshot: {png}" in out and f"recording: {rrd}" in out and "demo_1: 9 steps" in out
    paths = entity_paths(rrd)
    assert paths["world/point_cloud"] == 9 and paths["world/gripper/arm0"] == 9 and paths["world/action/arm0"] == 9
    assert paths["world/trajectory/demonstrated/arm0"] == 1 and paths["world/trajectory/gripper/arm0"] == 1
    assert "summary" in paths and "world" in paths
    assert not any("samples" in p for p in paths)
    assert png.stat().st_size > 10_000


def test_demo_trace_reads_the_file_layout(demo_file):
    tr = viz.demo_trace(demo_file, 1)
    assert len(tr) == 9 and tr.point_cloud.shape == (9, 32, 6) and tr.n_arms == 1
    assert np.allclose(tr.ee_pos[:, 0, 0], np.arange(9)) and np.allclose(tr.ee_pos[:, 0, 1], 1)
    assert np.allclose(tr.demonstrated[:, 0, 0], np.arange(9) + 0.5)  # absolute positions of `actions`
    half = 0.05 * 4  # frame 4: rotation by 0.4 rad about z, from the quaternion (x, y, z, w)
    assert np.allclose(tr.ee_rot[4, 0, :, 0], [np.cos(2 * half), np.sin(2 * half), 0], atol=1e-6)
    with pytest.raises(KeyError, match="demo_0, demo_1"):
        viz.demo_trace(demo_file, 7)


def test_two_arms_get_a_frame_and_trajectories_each(tmp_path):
    pytest.importorskip("rerun")
    path = write_demo_file(tmp_path / "bi.hdf5", lengths=(4,), n_points=16, n_arms=2)
    res = viz.visualise_demo(path, "demo_0", tmp_path)
    paths = entity_paths(res["recording"])
    for i in (0, 1):
        assert paths[f"world/gripper/arm{i}"] == 4 and f"world/trajectory/demonstrated/arm{i}" in paths
    assert Path(res["snapshot"]).name == "bi_demo0.png"


def test_snapshot_changes_with_the_demo(demo_file, tmp_path):
    a = viz.visualise_demo(demo_file, 0, tmp_path / "a", recording=False)
    b = viz.visualise_demo(demo_file, 1, tmp_path / "b", recording=False)
    c = viz.visualise_demo(demo_file, 1, tmp_path / "c", step=2, recording=False)
    assert a["recording"] is None and not list((tmp_path / "a").glob("*.rrd"))
    images = [Path(r["snapshot"]).read_bytes() for r in (a, b, c)]
    assert len(set(images)) == 3


def test_without_rerun_the_snapshot_is_written_and_the_package_named(demo_file, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun raises ImportError
    assert main(["viz", "--data", str(demo_file), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "recording: not written" in out and "pip install 'rerun-sdk" in out
    assert (tmp_path / "two_demo0.png").is_file() and not list(tmp_path.glob("*.rrd"))
    with pytest.raises(ImportError, match="rerun-sdk"):
        viz.write_recording([viz.demo_trace(demo_file, 0)], tmp_path / "x.rrd")


def test_viz_refuses_a_missing_demo_and_a_run_without_task(demo_file, tmp_path):
    with pytest.raises(SystemExit, match="demo_5"):
        main(["viz", "--data", str(demo_file), "--demo", "5", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="--task"):
        main(["viz", "--run", str(tmp_path), "--out", str(tmp_path)])


def test_sdp_help_does_not_import_rerun():
    code = "import sys, sdp.cli; sdp.cli.build_parser(); print('rerun' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "False"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    from sdp.policies.sdp import SDPConfig, SphericalDiffusionPolicy

    torch.manual_seed(0)
    policy = SphericalDiffusionPolicy(SDPConfig(**SMALL_SDP, jit_inference=False))
    policy.fit_normalizer({k: v.float() for k, v in make_batch(b=8).items()})
    run = tmp_path_factory.mktemp("run") / "tiny_run"
    policy.save_pretrained(run / "policy")
    return run


STEPS = 10  # a short step limit for the rollouts of the tests (the task's own is 200)


@pytest.fixture
def short_lift(monkeypatch):
    from sdp.envs.tasks import TASK_CLASSES

    monkeypatch.setattr(TASK_CLASSES["lift"], "max_episode_steps", STEPS)


def test_run_recording_has_samples_executed_chunks_and_outcomes(run_dir, tmp_path, short_lift, capsys):
    pytest.importorskip("rerun")
    code = main(["viz", "--run", str(run_dir), "--task", "lift", "--tilt", "30", "--episodes", "1", "--samples", "3",
                 "--out", str(tmp_path), "--no-progress"])
    assert code == 0
    out = capsys.readouterr().out
    assert "lift episode 0 (seed 200000" in out and "FAILURE after 10 steps, 3 predictions" in out
    rrd, png = tmp_path / "tiny_run_lift_tilt30.rrd", tmp_path / "tiny_run_lift_tilt30.png"
    assert png.is_file() and png.stat().st_size > 10_000
    paths = entity_paths(rrd)
    assert paths["world/point_cloud"] == STEPS and paths["world/gripper/arm0"] == STEPS
    assert paths["world/trajectory/gripper/arm0"] == STEPS
    n_pred = -(-STEPS // SMALL_SDP["n_action_steps"])
    assert paths["world/trajectory/samples/arm0"] == n_pred == paths["world/trajectory/executed_chunk/arm0"]
    assert paths["episodes"] == 2  # start and outcome
    assert not any("demonstrated" in p for p in paths)


def test_recording_policy_draws_samples_and_executes_draw_zero(run_dir, short_lift, tmp_path):
    from sdp.policies import load_policy

    policy = load_policy(run_dir / "policy")
    traces, res = viz.run_traces(policy, "lift", 15.0, episodes=2, samples=4, seed=3, progress=False)
    assert [e["seed"] for e in res["episodes"]] == [3, 4] and len(traces) == 2
    H, n_act, To = SMALL_SDP["horizon"], SMALL_SDP["n_action_steps"], 2
    for tr, rec in zip(traces, res["episodes"]):
        assert len(tr) == rec["steps"] == STEPS and tr.success is False
        assert tr.point_cloud.shape == (STEPS, SMALL_SDP["n_points"], 6) and tr.ee_rot.shape == (STEPS, 1, 3, 3)
        assert [p.step for p in tr.predictions] == list(range(0, STEPS, n_act))
        p = tr.predictions[0]
        assert p.positions.shape == (4, H, 1, 3) and (p.start, p.stop) == (To - 1, To - 1 + n_act)
        spread = np.linalg.norm(p.positions - p.positions[:1], axis=-1).max(axis=(1, 2))
        assert np.all(spread[1:] > 1e-6)  # each draw its own noise: several trajectories from one observation
        assert tr.default_step() in {q.step for q in tr.predictions}
    assert not np.allclose(traces[0].point_cloud[0], traces[1].point_cloud[0])  # different scenes
    assert viz.save_snapshot(traces, tmp_path / "two.png", title="two episodes").is_file()  # a panel each


def test_recording_policy_refuses_a_batch():
    class Dummy:
        config = type("C", (), {"n_obs_steps": 2, "n_action_steps": 2, "horizon": 4})()

        def predict_action(self, obs):
            raise AssertionError("not reached")

    rec = viz.RecordingPolicy(Dummy(), samples=2)
    rec.reset()
    with pytest.raises(ValueError, match="one environment"):
        rec.select_action({"ee_pos": torch.zeros(2, 1, 3)})
