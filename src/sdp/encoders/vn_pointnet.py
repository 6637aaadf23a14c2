"""A vector-neuron PointNet (VN-PointNet, Deng et al. 2021): the SO(3)-equivariant point-cloud encoder of the
EquiBot-style baseline.

``xyz (B, N, 3)`` (already translation-free, e.g. relative to the gripper, and isotropically scaled) ->
``(B, C_out, 3)`` degree-1 features, rotating with the input: ``enc(xyz R^T) = enc(xyz) R^T``.

1. Local edge features on the ``k``-nearest-neighbour graph: for each point ``i`` and neighbour ``j`` the three vectors
   ``[x_j - x_i, x_i, x_i x x_j]`` (the cross product is a rotation-equivariant vector too), a :class:`VNLinear` and a
   :class:`VNLeakyReLU`, averaged over the valid neighbours -> ``(B, N, C_0, 3)``.
2. Per-point VN layers (linear, layer norm, leaky ReLU); before the last one each point's feature is concatenated with
   the mean over all points (the global context of PointNet's segmentation head).
3. A VN max-pool (the point with the largest projection on the channel mean) or a mean over the points, and a final
   :class:`VNLinear`.

Colour is not used: vector neurons carry only geometry (EquiBot uses xyz too).
"""

from __future__ import annotations

import torch
from torch import nn

from sdp.so3.vector_neurons import VNLayerNorm, VNLeakyReLU, VNLinear, VNMaxPool, vn_mean_pool

from . import gather_points, knn  # the package's public kNN (sdp.encoders._sampling)

__all__ = ["VNPointNetEncoder", "POOLS"]

POOLS = ("max", "mean")


class _VNLayer(nn.Module):
    """VNLinear -> VNLayerNorm -> VNLeakyReLU on ``(..., C_in, 3)``."""

    def __init__(self, in_channels: int, out_channels: int, negative_slope: float):
        super().__init__()
        self.linear = VNLinear(in_channels, out_channels)
        self.norm = VNLayerNorm(out_channels)
        self.act = VNLeakyReLU(out_channels, negative_slope)

    def forward(self, v: torch.Tensor) -> torch.Tensor:
        return self.act(self.norm(self.linear(v)))


class VNPointNetEncoder(nn.Module):
    """VN-PointNet: ``xyz (B, N, 3) -> (B, C_out, 3)``.

    Args:
        hidden: vector channels of the edge layer and the per-point layers (at least two entries).
        out_channels: output vector channels ``C_out``.
        k: neighbours per point of the edge layer.
        pool: ``max`` (:class:`VNMaxPool`) or ``mean``.
        negative_slope: of every :class:`VNLeakyReLU`.
    """

    def __init__(self, hidden: tuple[int, ...] = (32, 64, 128), out_channels: int = 64, k: int = 16, pool: str = "max",
                 negative_slope: float = 0.2):
        super().__init__()
        if len(hidden) < 2:
            raise ValueError(f"VNPointNetEncoder: hidden needs at least two widths, got {hidden}")
        if pool not in POOLS:
            raise ValueError(f"pool must be one of {POOLS}, got {pool!r}")
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        self.k, self.pool_kind, self.out_channels = k, pool, out_channels
        self.edge_linear = VNLinear(3, hidden[0])
        self.edge_act = VNLeakyReLU(hidden[0], negative_slope)
        layers = []
        for i, (cin, cout) in enumerate(zip(hidden[:-1], hidden[1:])):
            last = i == len(hidden) - 2
            layers.append(_VNLayer(2 * cin if last else cin, cout, negative_slope))
        self.layers = nn.ModuleList(layers)
        self.pool = VNMaxPool(hidden[-1]) if pool == "max" else None
        self.project = VNLinear(hidden[-1], out_channels)

    def extra_repr(self) -> str:
        return f"k={self.k}, pool={self.pool_kind!r}, out_channels={self.out_channels}"

    def edge_features(self, xyz: torch.Tensor) -> torch.Tensor:
        """``xyz (B, N, 3)`` -> per-point features ``(B, N, C_0, 3)`` averaged over the valid kNN edges."""
        b, n, _ = xyz.shape
        self_index = torch.arange(n, device=xyz.device).expand(b, n)
        idx, valid = knn(xyz, xyz, self.k, self_index=self_index)  # (B, N, k)
        xj = gather_points(xyz, idx)  # (B, N, k, 3)
        xi = xyz[:, :, None, :].expand_as(xj)
        edges = torch.stack([xj - xi, xi, torch.linalg.cross(xi, xj)], dim=-2)  # (B, N, k, 3 channels, 3)
        h = self.edge_act(self.edge_linear(edges))  # (B, N, k, C_0, 3)
        w = valid.to(h.dtype)[..., None, None]  # (B, N, k, 1, 1)
        return (h * w).sum(2) / w.sum(2).clamp_min(1.0)

    def forward(self, xyz: torch.Tensor) -> torch.Tensor:
        if xyz.dim() != 3 or xyz.shape[-1] != 3:
            raise ValueError(f"xyz must have shape (B, N, 3), got {tuple(xyz.shape)}")
        h = self.edge_features(xyz)
        for i, layer in enumerate(self.layers):
            if i == len(self.layers) - 1:
                h = torch.cat([h, vn_mean_pool(h, dim=1)[:, None].expand_as(h)], dim=-2)  # (B, N, 2 C, 3)
            h = layer(h)
        pooled = self.pool(h) if self.pool is not None else vn_mean_pool(h, dim=1)  # (B, C, 3)
        return self.project(pooled)
