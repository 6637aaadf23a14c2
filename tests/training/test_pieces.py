"""EMA, learning-rate schedule, SO(3) augmentation, checkpoints and the training config, each on its own."""

import math
import random

import numpy as np
import pytest
import torch
from torch import nn

from sdp.training import checkpoint as ckpt
from sdp.training.augment import random_rotations, rotate_batch
from sdp.training.config import TrainConfig
from sdp.training.ema import EMA, ema_decay
from sdp.training.schedule import lr_factor


def test_ema_decay_schedule():
    assert ema_decay(0) == 0.0 and ema_decay(1) == 0.0
    assert ema_decay(2) == pytest.approx(1 - 2**-0.75)
    assert ema_decay(10_000) == pytest.approx(1 - 10_000**-0.75)
    assert ema_decay(10**7) == 0.9999
    assert ema_decay(5, update_after_step=10) == 0.0
    assert ema_decay(2, min_decay=0.5) == 0.5 and ema_decay(1, min_decay=0.5) == 0.0


def test_ema_update_arithmetic_and_buffers():
    model = nn.BatchNorm1d(3)  # parameters and buffers
    ema = EMA(model)
    with torch.no_grad():
        model.weight.fill_(2.0)
        model.running_mean.fill_(5.0)
    assert ema.update(model) == 0.0  # first update copies
    assert torch.all(ema.model.weight == 2.0) and torch.all(ema.model.running_mean == 5.0)
    ema.update(model)  # decay 0 again
    with torch.no_grad():
        model.weight.fill_(4.0)
    d = ema.update(model)
    assert d == pytest.approx(1 - 2**-0.75)
    assert torch.allclose(ema.model.weight, torch.full((3,), d * 2.0 + (1 - d) * 4.0))
    assert not ema.model.weight.requires_grad and not ema.model.training
    state = ema.state_dict()
    other = EMA(nn.BatchNorm1d(3))
    other.load_state_dict(state)
    assert other.n_updates == 3 and torch.equal(other.model.weight, ema.model.weight)


def test_warmup_then_cosine():
    f = [lr_factor(s, total_steps=100, warmup_steps=10) for s in range(100)]
    assert f[0] == pytest.approx(0.1) and f[9] == pytest.approx(1.0) and f[10] == pytest.approx(1.0)
    assert all(a >= b for a, b in zip(f[10:], f[11:]))
    assert lr_factor(100, 100, 10) == pytest.approx(0.0, abs=1e-12)
    assert lr_factor(55, 100, 10) == pytest.approx(0.5)
    assert lr_factor(50, 100, 10, kind="constant") == 1.0
    with pytest.raises(ValueError, match="schedule"):
        lr_factor(0, 10, 1, kind="linear")


def _batch(B=3, To=2, A=2, H=4, N=8, seed=0):
    g = torch.Generator().manual_seed(seed)
    R = random_rotations(B * To * A, math.pi, generator=g).reshape(B, To, A, 3, 3)
    Ra = random_rotations(B * H * A, math.pi, generator=g).reshape(B, H, A, 3, 3)
    return {
        "point_cloud": torch.rand(B, To, N, 6, generator=g),
        "ee_pos": torch.randn(B, To, A, 3, generator=g),
        "ee_rot": R,
        "gripper": torch.rand(B, To, A, 1, generator=g),
        "action": torch.cat([torch.randn(B, H, A, 3, generator=g), Ra.transpose(-1, -2).reshape(B, H, A, 9),
                             torch.randn(B, H, A, 1, generator=g)], -1),
    }


