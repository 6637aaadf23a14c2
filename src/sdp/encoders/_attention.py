r"""Equivariant graph attention with SO(2) convolutions in the edge frame (eSCN / EquiformerV2 style).

For every edge ``j -> i`` (source ``j``, target ``i``, ``r = x_j - x_i`` in metres):

1. rotate the source's features into the edge frame: ``x_e = D(Q) h_j``, ``Q = edge_rotation(r)``;
2. ``z, a = SO2Linear_1(x_e, rad)`` with radial weights ``rad = RadialMLP(RBF(|r|), h_j^0, h_i^0)``; ``a`` are invariant
   extra ``m = 0`` outputs: per-head attention features and per-(channel, degree) gates;
3. logits ``w_h . silu(LN(a_h))`` per head, softmax over the target's neighbours (invalid edges masked): ``alpha_hij``;
4. value ``v = SO2Linear_2(alpha ⊙ gate(z))`` with ``gate``: ``silu`` on degree 0, ``sigmoid(g_{c,l})`` scaling of every
   other coefficient (SO(2) equivariant in the edge frame, so the whole map is exactly SO(3) equivariant); head ``h``
   owns the hidden channels ``h C/H .. (h+1) C/H`` and its weights scale them (fused with the gate: no extra pass);
5. ``out_i = proj( sum_j D(Q)^T v_ij )``.

Every edge-frame operation commutes with rotations about ``y``, so the roll of ``Q`` about the edge axis (which is
arbitrary) drops out, and rotating the scene rotates the output by its Wigner-D matrix.

Shapes: sources ``h_src (B, S, C, K)``, targets ``T``, neighbours per target ``k``; ``K = (L+1)**2``.
"""

from __future__ import annotations

import torch
from torch import nn

from sdp.so3 import SO3Linear, full_precision, num_coeffs

from ._edge_frame import SAFE_AXIS, edge_frame_wigner, to_edge_frame
from ._layer_norm import layer_norm
from ._radial import GaussianRBF, RadialMLP
from ._sampling import gather_points
from ._so2_linear import SO2Linear, packed_degrees

__all__ = ["SO2GraphAttention"]


