"""Gripper-frame canonicalisation: translation invariance by expressing positions relative to the gripper.

(docs/design.md rule 5, the paper's canonicalised state and action.) For arm ``i`` with current gripper position ``e_i``
(the last observation step):

- every history step's end-effector position becomes ``e_i[t] - e_i`` (the current one is zero);
- every action position becomes ``a_i[h] - e_i``; rotations and gripper values are unchanged;
- the point cloud is expressed relative to the mean of the current gripper positions (one arm: the gripper itself), and
  each arm's encoder query is its gripper position in that same frame.

All steps are named functions, inverted exactly by :func:`actions_to_world`.
"""

from __future__ import annotations

import torch

__all__ = ["reference_positions", "canonicalize_obs", "actions_to_relative", "actions_to_world"]


def reference_positions(ee_pos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Current gripper positions ``(B, A, 3)`` and the scene origin ``(B, 3)`` (their mean) from
    ``ee_pos (B, To, A, 3)``."""
    current = ee_pos[:, -1]
    return current, current.mean(dim=1)


def canonicalize_obs(obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Translation-free observation; returns new tensors (the input dict is not modified).

    Returns keys ``xyz (B, To, N, 3)`` relative to the scene origin, ``rgb (B, To, N, 3)``, ``query (B, A, 3)`` the
    current gripper positions relative to the scene origin, ``ee_pos_rel (B, To, A, 3)`` each arm's history relative to
    its current position, ``ee_rot``, ``gripper`` unchanged, and ``origin (B, 3)``, ``current (B, A, 3)`` (world frame,
    for turning actions back).
    """
    current, origin = reference_positions(obs["ee_pos"])
    pc = obs["point_cloud"]
    return {
        "xyz": pc[..., :3] - origin[:, None, None, :],
        "rgb": pc[..., 3:6],
        "query": current - origin[:, None, :],
        "ee_pos_rel": obs["ee_pos"] - current[:, None],
        "ee_rot": obs["ee_rot"],
        "gripper": obs["gripper"],
        "origin": origin,
        "current": current,
    }


def actions_to_relative(action: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
    """World-frame actions ``(B, H, A, 13)`` -> positions relative to each arm's current gripper
    ``current (B, A, 3)``."""
    return torch.cat([action[..., :3] - current[:, None], action[..., 3:]], dim=-1)


def actions_to_world(action_rel: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`actions_to_relative`."""
    return torch.cat([action_rel[..., :3] + current[:, None], action_rel[..., 3:]], dim=-1)
