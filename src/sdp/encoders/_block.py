r"""One level of the spherical encoder: pre-norm SO(2) graph attention, then a pre-norm feed-forward with an S2
activation.

.. code-block:: text

    h   = norm_1(x_src)                                 (B, S, C_in, K)
    u   = x_tgt + attention(h -> targets)               (B, T, C_in, K)   (x_tgt = 0 for query targets)
    out = skip(u) + W_2 act(W_1 norm_2(u))              (B, T, C_out, K)  W_1: C_in -> ffn_ratio C_in, W_2: -> C_out

``skip`` is the identity when ``C_in == C_out`` and a per-degree linear map otherwise. ``act`` is any of
:func:`sdp.so3.make_activation`'s kinds (``"s2"`` grid activation, ``"separable"``, or the exactly equivariant
``"gate"``).
"""

from __future__ import annotations

import torch
from torch import nn

from sdp.so3 import SO3Linear, SO3RMSNorm, make_activation, num_coeffs

from ._attention import SO2GraphAttention

__all__ = ["FeedForward", "EncoderBlock"]


class FeedForward(nn.Module):
    """``W_2 act(W_1 x)`` with per-degree linear maps. Shapes: ``(..., C_in, K) -> (..., C_out, K)``.

    ``activation``: any kind of :func:`sdp.so3.make_activation` (``"s2"`` / ``"separable"`` grid activations, chunked
    with recomputation, or the exact ``"gate"``).
    """

    def __init__(self, in_channels: int, hidden_channels: int, out_channels: int, lmax: int, activation: str = "s2",
                 s2_res: tuple[int, int] = (10, 20), act: str = "silu"):
        super().__init__()
        self.lin1 = SO3Linear(in_channels, hidden_channels, lmax)
        self.act = make_activation(activation, hidden_channels, lmax, tuple(s2_res), act)
        self.lin2 = SO3Linear(hidden_channels, out_channels, lmax)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.lin2(self.act(self.lin1(x)))


class EncoderBlock(nn.Module):
    """Attention from sources onto targets plus feed-forward, with residuals; see the module docstring.

    Args:
        in_channels, out_channels: ``C_in``, ``C_out``.
        lmax, mmax: degrees kept, orders kept in the edge frame.
        n_heads, alpha_channels: attention heads and invariant logit features per head.
        n_rbf, radial_range, radial_hidden: radial basis size, its range ``(r_min, r_max)`` (metres), radial MLP width.
        ffn_ratio: hidden width of the feed-forward as a multiple of ``C_in``.
        activation, s2_res, act: feed-forward nonlinearity kind, S2 grid ``(res_beta, res_alpha)``, pointwise function.
        targets_have_features: false for query targets (origin convolution): no residual from the target, no target
            term in the radial MLP.
        scalar_input: the sources carry degree 0 only (first level); see :class:`SO2GraphAttention`.
    """

    def __init__(self, in_channels: int, out_channels: int, lmax: int, mmax: int | None = None, n_heads: int = 4,
                 alpha_channels: int = 8, n_rbf: int = 32, radial_range: tuple[float, float] = (0.005, 2.0),
                 radial_hidden: int = 32,
                 ffn_ratio: float = 2.0, activation: str = "s2", s2_res: tuple[int, int] = (10, 20), act: str = "silu",
                 targets_have_features: bool = True, scalar_input: bool = False):
        super().__init__()
        self.in_channels, self.out_channels, self.lmax = in_channels, out_channels, lmax
        self.targets_have_features = targets_have_features
        self.norm1 = SO3RMSNorm(in_channels, lmax)
        self.attn = SO2GraphAttention(in_channels, lmax, mmax, n_heads, alpha_channels, n_rbf, radial_range,
                                      radial_hidden, use_target=targets_have_features, scalar_input=scalar_input)
        self.norm2 = SO3RMSNorm(in_channels, lmax)
        hidden = max(1, int(round(ffn_ratio * in_channels)))
        self.ffn = FeedForward(in_channels, hidden, out_channels, lmax, activation, s2_res, act)
        self.skip = (nn.Identity() if in_channels == out_channels
                     else SO3Linear(in_channels, out_channels, lmax, bias=False))

    def _check(self, x_src: torch.Tensor, x_tgt: torch.Tensor | None, r: torch.Tensor) -> None:
        if self.targets_have_features != (x_tgt is not None):
            raise ValueError("x_tgt must be given exactly when the block was built with targets_have_features=True")
        K = num_coeffs(self.lmax)
        if x_tgt is not None and x_tgt.shape != (r.shape[0], r.shape[1], self.in_channels, K):
            raise ValueError(f"x_tgt must be (B, T, {self.in_channels}, {K}), got {tuple(x_tgt.shape)}")

    def forward(self, x_src: torch.Tensor, x_tgt: torch.Tensor | None, r: torch.Tensor, idx: torch.Tensor,
                valid: torch.Tensor) -> torch.Tensor:
        """``x_src (B, S, C_in, K)``, ``x_tgt (B, T, C_in, K)`` or None, edges ``r (B, T, k, 3)`` metres (source minus
        target), ``idx, valid (B, T, k)`` -> ``(B, T, C_out, K)``."""
        self._check(x_src, x_tgt, r)
        h = self.norm1(x_src)
        # the targets' normalised degree-0 features: targets are rows of the sources with their own features, so
        # normalising x_tgt equals gathering h at the targets
        s_tgt = self.norm1(x_tgt)[..., 0] if x_tgt is not None else None
        u = self.attn(h, s_tgt, r, idx, valid)
        if x_tgt is not None:
            u = u + x_tgt
        return self.skip(u) + self.ffn(self.norm2(u))
