"""Offline action metrics, the validation split and the learning-curve plot."""

import json
import math

import numpy as np
import pytest
import torch
from _demo_files import write_demo_file

from sdp.data.dataset import DemoDataset
from sdp.so3 import rand_rotation
from sdp.training.curves import plot_learning_curves
from sdp.training.offline import action_errors, offline_metrics, select_windows


class _Replay:
    """A stand-in policy that returns the dataset's own action chunks (optionally disturbed), window by window."""

    def __init__(self, dataset, windows, batch_size, disturb=None, horizon=4, n_obs_steps=2, n_action_steps=2):
        from types import SimpleNamespace

        self.config = SimpleNamespace(n_obs_steps=n_obs_steps, horizon=horizon, n_action_steps=n_action_steps)
        self._chunks = [dataset.get_batch(windows[i: i + batch_size])["action"]
                        for i in range(0, len(windows), batch_size)]
        self._disturb = disturb
        self._weight = torch.nn.Parameter(torch.zeros(1))
        self.training = False

    def parameters(self):
        return iter([self._weight])

    def eval(self):
        return self

    def train(self, mode=True):
        return self

    def predict_action(self, obs, generator=None):
        a = self._chunks.pop(0).clone()
        assert a.shape[0] == obs["ee_pos"].shape[0]
        return {"action": a if self._disturb is None else self._disturb(a)}

    def compute_loss(self, batch):
        return torch.zeros(())


@pytest.fixture
def dataset(tmp_path):
    path = write_demo_file(tmp_path / "d.hdf5", lengths=(9, 11, 10, 8))
    return DemoDataset(path, n_obs_steps=2, horizon=4, n_action_steps=2)


def test_errors_are_zero_for_identical_chunks_and_exact_for_known_offsets():
    g = torch.Generator().manual_seed(0)
    R = rand_rotation(3, 4, 2, dtype=torch.float64, generator=g)  # (B, H, A, 3, 3)
    p = torch.randn(3, 4, 2, 3, dtype=torch.float64, generator=g)
    grip = torch.where(torch.rand(3, 4, 2, 1, generator=g) > 0.5, 1.0, -1.0).double()
    a = torch.cat([p, R.transpose(-1, -2).flatten(-2), grip], -1)
    zero = action_errors(a, a)
    assert zero["position_cm"].abs().max() < 1e-9 and zero["rotation_deg"].max() < 1e-4
    assert zero["gripper_agreement"].min() == 1.0
    # 1 cm along a random direction, 10 degrees about a random axis, every gripper command flipped
    d = torch.nn.functional.normalize(torch.randn(3, dtype=torch.float64, generator=g), dim=0) * 0.01
    axis = torch.nn.functional.normalize(torch.randn(3, dtype=torch.float64, generator=g), dim=0)
    K = torch.tensor([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]], dtype=torch.float64)
    th = math.radians(10.0)
    Q = torch.eye(3, dtype=torch.float64) + math.sin(th) * K + (1 - math.cos(th)) * K @ K
    b = torch.cat([p + d, (R @ Q).transpose(-1, -2).flatten(-2), -grip], -1)
    err = action_errors(b, a)
    assert torch.allclose(err["position_cm"], torch.full_like(err["position_cm"], 1.0))
    assert torch.allclose(err["rotation_deg"], torch.full_like(err["rotation_deg"], 10.0), atol=1e-6)
    assert err["gripper_agreement"].max() == 0.0
    with pytest.raises(ValueError, match="must be equal"):
        action_errors(a[:, :3], a)


def test_metrics_of_a_perfect_policy_are_zero_and_of_a_wrong_one_are_not(dataset):
    windows = select_windows(len(dataset), 7)
    perfect = offline_metrics(_Replay(dataset, windows, 3), dataset, windows, batch_size=3)
    assert perfect["windows"] == 7
    assert perfect["position_cm"] < 1e-6 and perfect["rotation_deg"] < 1e-3 and perfect["gripper_agreement"] == 1.0
    assert perfect["loss"] == 0.0

    def shifted(a):  # 2 cm off in y and the gripper inverted
        return torch.cat([a[..., :1], a[..., 1:2] + 0.02, a[..., 2:12], -a[..., 12:]], -1)

    wrong = offline_metrics(_Replay(dataset, windows, 3, shifted), dataset, windows, batch_size=3)
    assert wrong["position_cm"] == pytest.approx(2.0, rel=1e-4)
    assert wrong["gripper_agreement"] == 0.0
    assert len(wrong["per_step"]["position_cm"]) == 4


def test_select_windows_spread_and_bounded():
    w = select_windows(100, 10)
    assert w[0] == 0 and w[-1] == 99 and len(w) == 10 and np.all(np.diff(w) > 0)
    assert list(select_windows(5, 10)) == [0, 1, 2, 3, 4]
    with pytest.raises(ValueError):
        select_windows(0, 3)


