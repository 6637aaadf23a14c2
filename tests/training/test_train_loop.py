"""The training loop with the tiny test policy: loss falls, run folder, resume after a crash or a SIGKILL,
evaluation."""

import json
import math
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import pytest
import torch
from _demo_files import write_demo_file
from safetensors.torch import load_file

from sdp.data.dataset import DemoDataset
from sdp.policies import load_policy
from sdp.training import TrainConfig, train

HERE = pathlib.Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    return write_demo_file(tmp_path_factory.mktemp("data") / "demos.hdf5", lengths=(20, 25, 30, 18), n_points=32)


def _config(demos, out, **kw):
    base = dict(data=[str(demos)], out=str(out), policy="tiny", steps=40, batch_size=8, lr=1e-3, checkpoint_every=10,
                log_every=5, progress=False, seed=3)
    return TrainConfig(**{**base, **kw})


def _weights(run_dir, sub="policy"):
    return load_file(str(pathlib.Path(run_dir) / sub / "model.safetensors"))


def _same(a, b, atol=1e-6):
    assert a.keys() == b.keys()
    for k in a:
        assert torch.allclose(a[k], b[k], atol=atol, rtol=0), f"{k} differs by {(a[k] - b[k]).abs().max()}"


def test_short_run_lowers_the_loss_and_writes_the_run_folder(demos, tmp_path):
    out = tmp_path / "run"
    res = train(_config(demos, out, steps=150))
    losses = [loss for _, loss in res.losses]
    assert len(losses) == 150
    first, last = sum(losses[:15]) / 15, sum(losses[-15:]) / 15
    assert last < 0.5 * first, (first, last)
    assert (out / "train_config.json").is_file() and (out / "checkpoints" / "last.pt").is_file()
    assert json.loads((out / "checkpoints" / "last.json").read_text())["step"] == 150
    assert any((out / "tb").glob("events.out.tfevents.*"))
    saved = json.loads((out / "train_config.json").read_text())
    assert saved["steps"] == 150 and saved["policy"] == "tiny"
    policy = load_policy(out / "policy")
    assert policy.name == "tiny" and bool(policy.normalizer.fitted)
    ema = res.ema_policy.state_dict()
    _same({k: v for k, v in policy.state_dict().items()}, ema, atol=0)  # the saved policy is the EMA
    assert not torch.allclose(res.policy.net[0].weight, policy.net[0].weight)  # ... not the raw weights
    # an existing run is never overwritten by a fresh one
    with pytest.raises(FileExistsError, match="resume"):
        train(_config(demos, out, steps=150))