def test_rotation_augmentation_rotates_everything_together():
    b = _batch()
    R = random_rotations(3, math.pi, generator=torch.Generator().manual_seed(1))
    r = rotate_batch(b, R)
    c = b["ee_pos"][:, -1].mean(1)
    assert torch.allclose(r["ee_pos"][:, -1].mean(1), c, atol=1e-6)  # centre fixed
    # geometry in the gripper frame of arm 0 at the last step is unchanged
    def local(batch):
        Re, pe = batch["ee_rot"][:, -1, 0], batch["ee_pos"][:, -1, 0]
        Ra = batch["action"][..., 3:12].reshape(*batch["action"].shape[:-1], 3, 3).transpose(-1, -2)
        rel_a = torch.einsum("bji,bhaj->bhai", Re, batch["action"][..., :3] - pe[:, None, None])  # Re^T (p - pe)
        rel_p = torch.einsum("bji,btnj->btni", Re, batch["point_cloud"][..., :3] - pe[:, None, None])
        rot_a = Re.transpose(-1, -2)[:, None, None] @ Ra
        return rel_a, rel_p, rot_a
    for x, y in zip(local(b), local(r)):
        assert torch.allclose(x, y, atol=1e-5)
    for k in ("gripper",):
        assert torch.equal(r[k], b[k])
    assert torch.equal(r["point_cloud"][..., 3:], b["point_cloud"][..., 3:])
    assert torch.equal(r["action"][..., 12:], b["action"][..., 12:])
    assert not torch.allclose(r["ee_pos"], b["ee_pos"])
    same = rotate_batch(b, torch.eye(3).expand(3, 3, 3))
    assert all(torch.allclose(same[k], b[k], atol=1e-6) for k in b)


def test_random_rotations_are_proper_and_bounded():
    R = random_rotations(200, math.radians(10), generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3, dtype=torch.float64).expand(200, 3, 3), atol=1e-12)
    assert torch.allclose(torch.linalg.det(R), torch.ones(200, dtype=torch.float64))
    angle = torch.arccos(((R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1))
    assert angle.max() <= math.radians(10) + 1e-9 and angle.max() > math.radians(8)


def test_checkpoint_is_atomic_when_writing_fails(tmp_path, monkeypatch):
    ckpt.save_checkpoint(tmp_path, {"step": 3, "w": torch.ones(2)})
    real_save = torch.save

    def crash(obj, f, *a, **k):
        f.write(b"partial garbage")
        raise KeyboardInterrupt  # a kill during the write

    monkeypatch.setattr(torch, "save", crash)
    with pytest.raises(KeyboardInterrupt):
        ckpt.save_checkpoint(tmp_path, {"step": 4, "w": torch.zeros(2)})
    monkeypatch.setattr(torch, "save", real_save)
    state = ckpt.load_checkpoint(tmp_path)
    assert state["step"] == 3 and torch.equal(state["w"], torch.ones(2))
    assert ckpt.read_checkpoint_info(tmp_path)["step"] == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["last.json", "last.pt"]  # no temporary file left behind
    (tmp_path / "last.pt").write_bytes(b"torn")
    with pytest.raises(RuntimeError, match="cannot be read"):
        ckpt.load_checkpoint(tmp_path)
    assert ckpt.load_checkpoint(tmp_path / "nothing") is None


def test_rng_state_round_trip_and_step_seeding():
    state = ckpt.rng_state()
    a = (torch.rand(3), np.random.rand(3), random.random())
    ckpt.set_rng_state(state)
    b = (torch.rand(3), np.random.rand(3), random.random())
    assert torch.equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2] == b[2]
    ckpt.seed_step(0, 5, 0)
    x = torch.rand(2)
    ckpt.seed_step(0, 5, 0)
    assert torch.equal(x, torch.rand(2))
    ckpt.seed_step(0, 5, 1)
    assert not torch.equal(x, torch.rand(2))


def test_train_config_validation_and_round_trip():
    c = TrainConfig(data="a.hdf5", out="run", steps=100, eval_tilts=[0, 15])
    assert c.data == ("a.hdf5",) and c.eval_tilts == (0.0, 15.0) and c.effective_warmup_steps == 10
    assert TrainConfig.from_dict(c.to_dict()) == c
    with pytest.raises(ValueError, match="eval_task"):
        TrainConfig(data=["a"], out="r", eval_every=10)
    with pytest.raises(ValueError, match="betas"):
        TrainConfig(data=["a"], out="r", betas=(0.9, 1.0))
    with pytest.raises(ValueError, match="steps must be an integer >= 1"):
        TrainConfig(data=["a"], out="r", steps=0)
    with pytest.raises(ValueError, match="unknown TrainConfig keys"):
        TrainConfig.from_dict({**c.to_dict(), "learning_rate": 1})
    d = TrainConfig(data="a.hdf5", out="run2", steps=200, lr=3e-4, eval_task="lift")
    assert d.resume_mismatches(c) == ["lr: 0.0001 -> 0.0003"]
