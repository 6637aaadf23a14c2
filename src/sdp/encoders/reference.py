"""Reference implementations of the encoder's layers: test oracles, written as the definitions.

Each function takes a module and the inputs of its ``forward`` and computes what that ``forward`` must equal to float
precision, by the plainest route: the SO(2) convolution as one ``C_out x C_in`` matrix per pair of degrees and order,
the graph attention as loops over samples and targets with e3nn's Wigner-D per edge, the encoder with each level's
own farthest point sampling and a per-target kNN. The modules never call these; tests (tests/encoders,
tests/test_performance_equivalence.py) compare the fast paths with them, values and gradients.
"""

from __future__ import annotations

import torch
from torch import nn

from sdp.so3 import edge_rotation, embed_scalars, num_coeffs, wigner_D_reference

from ._attention import SO2GraphAttention
from ._block import EncoderBlock
from ._sampling import farthest_point_sampling_reference, gather_points, knn_reference
from ._so2_linear import SO2Linear
from ._spherical_encoder import _EPS, SphericalEncoder

__all__ = ["encoder_block", "graph_attention", "so2_linear", "spherical_encoder"]


def so2_linear(layer: SO2Linear, x: torch.Tensor, rad: torch.Tensor | None = None
               ) -> tuple[torch.Tensor, torch.Tensor]:
    """:class:`SO2Linear` on the standard layout: ``x (E, C_in, K)`` edge frame, ``rad (E, radial_size)`` ->
    ``y (E, C_out, K)`` (zero where ``|m| > mmax``) and ``extra (E, extra_m0)``; loops over orders and over input and
    output degrees."""
    E, L, ci, co = x.shape[0], layer.lmax, layer.in_channels, layer.out_channels
    if x.shape[1:] != (ci, num_coeffs(L)):
        raise ValueError(f"so2_linear expects (E, {ci}, {num_coeffs(L)}), got {tuple(x.shape)}")
    y = x.new_zeros(E, co, num_coeffs(L))
    w0 = layer.weight_m0.reshape(L + 1, ci, -1)  # (l_in, c_in, out)
    extra = x.new_zeros(E, layer.extra_m0)
    for li in range(L + 1):
        xi = x[:, :, li * li + li]  # (E, C_in), the m = 0 coefficient of degree li
        if rad is not None:
            xi = xi * rad[:, li * ci:(li + 1) * ci]
        for lo in range(L + 1):
            y[:, :, lo * lo + lo] += xi @ w0[li, :, lo * co:(lo + 1) * co]
        extra = extra + xi @ w0[li, :, (L + 1) * co:]
    rpos = (L + 1) * ci
    for m in range(1, layer.mmax + 1):
        n = L - m + 1
        w = layer.weight_m[m - 1].reshape(n, ci, 2, n, co)  # (l_in - m, c_in, [W_1, W_2], l_out - m, c_out)
        for li in range(m, L + 1):
            x_neg, x_pos = x[:, :, li * li + li - m], x[:, :, li * li + li + m]  # (E, C_in) each
            if rad is not None:
                r = rad[:, rpos + (li - m) * ci: rpos + (li - m + 1) * ci]
                x_neg, x_pos = x_neg * r, x_pos * r
            for lo in range(m, L + 1):
                w1, w2 = w[li - m, :, 0, lo - m], w[li - m, :, 1, lo - m]  # (C_in, C_out)
                y[:, :, lo * lo + lo - m] += x_neg @ w1 - x_pos @ w2
                y[:, :, lo * lo + lo + m] += x_neg @ w2 + x_pos @ w1
        rpos += n * ci
    if layer.bias is not None:
        y[:, :, 0] += layer.bias[:co]
        extra = extra + layer.bias[co:]
    return y, extra