def test_validation_split_holds_out_the_last_demos_without_overlap(dataset):
    train, val = dataset.split(1)
    assert train.n_episodes == 3 and val.n_episodes == 1
    assert set(train.episode_names).isdisjoint(val.episode_names)
    assert val.episode_names == [dataset.episode_names[-1]]
    # every frame of a validation window belongs to the held-out demo (demo index d is stored in y of eef_pos)
    v = val.get_batch(np.arange(len(val)))
    assert torch.all(v["ee_pos"][..., 1] == 3) and torch.all(v["action"][..., 1] == 3)
    t = train.get_batch(np.arange(len(train)))
    assert not torch.any(t["ee_pos"][..., 1] == 3) and not torch.any(t["action"][..., 1] == 3)
    assert len(train) + len(val) == len(dataset)
    # the split's windows are the original dataset's windows of those demos
    assert torch.equal(t["action"], dataset.get_batch(np.arange(len(train)))["action"])
    assert dataset.split(0) == (dataset, None)
    with pytest.raises(ValueError, match="keep at least one"):
        dataset.split(4)


def test_training_loop_writes_offline_metrics_and_curves(tmp_path):
    from sdp.training import TrainConfig, train

    data = write_demo_file(tmp_path / "d.hdf5", lengths=(9, 11, 10, 8), n_points=16)
    cfg = TrainConfig(data=[str(data)], out=str(tmp_path / "run"), policy="tiny", steps=4, batch_size=2, val_demos=1,
                      val_every=2, val_windows=5, progress=False, log_every=1)
    train(cfg)
    records = json.loads((tmp_path / "run" / "offline_metrics.json").read_text())
    assert [r["train_step"] for r in records] == [2, 4]
    assert all(r["windows"] == 5 and r["position_cm"] > 0 for r in records)
    assert (tmp_path / "run" / "learning_curves.png").stat().st_size > 1000
    summary = json.loads((tmp_path / "run" / "train_summary.json").read_text())
    assert summary["steps"] == 4 and summary["demos"] == 3 and summary["cpu_s"] > 0 and summary["wall_s"] > 0
    assert summary["commit"] == "unknown" or len(summary["commit"].removesuffix("+dirty")) == 40  # the code's commit
    before = (tmp_path / "run" / "learning_curves.png").read_bytes()
    records.append({**records[-1], "train_step": 6, "position_cm": 100.0})
    (tmp_path / "run" / "offline_metrics.json").write_text(json.dumps(records))
    plot_learning_curves(tmp_path / "run")
    assert (tmp_path / "run" / "learning_curves.png").read_bytes() != before


def test_sdp_train_takes_the_presets_recipe_for_settings_not_given(tmp_path):
    import torch

    from sdp.cli import build_parser
    from sdp.cli.train import config_from_args

    data = write_demo_file(tmp_path / "d.hdf5", lengths=(9, 11), n_points=16)
    parse = build_parser().parse_args
    cfg = config_from_args(parse(["train", "--data", str(data), "--policy", "tiny", "--preset", "test", "--out",
                                  str(tmp_path / "r")]))
    assert (cfg.steps, cfg.batch_size, cfg.lr, cfg.threads) == (3, 2, 2e-3, 1)
    cfg = config_from_args(parse(["train", "--data", str(data), "--policy", "tiny", "--preset", "test", "--out",
                                  str(tmp_path / "r"), "--steps", "5", "--threads", "2"]))
    assert (cfg.steps, cfg.batch_size, cfg.threads) == (5, 2, 2)
    cfg = config_from_args(parse(["train", "--data", str(data), "--policy", "tiny", "--out", str(tmp_path / "r")]))
    assert cfg.steps == 20000 and cfg.threads is None  # no preset: the defaults
    before = torch.get_num_threads()
    from sdp.training import train

    train(config_from_args(parse(["train", "--data", str(data), "--policy", "tiny", "--preset", "test", "--out",
                                  str(tmp_path / "r2"), "--no-progress"])))
    assert json.loads((tmp_path / "r2" / "train_summary.json").read_text())["threads"] == 1
    assert torch.get_num_threads() == before  # restored after the run


def test_training_takes_the_arm_count_from_the_data(tmp_path):
    from sdp.training import TrainConfig, train

    data = write_demo_file(tmp_path / "two.hdf5", lengths=(9, 11), n_points=16, n_arms=2)
    res = train(TrainConfig(data=[str(data)], out=str(tmp_path / "r"), policy="tiny", steps=2, batch_size=2,
                            progress=False))
    assert res.policy.config.n_arms == 2


def test_learning_curves_draw_success_of_0_and_100_percent(tmp_path):
    """A closed-loop evaluation during training at 10 of 10 (or 0 of 10): the interval's end equals the rate up to
    rounding; the curves are drawn all the same (a negative error bar stopped a run at its last evaluation)."""
    run = tmp_path / "run"
    (run / "eval").mkdir(parents=True)
    evals = [{"train_step": s, "tilt_deg": t, "successes": k, "episodes": 10, "success_rate": k / 10}
             for s, ks in ((1200, (5, 0)), (2400, (10, 8)), (3600, (10, 10))) for t, k in zip((0.0, 30.0), ks)]
    (run / "eval" / "during_training.json").write_text(json.dumps(evals))
    path = plot_learning_curves(run)
    assert path.is_file() and path.stat().st_size > 1000