class SO2GraphAttention(nn.Module):
    """Multi-head SO(2)-convolution graph attention from sources onto targets.

    Args:
        channels: ``C`` of the input, hidden and output features.
        lmax: maximum degree ``L``.
        mmax: maximum order in the edge frame (``<= L``; default ``L``).
        n_heads: attention heads; must divide ``channels``.
        alpha_channels: invariant features per head that make the logits.
        n_rbf: Gaussian radial basis functions (log-spaced) on ``radial_range``.
        radial_range: ``(r_min, r_max)`` of the radial basis, metres.
        radial_hidden: hidden width of the radial MLP.
        use_target: feed the target's degree-0 features into the radial MLP (targets that have features).
        scalar_input: the sources carry degree 0 only (the first level): then the edge frame holds one coefficient per
            channel, no rotation of the inputs is needed and only ``m = 0`` exists (``mmax`` is set to 0). Same function
            as the general path on such inputs, at a fraction of the cost.
    """

    def __init__(self, channels: int, lmax: int, mmax: int | None = None, n_heads: int = 4, alpha_channels: int = 8,
                 n_rbf: int = 32, radial_range: tuple[float, float] = (0.005, 2.0), radial_hidden: int = 32,
                 use_target: bool = True, scalar_input: bool = False):
        super().__init__()
        mmax = 0 if scalar_input else (lmax if mmax is None else mmax)
        if channels % n_heads:
            raise ValueError(f"n_heads={n_heads} must divide channels={channels}")
        self.channels, self.lmax, self.mmax = channels, lmax, mmax
        self.n_heads, self.alpha_channels = n_heads, alpha_channels
        self.use_target, self.scalar_input = use_target, scalar_input
        self.conv1 = SO2Linear(channels, channels, lmax, mmax, extra_m0=n_heads * alpha_channels + channels * lmax)
        self.conv2 = SO2Linear(channels, channels, lmax, mmax, bias=False)
        self.rbf = GaussianRBF(n_rbf, *radial_range)
        radial_size = channels if scalar_input else self.conv1.radial_size
        self.radial = RadialMLP(n_rbf, channels, radial_hidden, radial_size, use_target=use_target)
        self.alpha_norm = nn.LayerNorm(alpha_channels)
        self.alpha_dot = nn.Parameter(torch.randn(n_heads, alpha_channels) / alpha_channels**0.5)
        self.proj = SO3Linear(channels, channels, lmax)
        self.register_buffer("gate_index", packed_degrees(lmax, mmax)[1:] - 1, persistent=False)

    def extra_repr(self) -> str:
        return (f"channels={self.channels}, lmax={self.lmax}, mmax={self.mmax}, heads={self.n_heads}, "
                f"alpha={self.alpha_channels}")

    def _check(self, h_src, s_tgt, r, idx, valid) -> None:
        B, S = h_src.shape[:2]
        if h_src.dim() != 4 or h_src.shape[2:] != (self.channels, num_coeffs(self.lmax)):
            raise ValueError(f"h_src must be (B, S, {self.channels}, {num_coeffs(self.lmax)}), "
                             f"got {tuple(h_src.shape)}")
        if r.dim() != 4 or r.shape[0] != B or r.shape[-1] != 3 or idx.shape != r.shape[:-1] or valid.shape != idx.shape:
            raise ValueError(f"r (B, T, k, 3), idx and valid (B, T, k) disagree: {tuple(r.shape)}, {tuple(idx.shape)}, "
                             f"{tuple(valid.shape)}")
        if s_tgt is not None and s_tgt.shape != (B, r.shape[1], self.channels):
            raise ValueError(f"s_tgt must be (B, T, {self.channels}), got {tuple(s_tgt.shape)}")

    def _gate(self, blocks: list[torch.Tensor], g: torch.Tensor, weight: torch.Tensor) -> list[torch.Tensor]:
        """Order blocks ``[(E, rows_m, C)]``, gate logits ``g (E, L, C)``, attention weights per channel
        ``weight (E, C)`` -> ``weight * gate(z)``: ``silu`` on degree 0, every coefficient of degree ``l > 0`` times
        ``sigmoid(g_l)``. One factor per channel and degree (SO(2) equivariant); the attention weights ride along for
        free."""
        E, C, L = g.shape[0], self.channels, self.lmax
        w = weight[:, None, :]  # (E, 1, C)
        s = torch.sigmoid(g) * w  # (E, L, C)
        z00, z0l = torch.split(blocks[0], [1, L], dim=1)  # degree 0, and the m = 0 coefficients of l = 1..L
        out = [torch.cat([nn.functional.silu(z00) * w, z0l * s], dim=1)]
        for m, z in enumerate(blocks[1:], start=1):  # rows (-m, l = m..L), (+m, l = m..L)
            out.append((z.view(E, 2, L - m + 1, C) * s[:, None, m - 1:]).view(E, -1, C))
        return out

    def _logits(self, alpha: torch.Tensor) -> torch.Tensor:
        """Invariant attention features ``(..., heads * A)`` -> logits ``(..., heads)``."""
        a = alpha.unflatten(-1, (self.n_heads, self.alpha_channels))
        a = nn.functional.silu(layer_norm(a, self.alpha_norm))
        return torch.einsum("...ha,ha->...h", a, self.alpha_dot)  # (..., H, A) x (H, A) -> (..., H)

    def _softmax(self, logits: torch.Tensor, valid: torch.Tensor, dim: int) -> torch.Tensor:
        """Softmax over neighbours with invalid edges masked; rows without a valid edge give zeros."""
        masked = logits.masked_fill(~valid, torch.finfo(logits.dtype).min)
        return torch.softmax(masked, dim=dim) * valid

    def forward(self, h_src: torch.Tensor, s_tgt: torch.Tensor | None, r: torch.Tensor, idx: torch.Tensor,
                valid: torch.Tensor) -> torch.Tensor:
        """``h_src (B, S, C, K)``, ``s_tgt (B, T, C)`` or None, ``r (B, T, k, 3)``, ``idx, valid (B, T, k)`` ->
        ``(B, T, C, K)``."""
        self._check(h_src, s_tgt, r, idx, valid)
        B, T, k = idx.shape
        C, E = self.channels, B * T * k
        # geometry is a constant of the graph (as the discrete FPS / kNN choices are): no gradient to the coordinates
        r = torch.where(valid[..., None], r.detach(), r.new_tensor(SAFE_AXIS))
        # radial weights (E, F) from edge length and the end points' degree-0 features (projected per node)
        src_term, tgt_term = self.radial.node_terms(h_src[..., 0], s_tgt if self.use_target else None)
        tgt_term = None if tgt_term is None else tgt_term[:, :, None]  # (B, T, 1, R)
        with full_precision(r.device):  # edge geometry in full precision under autocast (sdp.so3._autocast)
            basis = self.rbf(r.norm(dim=-1))
            P = edge_frame_wigner(r, self.lmax, self.mmax)  # (B, T, k, K', K)
        rad = self.radial(basis, gather_points(src_term, idx), tgt_term).reshape(E, -1)
        Kp, K = P.shape[-2:]
        # D(Q) leaves degree 0 alone: the edge frame holds h_j^0 at (l, m) = (0, 0), zeros elsewhere
        if self.scalar_input:
            z, extra = self.conv1.forward_scalar(gather_points(h_src[..., 0], idx).reshape(E, C), rad)
        else:
            x = to_edge_frame(gather_points(h_src, idx).reshape(E, C, K), P.reshape(E, Kp, K))  # (E, K', C)
            z, extra = self.conv1.forward_blocks(self.conv1.split(x), rad)
        alpha, gates = torch.split(extra, [self.n_heads * self.alpha_channels, C * self.lmax], dim=1)
        attn = self._softmax(self._logits(alpha).reshape(B, T, k, self.n_heads), valid[..., None], dim=2)
        # heads own groups of C / n_heads hidden channels: their weights scale the gated features before SO2Linear_2
        weight = attn.reshape(E, self.n_heads).repeat_interleave(C // self.n_heads, dim=1)  # (E, C)
        v = self.conv2.forward_blocks(self._gate(z, gates.reshape(E, self.lmax, C), weight))[0]
        # per order block: rotate back and sum over neighbours in one product,
        # (B T, K, k rows) @ (B T, k rows, C) -> (B T, K, C), accumulated over the blocks
        out, row = None, 0
        for vb in v:
            rows = vb.shape[1]
            Pt = P[:, :, :, row: row + rows].permute(0, 1, 4, 2, 3).reshape(B * T, K, k * rows)
            vb = vb.view(B * T, k * rows, C)
            out = torch.bmm(Pt, vb) if out is None else torch.baddbmm(out, Pt, vb)
            row += rows
        return self.proj(out.view(B, T, K, C).transpose(-1, -2))
