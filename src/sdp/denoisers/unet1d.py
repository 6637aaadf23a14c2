"""The 1-D conditional U-net with FiLM of Diffusion Policy (Chi et al., 2023), used by the DiffPo-C and DP3 baselines.

A U-net over the action horizon: at each level two residual blocks (temporal conv -> GroupNorm -> Mish, FiLM by the
condition, temporal conv -> GroupNorm -> Mish, plus a 1x1 skip), then a strided-conv downsampling; a middle of two
residual blocks; the mirror image with transposed-conv upsampling and skip connections; a final conv block and a 1x1
projection. The FiLM condition is ``[diffusion-step embedding, global condition]``; each residual block maps it (Mish ->
Linear) to a per-channel scale and bias. Nothing here is equivariant: channels are plain numbers.

Published widths: ``down_dims = (256, 512, 1024)`` (Diffusion Policy's default; its image configs use 512/1024/2048),
kernel 5, GroupNorm with 8 groups, step embedding 128 (256 in the paper's code for low-dimensional tasks).

Axis letters: ``B`` batch, ``T`` horizon steps, ``D`` action channels, ``C`` feature channels, ``G`` global condition.
"""

from __future__ import annotations

import torch
from torch import nn

from sdp.so3 import sinusoidal_embedding

__all__ = ["Conv1dBlock", "ConditionalResidualBlock1D", "ConditionalUnet1D"]


