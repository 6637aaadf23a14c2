"""DP3 (3D Diffusion Policy, Ze et al. 2024) and its gripper-frame ablation DP3-canonical.

DP3 is Diffusion Policy's pipeline (:mod:`sdp.policies.diffpo`) with its own published choices, which are this
config's defaults: an xyz-only PointNet with LayerNorm (64, 128, 256 per point, max-pool, projection to 64 with
LayerNorm), a state MLP (64, 64), the 1-D conditional U-net with widths 512, 1024, 2048, ``sample`` prediction, and
DDIM with 10 inference steps over 100 training steps. Actions are absolute (world frame), min-max normalised per axis.

``canonical=True`` is the SDP paper's **DP3-canonical** ablation: the point cloud, the robot state and the action
trajectory are expressed in the current gripper frame of the first arm, position *and* rotation:
``x -> R_e^T (x - e)``, ``M -> R_e^T M``. Every input the network sees is then invariant under a world motion
``g = (R, t)``, so the predicted world-frame trajectory moves with the scene exactly:
``pi(g obs, eps) = g pi(obs, eps)`` for the *same* noise ``eps`` (SE(3) invariant features, equivariant output).
"""

from __future__ import annotations

import torch

from .configuration_dp3 import DP3Config
from .diffpo import DiffusionPolicyC

__all__ = ["DP3Config", "DP3Policy"]


class DP3Policy(DiffusionPolicyC):
    """DP3 / DP3-canonical. See the module docstring; the interface is :class:`~sdp.policies.base.Policy`'s."""

    name = "dp3"
    config_class = DP3Config

    def _frame(self, obs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """World (DP3) or the first arm's current gripper pose (DP3-canonical): origin ``(B, 3)``, axes
        ``(B, 3, 3)``."""
        if not self.config.canonical:
            return super()._frame(obs)
        return obs["ee_pos"][:, -1, 0], obs["ee_rot"][:, -1, 0]
