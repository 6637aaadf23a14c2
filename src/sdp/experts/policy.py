"""Scripted "policies" with the policy API, for testing the runner and as reference points in tables.

- :class:`ExpertPolicy`: the task's scripted expert behind ``predict_action`` (it reads the simulators handed to it by
  the runner through ``attach_envs``; re-plans every step: ``n_action_steps = 1``). Its success rate is the expert's.
- :class:`HoldPolicy`: does nothing: every predicted action is the current gripper pose with the gripper open.

Both return ``{"action": (B, H, A, 13)}`` torch tensors in the world frame, like a learned policy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sdp.experts import make_expert

__all__ = ["ScriptedConfig", "ExpertPolicy", "HoldPolicy"]


@dataclass
class ScriptedConfig:
    """The policy-config fields the runner reads (see docs/interfaces.md)."""

    n_arms: int = 1
    n_obs_steps: int = 2
    horizon: int = 2
    n_action_steps: int = 1
    n_points: int = 1024


class ExpertPolicy:
    """The scripted expert of every environment of the wave, one action per call (index ``To - 1`` of the horizon)."""

    def __init__(self, n_arms: int = 1, n_points: int = 1024):
        self.config = ScriptedConfig(n_arms=n_arms, n_points=n_points)
        self._experts: list = []

    def reset(self) -> None:
        self._experts = []

    def attach_envs(self, envs) -> None:
        """Called by the runner after the wave's resets: one expert per environment."""
        self._experts = [make_expert(env) for env in envs]

    def predict_action(self, obs: dict, initial_noise=None) -> dict:
        import torch

        if not self._experts:
            raise RuntimeError("ExpertPolicy needs attach_envs(envs) before predict_action")
        B = obs["ee_pos"].shape[0]
        if B != len(self._experts):
            raise ValueError(f"batch of {B} observations for {len(self._experts)} environments")
        cfg = self.config
        a = np.stack([ex.act() for ex in self._experts])  # (B, A, 13)
        out = np.repeat(a[:, None], cfg.horizon, axis=1)  # (B, H, A, 13); index To - 1 is executed
        return {"action": torch.as_tensor(out, dtype=obs["ee_pos"].dtype, device=obs["ee_pos"].device)}


class HoldPolicy:
    """Holds the current pose (latest observation) with the gripper open, for ``n_action_steps = 8`` steps per call."""

    def __init__(self, n_arms: int = 1, n_points: int = 1024, horizon: int = 16, n_action_steps: int = 8):
        self.config = ScriptedConfig(n_arms=n_arms, n_points=n_points, horizon=horizon, n_action_steps=n_action_steps)

    def reset(self) -> None:
        pass

    def predict_action(self, obs: dict, initial_noise=None) -> dict:
        import torch

        pos = obs["ee_pos"][:, -1]  # (B, A, 3)
        rot = obs["ee_rot"][:, -1]  # (B, A, 3, 3)
        cols = rot.transpose(-1, -2).reshape(*rot.shape[:2], 9)  # R[:,0], R[:,1], R[:,2]
        grip = -torch.ones(*pos.shape[:2], 1, dtype=pos.dtype, device=pos.device)
        a = torch.cat([pos, cols, grip], dim=-1)  # (B, A, 13)
        return {"action": a[:, None].expand(-1, self.config.horizon, -1, -1).clone()}
