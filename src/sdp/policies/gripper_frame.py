"""The frames and normalisation of every gripper-relative equivariant policy (SDP and EquiBot-style), once.

World-frame actions ``(B, H, A, 13)`` ``[p, r0, r1, r2, g]`` become the network's internal layout by subtracting each
arm's current gripper position (:mod:`sdp.policies.canonical`; the absolute ablation subtracts the world origin
instead), dividing positions by one isotropic scale (a rotation commutes with it) and mapping the gripper command to
``[-1, 1]``; back by the inverse, projecting the rotation onto SO(3). Every step is a rotation-equivariant map, so
the policy's symmetry survives its own pre- and post-processing (docs/design.md, equivariance rules).

:class:`GripperRelativeFrames` is a mixin for a :class:`~sdp.policies.base.Policy` whose config has
``relative_actions`` and ``position_scale`` and which builds its normaliser with :func:`gripper_relative_normalizer`.
"""

from __future__ import annotations

import torch

from sdp.geometry.poses import pose13_join, pose13_split, project_to_so3

from .canonical import actions_to_relative, actions_to_world, canonicalize_obs
from .diffusion import clip_pose13
from .normalizer import Normalizer

__all__ = ["GripperRelativeFrames", "gripper_relative_normalizer"]


def gripper_relative_normalizer(position_scale: str) -> Normalizer:
    """One isotropic scale for every position (``position_scale``: the statistic), min-max ranges for the gripper
    command and the gripper state."""
    return Normalizer({"position": ("isotropic", 3, position_scale), "gripper_action": ("minmax", 1),
                       "gripper_state": ("minmax", 1)})


class GripperRelativeFrames:
    """``_canonical``, ``fit_normalizer``, ``_to_internal``, ``_to_world`` and ``_clip`` of a gripper-relative policy
    (module docstring); needs ``self.config`` and ``self.normalizer``."""

    def _canonical(self, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The translation-free observation (:func:`~sdp.policies.canonical.canonicalize_obs`); in the absolute
        ablation the world origin is every arm's reference and the encoder query is the gripper's world position."""
        if self.config.relative_actions:
            return canonicalize_obs(obs)
        zero = torch.zeros_like(obs["ee_pos"])
        can = canonicalize_obs({**obs, "ee_pos": zero})
        can.update(query=obs["ee_pos"][:, -1], ee_pos_rel=obs["ee_pos"], current=zero[:, -1])
        return can

    def fit_normalizer(self, batch: dict[str, torch.Tensor]) -> None:
        """Fit the isotropic position scale (actions and history, relative) and the gripper ranges from training
        samples (``point_cloud`` unused)."""
        current = batch["ee_pos"][:, -1] if self.config.relative_actions else torch.zeros_like(batch["ee_pos"][:, -1])
        rel = actions_to_relative(batch["action"], current)
        state = batch["ee_pos"] - current[:, None]
        self.normalizer.fit({
            "position": torch.cat([rel[..., :3].reshape(-1, 3), state.reshape(-1, 3)]),
            "gripper_action": batch["action"][..., 12:13],
            "gripper_state": batch["gripper"],
        })

    def _to_internal(self, action: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
        """World actions ``(B, H, A, 13)`` -> internal layout ``[p / s, r0, r1, r2, g~]`` relative to ``current``."""
        rel = actions_to_relative(action, current)
        return torch.cat([self.normalizer.normalize("position", rel[..., :3]), rel[..., 3:12],
                          self.normalizer.normalize("gripper_action", rel[..., 12:13])], dim=-1)

    def _to_world(self, x: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
        """Internal layout -> world actions: un-normalised, rotations projected onto SO(3), the gripper as executed
        (:meth:`~sdp.policies.base.Policy.executed_gripper`)."""
        p, R, g = pose13_split(x)
        g = self.executed_gripper(g)
        rel = pose13_join(self.normalizer.unnormalize("position", p), project_to_so3(R),
                          self.normalizer.unnormalize("gripper_action", g))
        return actions_to_world(rel, current)

    def _clip(self, x: torch.Tensor) -> torch.Tensor:
        """The equivariant clip of a clean-sample estimate (internal layout) to the range of the training data."""
        return clip_pose13(x, position_max_norm=self.normalizer.bound("position"))