class Conv1dBlock(nn.Module):
    """Temporal conv (same padding) -> GroupNorm -> Mish: ``(B, C_in, T) -> (B, C_out, T)``."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, n_groups: int):
        super().__init__()
        if out_channels % n_groups:
            raise ValueError(f"GroupNorm: {out_channels} channels are not divisible into {n_groups} groups")
        self.block = nn.Sequential(
            nn.Conv1d(in_channels, out_channels, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(n_groups, out_channels),
            nn.Mish(),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.block(x)


class ConditionalResidualBlock1D(nn.Module):
    """Two conv blocks with FiLM between them and a residual connection.

    FiLM: ``h <- scale(c) * h + bias(c)`` per channel (``film_scale=False``: bias only), with ``(scale, bias)`` a
    linear map of ``Mish(c)``. Shapes: ``x (B, C_in, T)``, ``cond (B, C_cond)`` -> ``(B, C_out, T)``.
    """

    def __init__(self, in_channels: int, out_channels: int, cond_channels: int, kernel_size: int = 5, n_groups: int = 8,
                 film_scale: bool = True):
        super().__init__()
        self.out_channels = out_channels
        self.film_scale = film_scale
        self.block1 = Conv1dBlock(in_channels, out_channels, kernel_size, n_groups)
        self.block2 = Conv1dBlock(out_channels, out_channels, kernel_size, n_groups)
        self.cond_encoder = nn.Sequential(nn.Mish(), nn.Linear(cond_channels, (2 if film_scale else 1) * out_channels))
        self.skip = nn.Conv1d(in_channels, out_channels, 1) if in_channels != out_channels else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        h = self.block1(x)
        film = self.cond_encoder(cond)[:, :, None]  # (B, 2 C_out or C_out, 1), broadcast over T
        if self.film_scale:
            scale, bias = film.split(self.out_channels, dim=1)
            h = scale * h + bias
        else:
            h = h + film
        return self.block2(h) + self.skip(x)


class ConditionalUnet1D(nn.Module):
    """Diffusion Policy's conditional 1-D U-net: ``(x (B, T, D), t (B,), global_cond (B, G)) -> (B, T, D)``.

    Args:
        input_dim: action channels ``D`` per step (input and output).
        global_cond_dim: size ``G`` of the global condition (observation features), 0 for none.
        down_dims: channels per level; the horizon ``T`` must be divisible by ``2 ** (len(down_dims) - 1)``.
        kernel_size: temporal kernel of every conv.
        n_groups: GroupNorm groups (every width must be divisible by it).
        time_channels: diffusion-step embedding size (sinusoid, then Linear -> Mish -> Linear).
        film_scale: FiLM with scale and bias (Diffusion Policy's ``cond_predict_scale``), else bias only.
    """

    def __init__(self, input_dim: int, global_cond_dim: int, down_dims: tuple[int, ...] = (256, 512, 1024),
                 kernel_size: int = 5, n_groups: int = 8, time_channels: int = 128, film_scale: bool = True):
        super().__init__()
        if not down_dims:
            raise ValueError("down_dims must name at least one level")
        if time_channels % 2:
            raise ValueError(f"time_channels must be even (sinusoidal embedding), got {time_channels}")
        self.input_dim, self.global_cond_dim, self.down_dims = input_dim, global_cond_dim, tuple(down_dims)
        self.time_channels = time_channels
        self.time_mlp = nn.Sequential(nn.Linear(time_channels, 4 * time_channels), nn.Mish(),
                                      nn.Linear(4 * time_channels, time_channels))
        cond = time_channels + global_cond_dim
        dims = [input_dim, *down_dims]

        def res(i: int, o: int) -> ConditionalResidualBlock1D:
            return ConditionalResidualBlock1D(i, o, cond, kernel_size, n_groups, film_scale)

        self.down = nn.ModuleList()
        for k, (i, o) in enumerate(zip(dims[:-1], dims[1:])):
            last = k == len(down_dims) - 1
            self.down.append(nn.ModuleList([res(i, o), res(o, o),
                                            nn.Identity() if last else nn.Conv1d(o, o, 3, stride=2, padding=1)]))
        self.mid = nn.ModuleList([res(down_dims[-1], down_dims[-1]), res(down_dims[-1], down_dims[-1])])
        self.up = nn.ModuleList()
        rev = list(reversed(down_dims))
        for o, i in zip(rev[:-1], rev[1:]):  # every up level doubles T; the finest skip stays unused, as published
            self.up.append(nn.ModuleList([res(2 * o, i), res(i, i), nn.ConvTranspose1d(i, i, 4, stride=2, padding=1)]))
        self.final = nn.Sequential(Conv1dBlock(down_dims[0], down_dims[0], kernel_size, n_groups),
                                   nn.Conv1d(down_dims[0], input_dim, 1))

    def extra_repr(self) -> str:
        return f"input_dim={self.input_dim}, global_cond_dim={self.global_cond_dim}, down_dims={self.down_dims}"

    def forward(self, x: torch.Tensor, t: torch.Tensor, global_cond: torch.Tensor | None = None) -> torch.Tensor:
        if x.dim() != 3 or x.shape[-1] != self.input_dim:
            raise ValueError(f"x must have shape (B, T, {self.input_dim}), got {tuple(x.shape)}")
        factor = 2 ** (len(self.down_dims) - 1)
        if x.shape[1] % factor:
            raise ValueError(f"horizon {x.shape[1]} must be divisible by {factor} (2 ** (levels - 1))")
        b = x.shape[0]
        if t.dim() == 0:
            t = t.expand(b)
        cond = self.time_mlp(sinusoidal_embedding(t, self.time_channels).to(x.dtype))  # (B, C_t)
        if self.global_cond_dim:
            if global_cond is None or tuple(global_cond.shape) != (b, self.global_cond_dim):
                got = None if global_cond is None else tuple(global_cond.shape)
                raise ValueError(f"global_cond must have shape ({b}, {self.global_cond_dim}), got {got}")
            cond = torch.cat([cond, global_cond], dim=-1)  # (B, C_t + G)
        h = x.transpose(1, 2)  # (B, D, T)
        skips = []
        for res1, res2, down in self.down:
            h = res2(res1(h, cond), cond)
            skips.append(h)
            h = down(h)
        for block in self.mid:
            h = block(h, cond)
        for res1, res2, up in self.up:
            h = torch.cat([h, skips.pop()], dim=1)
            h = up(res2(res1(h, cond), cond))
        return self.final(h).transpose(1, 2)  # (B, T, D)
