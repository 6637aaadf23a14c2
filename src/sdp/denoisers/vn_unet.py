"""A vector-neuron temporal U-net: the SO(3)-equivariant denoiser of the EquiBot-style baseline (degree 1 only).

Features are pairs ``(v, s)``: ``v (B, T, C, 3)`` vectors (rotating, :mod:`sdp.so3.vector_neurons`) and
``s (B, T, C)`` invariant scalars, at every level of Diffusion Policy's U-net shape (:mod:`sdp.denoisers.unet1d`):

- temporal convs mix channels over a kernel of steps with the same weights on x, y, z and no vector bias;
- a residual block is conv block (conv, VN layer norm / LayerNorm, VN leaky ReLU / Mish), FiLM, ``s += W inv(v)``
  (invariants of the vectors, so geometry reaches the gripper output: docs/design.md rule 10), conv block, skip;
- FiLM kept equivariant: vectors are scaled by invariant per-channel factors and shifted by a learned linear map of the
  condition vectors, ``v <- gamma(c_s) v + W c_v``; scalars get a plain FiLM ``gamma(c_s) s + beta(c_s)``;
- the invariant condition ``c_s`` = [diffusion-step embedding, invariants of the condition vectors, condition scalars].
"""

from __future__ import annotations

import torch
from torch import nn

from sdp.so3 import sinusoidal_embedding
from sdp.so3.vector_neurons import VNInvariant, VNLayerNorm, VNLeakyReLU, VNLinear, check_vectors

__all__ = ["VNTemporalConv", "VNConvBlock", "VNResBlock", "VNUnet1D"]


class VNTemporalConv(nn.Module):
    """Temporal conv of ``(v (B, T, C_in, 3), s (B, T, C_in))``; ``transposed`` for upsampling. Vector part: no bias."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int = 1,
                 padding: int | None = None, transposed: bool = False):
        super().__init__()
        padding = kernel_size // 2 if padding is None else padding
        conv = nn.ConvTranspose1d if transposed else nn.Conv1d
        self.vec = conv(in_channels, out_channels, kernel_size, stride=stride, padding=padding, bias=False)
        self.scal = conv(in_channels, out_channels, kernel_size, stride=stride, padding=padding)

    def forward(self, v: torch.Tensor, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b, t, c, _ = v.shape
        vt = v.permute(0, 3, 2, 1).reshape(b * 3, c, t)  # (B 3, C, T): x, y, z share the weights
        vo = self.vec(vt)
        vo = vo.reshape(b, 3, vo.shape[1], vo.shape[2]).permute(0, 3, 2, 1)  # (B, T', C_out, 3)
        so = self.scal(s.transpose(1, 2)).transpose(1, 2)  # (B, T', C_out)
        return vo, so


class VNConvBlock(nn.Module):
    """Conv -> norm (VN layer norm, LayerNorm) -> activation (VN leaky ReLU, Mish), on ``(v, s)``."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, negative_slope: float):
        super().__init__()
        self.conv = VNTemporalConv(in_channels, out_channels, kernel_size)
        self.vnorm, self.snorm = VNLayerNorm(out_channels), nn.LayerNorm(out_channels)
        self.vact, self.sact = VNLeakyReLU(out_channels, negative_slope), nn.Mish()

    def forward(self, v: torch.Tensor, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        v, s = self.conv(v, s)
        return self.vact(self.vnorm(v)), self.sact(self.snorm(s))


class VNResBlock(nn.Module):
    """Residual block with equivariant FiLM; ``cond_v (B, G_v, 3)``, ``cond_s (B, G_s)`` -> ``(v, s)`` of ``C_out``."""

    def __init__(self, in_channels: int, out_channels: int, cond_vectors: int, cond_scalars: int, kernel_size: int,
                 negative_slope: float):
        super().__init__()
        self.out_channels = out_channels
        self.block1 = VNConvBlock(in_channels, out_channels, kernel_size, negative_slope)
        self.block2 = VNConvBlock(out_channels, out_channels, kernel_size, negative_slope)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_scalars, 3 * out_channels))
        self.film_vec = VNLinear(cond_vectors, out_channels)
        self.invariants = VNInvariant(out_channels, out_channels)
        self.skip_v = VNLinear(in_channels, out_channels)
        self.skip_s = nn.Linear(in_channels, out_channels) if in_channels != out_channels else nn.Identity()

    def forward(self, v: torch.Tensor, s: torch.Tensor, cond_v: torch.Tensor, cond_s: torch.Tensor):
        h_v, h_s = self.block1(v, s)
        gamma_v, gamma_s, beta_s = self.film(cond_s)[:, None].split(self.out_channels, dim=-1)  # (B, 1, C) each
        h_v = gamma_v[..., None] * h_v + self.film_vec(cond_v)[:, None]  # invariant scale, equivariant shift
        h_s = gamma_s * h_s + beta_s + self.invariants(h_v)  # (B, T, C): geometry reaches the scalars
        h_v, h_s = self.block2(h_v, h_s)
        return h_v + self.skip_v(v), h_s + self.skip_s(s)


