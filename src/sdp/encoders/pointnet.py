"""Non-equivariant point-cloud encoders of the baselines: a PointNet (per-point MLP, max-pool, projection).

- DP3 (Ze et al., 2024) publishes exactly this shape: xyz only, per-point ``Linear -> LayerNorm -> ReLU`` with widths
  64, 128, 256, a max-pool over points, then ``Linear -> LayerNorm`` to a 64-dimensional scene feature.
- Diffusion Policy (Chi et al., 2023) encodes camera images with a ResNet-18. Our benchmark observes point clouds, so
  the DiffPo-C baseline uses the same PointNet with colour as input and a 128-dimensional output (the "encoded scene
  dimension" of the SDP paper's hyperparameter table). This keeps the comparison about the model, not the sensor.

Nothing here is equivariant or translation invariant: coordinates are plain input numbers.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["PointNetEncoder", "StateMLP"]


class PointNetEncoder(nn.Module):
    """PointNet: ``points (B, N, C_in) -> (B, C_out)`` (order-invariant over the ``N`` points).

    Args:
        in_channels: per-point inputs ``C_in`` (3: xyz; 6: xyz + rgb), in whatever frame and units the caller uses.
        hidden: widths of the per-point MLP.
        out_channels: scene feature size ``C_out``.
        layer_norm: LayerNorm after every per-point linear layer (DP3) or none.
        final_norm: LayerNorm after the projection (DP3) or none.
    """

    def __init__(self, in_channels: int = 3, hidden: tuple[int, ...] = (64, 128, 256), out_channels: int = 64,
                 layer_norm: bool = True, final_norm: bool = True):
        super().__init__()
        if not hidden:
            raise ValueError("PointNetEncoder: hidden must name at least one width")
        self.in_channels, self.out_channels = in_channels, out_channels
        layers: list[nn.Module] = []
        width = in_channels
        for h in hidden:
            layers += [nn.Linear(width, h), nn.LayerNorm(h) if layer_norm else nn.Identity(), nn.ReLU()]
            width = h
        self.point_mlp = nn.Sequential(*layers)
        self.project = nn.Sequential(nn.Linear(width, out_channels),
                                     nn.LayerNorm(out_channels) if final_norm else nn.Identity())

    def extra_repr(self) -> str:
        return f"in_channels={self.in_channels}, out_channels={self.out_channels}"

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        if points.dim() != 3 or points.shape[-1] != self.in_channels:
            raise ValueError(f"points must have shape (B, N, {self.in_channels}), got {tuple(points.shape)}")
        per_point = self.point_mlp(points)  # (B, N, hidden[-1])
        return self.project(per_point.max(dim=1).values)  # (B, C_out)


class StateMLP(nn.Module):
    """DP3's robot-state encoder: ``Linear -> ReLU`` per width, ``(B, S) -> (B, widths[-1])``; no widths: identity."""

    def __init__(self, in_channels: int, widths: tuple[int, ...] = (64, 64)):
        super().__init__()
        layers: list[nn.Module] = []
        width = in_channels
        for i, w in enumerate(widths):
            layers.append(nn.Linear(width, w))
            if i < len(widths) - 1:
                layers.append(nn.ReLU())
            width = w
        self.net = nn.Sequential(*layers)
        self.out_channels = width

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return self.net(state)