def test_resume_after_a_crash_equals_an_uninterrupted_run(demos, tmp_path, monkeypatch):
    ref = train(_config(demos, tmp_path / "ref", augment_rotation_deg=10.0))
    out = tmp_path / "crashed"
    real = DemoDataset.get_batch
    calls = {"n": 0}

    def flaky(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == 26:  # crash in step 25, after the checkpoint of step 20
            raise RuntimeError("simulated crash")
        return real(self, *a, **k)

    monkeypatch.setattr(DemoDataset, "get_batch", flaky)
    with pytest.raises(RuntimeError, match="simulated crash"):
        train(_config(demos, out, augment_rotation_deg=10.0))
    monkeypatch.setattr(DemoDataset, "get_batch", real)
    assert json.loads((out / "checkpoints" / "last.json").read_text())["step"] == 20
    assert not (out / "policy").exists()
    with pytest.raises(ValueError, match=r"lr: 0.001 -> 0.002"):
        train(_config(demos, out, augment_rotation_deg=10.0, lr=2e-3, resume=True))
    res = train(_config(demos, out, augment_rotation_deg=10.0, resume=True))
    assert [s for s, _ in res.losses] == list(range(20, 40))
    assert [loss for _, loss in res.losses] == pytest.approx([loss for _, loss in ref.losses[20:]], rel=1e-6)
    _same(_weights(out), _weights(ref.run_dir))
    _same(res.policy.state_dict(), ref.policy.state_dict())  # raw weights too, not only the EMA


def test_resume_after_sigkill_in_a_subprocess(demos, tmp_path):
    ref = train(_config(demos, tmp_path / "ref", steps=60))
    out = tmp_path / "killed"
    cmd = [sys.executable, str(HERE / "_run_cli.py"), "train", "--data", str(demos), "--out", str(out),
           "--policy", "tiny", "--steps", "60", "--batch-size", "8", "--lr", "1e-3", "--checkpoint-every", "10",
           "--log-every", "5", "--seed", "3", "--no-progress"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), str(HERE.parents[1] / "src")]),
           "TINY_POLICY_SLEEP": "0.05"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    info = out / "checkpoints" / "last.json"
    deadline = time.time() + 120
    try:
        while time.time() < deadline:
            if info.is_file() and json.loads(info.read_text())["step"] >= 20:
                break
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            time.sleep(0.02)
        else:
            pytest.fail("no checkpoint at step 20 within 120 s")
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    killed_at = json.loads(info.read_text())["step"]
    assert proc.returncode == -signal.SIGKILL and 20 <= killed_at < 60 and not (out / "policy").exists()
    # continue from the CLI with only --out and --resume: the saved settings are reused
    env.pop("TINY_POLICY_SLEEP")
    done = subprocess.run([sys.executable, str(HERE / "_run_cli.py"), "train", "--out", str(out), "--resume",
                           "--no-progress"], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "trained 60 steps" in done.stdout
    _same(_weights(out), _weights(ref.run_dir))


def test_evaluation_during_training_keeps_the_best_policy(demos, tmp_path):
    calls = []

    def fake_runner(policy, task, tilts, episodes, seed, **kw):
        calls.append((task, tuple(tilts), episodes, seed, policy.training))
        rate = [0.2, 0.6, 0.4][len(calls) - 1]
        return [{"tilt_deg": t, "success_rate": rate, "mean_steps": 12.0} for t in tilts]

    out = tmp_path / "run"
    res = train(_config(demos, out, steps=30, eval_task="toy", eval_every=10, eval_tilts=(0, 30), eval_episodes=3),
                runner=fake_runner)
    assert calls == [("toy", (0.0, 30.0), 3, 100_000, False)] * 3
    during = json.loads((out / "eval" / "during_training.json").read_text())
    assert [(r["train_step"], r["tilt_deg"], r["success_rate"]) for r in during] == [
        (10, 0.0, 0.2), (10, 30.0, 0.2), (20, 0.0, 0.6), (20, 30.0, 0.6), (30, 0.0, 0.4), (30, 30.0, 0.4)]
    assert len(res.evaluations) == 6 and during[0]["mean_steps"] == 12.0
    assert (out / "policy_best" / "model.safetensors").is_file()
    state = torch.load(out / "checkpoints" / "last.pt", weights_only=True)
    assert state["best"] == {"score": 0.6, "step": 20}


def test_runs_with_different_mixed_precision_in_one_process(demos, tmp_path):
    """accelerate keeps one precision per process: a bf16 run, then a float32 run, then bf16 again all train."""
    for i, precision in enumerate(("bf16", "no", "bf16")):
        res = train(_config(demos, tmp_path / f"run{i}", steps=3, mixed_precision=precision, cpu=True))
        assert len(res.losses) == 3 and all(math.isfinite(v) for _, v in res.losses)


@pytest.mark.parametrize("backend", ["eager", "inductor"])
def test_compiled_loss_trains_like_the_eager_one(demos, tmp_path, backend):
    """``compile``: the loss through ``torch.compile`` gives the eager run's losses (``eager`` backend: the captured
    graph itself; ``inductor``: generated kernels, float32 round-off)."""
    if backend == "inductor" and shutil.which("g++") is None:
        pytest.skip("inductor needs a C++ compiler on the CPU")
    torch._dynamo.reset()
    ref = train(_config(demos, tmp_path / "uncompiled", steps=4, ema=False))
    res = train(_config(demos, tmp_path / backend, steps=4, ema=False, compile=backend))
    tol = 0 if backend == "eager" else 1e-5
    for (_, a), (_, b) in zip(ref.losses, res.losses):
        assert abs(a - b) <= tol * max(1.0, abs(a)), (backend, ref.losses, res.losses)
    assert json.loads((tmp_path / backend / "train_config.json").read_text())["compile"] == backend
    with pytest.raises(ValueError, match="compile"):
        _config(demos, tmp_path / "bad", compile="fast")


def test_tf32_is_set_for_the_run_only():
    from sdp.training.precision import tf32

    before = (torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32)
    torch.backends.cuda.matmul.allow_tf32 = False
    try:
        with tf32(True):
            assert torch.backends.cuda.matmul.allow_tf32 and torch.backends.cudnn.allow_tf32
        assert not torch.backends.cuda.matmul.allow_tf32
        with tf32(False):
            assert not torch.backends.cuda.matmul.allow_tf32
    finally:
        torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = before