def graph_attention(layer: SO2GraphAttention, h_src: torch.Tensor, s_tgt: torch.Tensor | None, r: torch.Tensor,
                    idx: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """:class:`SO2GraphAttention`: ``h_src (B, S, C, K)``, ``s_tgt (B, T, C)`` or None, ``r (B, T, k, 3)``,
    ``idx, valid (B, T, k)`` -> ``(B, T, C, K)``, target by target over its valid edges."""
    layer._check(h_src, s_tgt, r, idx, valid)
    B, T, k = idx.shape
    C, L, K = layer.channels, layer.lmax, num_coeffs(layer.lmax)
    deg = torch.tensor([l for l in range(L + 1) for _ in range(2 * l + 1)])
    n_alpha = layer.n_heads * layer.alpha_channels
    out = h_src.new_zeros(B, T, C, K)
    for b in range(B):
        for t in range(T):
            js = [j for j in range(k) if valid[b, t, j]]
            if not js:
                continue
            rv = r[b, t, js]  # (n, 3)
            tgt = None
            if layer.use_target and s_tgt is not None:
                tgt = layer.radial.lin_tgt(s_tgt[b, t])
            rad = layer.radial(layer.rbf(rv.norm(dim=-1)), layer.radial.lin_src(h_src[b, idx[b, t, js], :, 0]), tgt)
            if layer.scalar_input:  # weights for the degree-0 input only; the other inputs are zero
                rad = torch.cat([rad, rad.new_zeros(rad.shape[0], layer.conv1.radial_size - C)], dim=1)
            D = wigner_D_reference(edge_rotation(rv), L)  # (n, K, K)
            x = h_src[b, idx[b, t, js]] @ D.transpose(-1, -2)  # (n, C, K) in the edge frame
            z, extra = so2_linear(layer.conv1, x, rad)
            g = torch.sigmoid(extra[:, n_alpha:].reshape(-1, L, C))  # (n, L, C)
            gated = z.clone()
            gated[:, :, 0] = nn.functional.silu(z[:, :, 0])
            for c in range(1, K):
                gated[:, :, c] = z[:, :, c] * g[:, deg[c] - 1]
            attn = torch.softmax(layer._logits(extra[:, :n_alpha]), dim=0)  # (n, heads)
            gated = (gated.reshape(-1, layer.n_heads, C // layer.n_heads, K)
                     * attn[:, :, None, None]).reshape(-1, C, K)
            v, _ = so2_linear(layer.conv2, gated)  # (n, C, K)
            out[b, t] = (v @ D).sum(0)  # D^T per channel, summed over neighbours
    return layer.proj(out)


def encoder_block(block: EncoderBlock, x_src: torch.Tensor, x_tgt: torch.Tensor | None, r: torch.Tensor,
                  idx: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """:class:`EncoderBlock` with :func:`graph_attention`: ``x_src (B, S, C_in, K)``, ``x_tgt (B, T, C_in, K)`` or
    None, ``r (B, T, k, 3)``, ``idx, valid (B, T, k)`` -> ``(B, T, C_out, K)``."""
    block._check(x_src, x_tgt, r)
    h = block.norm1(x_src)
    s_tgt = None
    if x_tgt is not None:
        s_tgt = block.norm1(x_tgt)[..., 0]
    u = graph_attention(block.attn, h, s_tgt, r, idx, valid)
    if x_tgt is not None:
        u = u + x_tgt
    return block.skip(u) + block.ffn(block.norm2(u))


def spherical_encoder(encoder: SphericalEncoder, xyz: torch.Tensor, rgb: torch.Tensor,
                      query: torch.Tensor) -> torch.Tensor:
    """:class:`SphericalEncoder`: ``xyz (B, N, 3)``, ``rgb (B, N, in_channels)``, ``query (B, Q, 3)`` ->
    ``(B, Q, out_channels, K)``, each level sampled by its own plain farthest point sampling (later levels start from
    their first point, as the nested fast run does), a per-target kNN and :func:`encoder_block`."""
    encoder._check(xyz, rgb, query)
    B = xyz.shape[0]
    sizes = encoder.level_sizes(xyz.shape[1])
    x = embed_scalars(encoder.embed(rgb), encoder.lmax)  # (B, N, C_0, K)
    src = xyz
    for n, block in enumerate(encoder.blocks):
        T = sizes[n + 1]
        start = None if n == 0 else torch.zeros(B, dtype=torch.long)
        tgt_idx = farthest_point_sampling_reference(src, T, start)
        tgt = gather_points(src, tgt_idx)  # (B, T, 3)
        idx, valid = knn_reference(tgt, src, encoder.k, tgt_idx, _EPS)  # (B, T, k)
        r = gather_points(src, idx) - tgt[:, :, None]  # (B, T, k, 3) source minus target, metres
        x = encoder_block(block, x, gather_points(x, tgt_idx), r, idx, valid)
        src = tgt
    P = src.shape[1]
    r = src[:, None] - query[:, :, None]  # (B, Q, P, 3): every remaining point onto every query
    idx = torch.arange(P, device=xyz.device).expand(*r.shape[:3])
    valid = r.detach().pow(2).sum(-1) > _EPS * _EPS
    return encoder.out_norm(encoder_block(encoder.origin, x, None, r, idx, valid))
