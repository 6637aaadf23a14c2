"""Crash safety of training and results: SIGKILL inside the checkpoint writer (three exact moments, and repeated kills
at random moments), a NaN loss, and result files (eval JSON, plots) that are never left half-written."""

import json
import os
import pathlib
import random
import sys

import pytest
import torch
from _demo_files import write_demo_file
from _subprocess import once_then_after, run_until_then_kill
from _tiny_policy import TinyConfig, TinyPolicy

from sdp.training import TrainConfig, train
from sdp.training.checkpoint import load_checkpoint

HERE = pathlib.Path(__file__).resolve().parent
HELPER = HERE / "_train_stopped.py"
SETTINGS = dict(steps=30, batch_size=8, lr=1e-3, checkpoint_every=10, log_every=5, seed=3)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    return write_demo_file(tmp_path_factory.mktemp("data") / "demos.hdf5", lengths=(20, 25, 30, 18), n_points=32)


@pytest.fixture(scope="module")
def reference(demos, tmp_path_factory):
    """The uninterrupted run."""
    return train(_config(demos, tmp_path_factory.mktemp("ref") / "run"))


def _config(demos, out, **kw):
    return TrainConfig(**{**dict(data=[str(demos)], out=str(out), policy="tiny", progress=False, **SETTINGS), **kw})


def _cli(demos, out, checkpoint_every=10):
    s = {**SETTINGS, "checkpoint_every": checkpoint_every}
    return [sys.executable, str(HELPER), "train", "--data", str(demos), "--out", str(out), "--policy", "tiny",
            "--steps", str(s["steps"]), "--batch-size", str(s["batch_size"]), "--lr", str(s["lr"]),
            "--checkpoint-every", str(s["checkpoint_every"]), "--log-every", str(s["log_every"]), "--seed",
            str(s["seed"]), "--no-progress"]


def _assert_equal_weights(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), f"{k} differs by {(a[k] - b[k]).abs().max()}"


def _finite(tree) -> bool:
    """Every floating-point tensor in a (nested) state dict is finite."""
    if isinstance(tree, torch.Tensor):
        return not tree.is_floating_point() or bool(torch.isfinite(tree).all())
    if isinstance(tree, dict):
        return all(_finite(v) for v in tree.values())
    if isinstance(tree, (list, tuple)):
        return all(_finite(v) for v in tree)
    return True


def _resume_and_compare(demos, out, reference, from_step, **kw):
    """Resume ``out`` in this process; the result must be the uninterrupted run's, bit for bit."""
    res = train(_config(demos, out, resume=True, **kw))
    assert [s for s, _ in res.losses] == list(range(from_step, SETTINGS["steps"]))
    assert [loss for _, loss in res.losses] == [loss for _, loss in reference.losses[from_step:]]
    _assert_equal_weights(res.policy.state_dict(), reference.policy.state_dict())
    _assert_equal_weights(res.ema_policy.state_dict(), reference.ema_policy.state_dict())
    assert not list((out / "checkpoints").glob(".*.tmp")), "temporary files of the killed write were left behind"


@pytest.mark.parametrize("stage", ["mid-write", "before-rename", "before-sidecar"])
def test_sigkill_inside_the_checkpoint_writer(demos, reference, tmp_path, stage):
    out, marker = tmp_path / "run", tmp_path / "stopped"
    env = {**os.environ, "STOP_STEP": "20", "STOP_STAGE": stage, "STOP_MARKER": str(marker)}
    run_until_then_kill(_cli(demos, out), marker.is_file, env=env)
    ckpt = out / "checkpoints"
    temps = sorted(ckpt.glob(".last.pt.*.tmp"))
    state = load_checkpoint(ckpt)  # readable, whatever the moment of the kill
    sidecar = json.loads((ckpt / "last.json").read_text())["step"]
    if stage == "mid-write":  # the new checkpoint is torn, the previous one untouched
        assert len(temps) == 1 and temps[0].stat().st_size > 0
        with pytest.raises(Exception):  # noqa: B017 - torch raises various errors for a torn file
            torch.load(temps[0], weights_only=True)
        assert state["step"] == 10 and sidecar == 10
    elif stage == "before-rename":  # the new checkpoint is complete but not in place yet
        assert len(temps) == 1 and torch.load(temps[0], weights_only=True)["step"] == 20
        assert state["step"] == 10 and sidecar == 10
    else:  # in place; the sidecar lags one checkpoint behind (last.pt is the truth)
        assert not temps and state["step"] == 20 and sidecar == 10
    assert _finite(state["model"])
    assert not (out / "policy").exists()
    _resume_and_compare(demos, out, reference, state["step"])


