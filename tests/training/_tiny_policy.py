"""A tiny deterministic policy for testing the training loop, evaluation and deployment without the SDP model.

It follows docs/interfaces.md: an MLP maps the gripper-relative observation (history of end-effector states and the
mean point relative to the gripper) to the gripper-relative action chunk; loss = MSE in normalised units. Positions use
an isotropic normaliser (one scale, no offset), as an equivariant policy's would.

Set ``TINY_POLICY_SLEEP`` (seconds) to make every ``compute_loss`` slower, so a test can kill a run mid-way.
"""

from __future__ import annotations

import dataclasses
import os
import time
from typing import ClassVar

import torch
from torch import nn

from sdp.policies.base import Policy
from sdp.policies.config import PolicyConfig
from sdp.policies.normalizer import Normalizer


@dataclasses.dataclass
class TinyConfig(PolicyConfig):
    """Attributes: hidden: MLP width (plus the base fields)."""

    n_points: int = 32
    horizon: int = 4
    n_action_steps: int = 2
    hidden: int = 32

    PRESETS: ClassVar[dict] = {"test": {"hidden": 16}}
    TRAIN_RECIPES: ClassVar[dict] = {"test": {"steps": 3, "batch_size": 2, "lr": 2e-3, "threads": 1}}


class TinyPolicy(Policy):
    name = "tiny"
    config_class = TinyConfig

    def __init__(self, config: TinyConfig):
        super().__init__(config)
        c = config
        n_in = c.n_obs_steps * c.n_arms * 13 + 3
        self.net = nn.Sequential(nn.Linear(n_in, c.hidden), nn.Mish(), nn.Linear(c.hidden, c.horizon * c.n_arms * 13))
        self.normalizer = Normalizer({"pos": ("isotropic", 3)})

    def fit_normalizer(self, batch):
        rel = batch["action"][..., :3] - batch["ee_pos"][:, -1:, :, :]
        self.normalizer.fit({"pos": rel})

    def _features(self, obs):
        cur = obs["ee_pos"][:, -1]  # (B, A, 3)
        B = cur.shape[0]
        pos = self.normalizer.normalize("pos", obs["ee_pos"] - cur[:, None])
        state = torch.cat([pos, obs["ee_rot"].flatten(-2), obs["gripper"]], -1)  # (B, To, A, 13)
        centre = obs["point_cloud"][:, -1, :, :3].mean(1) - cur.mean(1)  # (B, 3)
        return torch.cat([state.reshape(B, -1), self.normalizer.normalize("pos", centre)], -1), cur

    def _target(self, batch, cur):
        a = batch["action"]
        return torch.cat([self.normalizer.normalize("pos", a[..., :3] - cur[:, None]), a[..., 3:]], -1)

    def compute_loss(self, batch):
        delay = float(os.environ.get("TINY_POLICY_SLEEP", "0"))
        if delay:
            time.sleep(delay)
        x, cur = self._features(batch)
        pred = self.net(x).reshape(batch["action"].shape)
        return nn.functional.mse_loss(pred, self._target(batch, cur))

    @torch.no_grad()
    def predict_action(self, obs, initial_noise=None, generator=None):
        x, cur = self._features(obs)
        c = self.config
        out = self.net(x).reshape(x.shape[0], c.horizon, c.n_arms, 13)
        pos = self.normalizer.unnormalize("pos", out[..., :3]) + cur[:, None]
        M = out[..., 3:12].reshape(*out.shape[:-1], 3, 3).transpose(-1, -2)  # columns -> matrix
        U, _, Vh = torch.linalg.svd(M)
        d = torch.sign(torch.linalg.det(U @ Vh))
        U = torch.cat([U[..., :2], U[..., 2:] * d[..., None, None]], -1)
        R = U @ Vh
        return {"action": torch.cat([pos, R.transpose(-1, -2).reshape(*out.shape[:-1], 9), out[..., 12:]], -1)}