class VNUnet1D(nn.Module):
    """``(v (B, T, D_v, 3), s (B, T, D_s), t (B,), cond_v (B, G_v, 3), cond_s (B, G_s)) -> (v', s')`` of the same
    shapes.

    Args:
        vec_dim, scal_dim: vector and scalar channels per step of the input and output (``D_v``, ``D_s``).
        cond_vectors, cond_scalars: condition sizes ``G_v``, ``G_s`` (``G_s`` may be 0).
        dims: channels per level (each level has ``C`` vectors and ``C`` scalars); ``T`` divisible by
            ``2 ** (len(dims) - 1)``.
        kernel_size: temporal kernel; time_channels: diffusion-step embedding size;
        cond_invariants: invariant scalars drawn from the condition vectors for the FiLM scales;
        negative_slope: of the VN leaky ReLUs.
    """

    def __init__(self, vec_dim: int, scal_dim: int, cond_vectors: int, cond_scalars: int,
                 dims: tuple[int, ...] = (256, 512, 1024), kernel_size: int = 5, time_channels: int = 128,
                 cond_invariants: int = 64, negative_slope: float = 0.2):
        super().__init__()
        if not dims:
            raise ValueError("dims must name at least one level")
        self.vec_dim, self.scal_dim, self.dims = vec_dim, scal_dim, tuple(dims)
        self.cond_vectors, self.cond_scalars, self.time_channels = cond_vectors, cond_scalars, time_channels
        self.time_mlp = nn.Sequential(nn.Linear(time_channels, 4 * time_channels), nn.Mish(),
                                      nn.Linear(4 * time_channels, time_channels))
        self.cond_inv = VNInvariant(cond_vectors, cond_invariants)
        g_s = time_channels + cond_invariants + cond_scalars

        def res(i: int, o: int) -> VNResBlock:
            return VNResBlock(i, o, cond_vectors, g_s, kernel_size, negative_slope)

        levels = [vec_dim, *dims]
        self.lift_s = nn.Linear(scal_dim, vec_dim) if scal_dim != vec_dim else nn.Identity()  # scalars to D_v channels
        self.down = nn.ModuleList()
        for k, (i, o) in enumerate(zip(levels[:-1], levels[1:])):
            last = k == len(dims) - 1
            self.down.append(nn.ModuleList([res(i, o), res(o, o), None if last else VNTemporalConv(o, o, 3, stride=2)]))
        self.mid = nn.ModuleList([res(dims[-1], dims[-1]), res(dims[-1], dims[-1])])
        self.up = nn.ModuleList()
        rev = list(reversed(dims))
        for o, i in zip(rev[:-1], rev[1:]):
            self.up.append(nn.ModuleList([res(2 * o, i), res(i, i),
                                          VNTemporalConv(i, i, 4, stride=2, padding=1, transposed=True)]))
        self.final = VNConvBlock(dims[0], dims[0], kernel_size, negative_slope)
        self.out_v = VNLinear(dims[0], vec_dim)
        self.out_s = nn.Linear(dims[0], scal_dim)

    def extra_repr(self) -> str:
        return f"vec_dim={self.vec_dim}, scal_dim={self.scal_dim}, dims={self.dims}"

    def forward(self, v: torch.Tensor, s: torch.Tensor, t: torch.Tensor, cond_v: torch.Tensor,
                cond_s: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        check_vectors(v, self.vec_dim, "VNUnet1D input")
        check_vectors(cond_v, self.cond_vectors, "VNUnet1D condition")
        b, horizon = v.shape[:2]
        factor = 2 ** (len(self.dims) - 1)
        if horizon % factor:
            raise ValueError(f"horizon {horizon} must be divisible by {factor} (2 ** (levels - 1))")
        if tuple(s.shape) != (b, horizon, self.scal_dim):
            raise ValueError(f"scalars must have shape ({b}, {horizon}, {self.scal_dim}), got {tuple(s.shape)}")
        if cond_s is None:
            cond_s = v.new_zeros(b, 0)
        if tuple(cond_s.shape) != (b, self.cond_scalars):
            raise ValueError(f"cond_s must have shape ({b}, {self.cond_scalars}), got {tuple(cond_s.shape)}")
        t_emb = self.time_mlp(sinusoidal_embedding(t, self.time_channels).to(v.dtype))  # (B, C_t)
        c_s = torch.cat([t_emb, self.cond_inv(cond_v), cond_s], dim=-1)  # (B, G_s'), invariant
        h_v, h_s = v, self.lift_s(s)
        skips = []
        for res1, res2, down in self.down:
            h_v, h_s = res1(h_v, h_s, cond_v, c_s)
            h_v, h_s = res2(h_v, h_s, cond_v, c_s)
            skips.append((h_v, h_s))
            if down is not None:
                h_v, h_s = down(h_v, h_s)
        for block in self.mid:
            h_v, h_s = block(h_v, h_s, cond_v, c_s)
        for res1, res2, up in self.up:
            sv, ss = skips.pop()
            h_v, h_s = torch.cat([h_v, sv], dim=-2), torch.cat([h_s, ss], dim=-1)
            h_v, h_s = res1(h_v, h_s, cond_v, c_s)
            h_v, h_s = up(*res2(h_v, h_s, cond_v, c_s))
        h_v, h_s = self.final(h_v, h_s)
        return self.out_v(h_v), self.out_s(h_s)