def test_repeated_sigkills_at_random_moments(demos, reference, tmp_path):
    """Three kills at random moments of a run that checkpoints every step (so kills land inside writes, in resumes, in
    logging ...); every time the folder holds a readable checkpoint, and the finished run is the uninterrupted one."""
    out = tmp_path / "run"
    info = out / "checkpoints" / "last.json"
    env = {**os.environ, "TINY_POLICY_SLEEP": "0.04"}
    rng = random.Random(8)
    steps = [0]

    def step() -> int:
        try:
            return json.loads(info.read_text())["step"]
        except (OSError, ValueError):
            return 0

    for k in range(3):
        # progress past the last kill's checkpoint, then a random delay
        ready = once_then_after(lambda: step() > steps[-1], rng.uniform(0.0, 0.25))
        run_until_then_kill(_cli(demos, out, checkpoint_every=1) + (["--resume"] if k else []), ready, env=env)
        state = load_checkpoint(out / "checkpoints")
        assert state is not None and steps[-1] < state["step"] < SETTINGS["steps"]
        steps.append(state["step"])
    _resume_and_compare(demos, out, reference, steps[-1], checkpoint_every=1)


class _NaNAt(TinyPolicy):
    """The tiny policy, with a NaN loss (``kind="loss"``) or a finite loss whose gradient is NaN (``kind="grad"``) at
    optimiser step ``step`` of a fresh run."""

    def __init__(self, config, step: int, kind: str):
        super().__init__(config)
        self.bad_step, self.kind, self.calls = step, kind, 0

    def compute_loss(self, batch):
        loss = super().compute_loss(batch)
        self.calls += 1
        if self.calls - 1 != self.bad_step:
            return loss
        if self.kind == "loss":
            return loss * float("nan")
        return loss + 0.0 * torch.sqrt(0.0 * self.net[0].weight.sum())  # d sqrt(x)/dx at 0 is inf: NaN gradient


def _nan_run(demos, out, step, kind):
    torch.manual_seed(SETTINGS["seed"])  # the initial weights of make_policy("tiny"), as in the reference
    policy = _NaNAt(TinyConfig(), step, kind)
    with pytest.raises(FloatingPointError) as info:
        train(_config(demos, out), policy=policy)
    return str(info.value)


def test_nan_loss_stops_training_and_keeps_the_last_good_checkpoint(demos, reference, tmp_path):
    out = tmp_path / "run"
    msg = _nan_run(demos, out, 25, "loss")
    assert "step 25" in msg and "nan" in msg and str(out / "checkpoints") in msg, msg
    state = load_checkpoint(out / "checkpoints")
    assert state["step"] == 20
    assert _finite(state["model"]) and _finite(state["ema"])
    assert not (out / "policy").exists()  # nothing trained on NaN is saved
    _resume_and_compare(demos, out, reference, 20)  # the kept checkpoint is the good run's state at step 20


def test_nan_gradient_keeps_the_last_good_checkpoint(demos, tmp_path):
    out = tmp_path / "run"
    _nan_run(demos, out, 19, "grad")  # the update of step 19 is saved by the checkpoint of step 20
    state = load_checkpoint(out / "checkpoints")
    assert _finite(state["model"]), f"the checkpoint of step {state['step']} holds NaN weights"


def test_result_files_are_replaced_whole_or_not_at_all(tmp_path, monkeypatch):
    """A write that dies before its rename leaves the previous eval record and plots intact, and no temporary file."""
    import sdp.workflows.compare as compare
    import sdp.workflows.evaluation as evaluate
    from sdp._atomic import atomic_write_bytes

    records = {"sdp (run)": [{"task": "lift", "tilt_deg": t, "success_rate": r} for t, r in ((0.0, 0.5), (30.0, 0.2))]}
    rows = [{"label": "sdp", "task": "lift", "tilt_deg": t, "success_rate": 0.5, "train_seed": 0} for t in (0.0, 30.0)]
    record = tmp_path / "eval" / "lift_tilt0.json"
    targets = {
        record: lambda: atomic_write_bytes(record, json.dumps({"success_rate": 0.9}).encode()),
        tmp_path / "eval" / "plot.png": lambda: evaluate.plot_success_vs_tilt(records, tmp_path / "eval" / "plot.png"),
        tmp_path / "compare.png": lambda: compare.plot_results(rows, tmp_path / "compare.png"),
    }
    for path, write in targets.items():
        write()
        before = path.read_bytes()

        def die(src, dst):
            raise KeyboardInterrupt("killed before the rename")

        monkeypatch.setattr(os, "replace", die)
        with pytest.raises(KeyboardInterrupt):
            write()
        monkeypatch.undo()
        assert path.read_bytes() == before, path
        assert not [p for p in path.parent.iterdir() if p.name.startswith(".")], list(path.parent.iterdir())
