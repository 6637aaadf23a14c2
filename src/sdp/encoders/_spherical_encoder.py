r"""The spherical point-cloud encoder of SDP: an EquiformerV2-style hierarchy ending in an origin convolution.

.. code-block:: text

    rgb (B, N, 3) --linear--> degree-0 features, C_0 channels, on all N points
    level n = 1..G:  FPS keeps N / 2^n points; each attends to its k nearest points of level n-1;  C_{n-1} -> C_n
    origin level:    every query (gripper position) attends to all N / 2^G remaining points;        C_G -> out
    output norm  ->  (B, Q, out_channels, (L+1)**2)

``channels = (C_0, ..., C_G)``: ``G = len(channels) - 1`` graph levels. The published network is
``channels = (16, 32, 64, 128, 256)``, ``out_channels = 128``, ``L = 2``, 1024 points
(1024 -> 512 -> 256 -> 128 -> 64 -> 1).

Equivariance: only relative vectors (source minus target) enter, through exactly equivariant edge-frame maps; FPS and
kNN are geometric. Rotating ``xyz`` and ``query`` by ``R`` rotates the output by ``wigner_D(R)`` (exactly with
``activation="gate"``, up to the S2 grid error otherwise); translating both leaves it unchanged; the point order does
not matter (up to exact distance ties).
"""

from __future__ import annotations

import torch
from torch import nn

from sdp.so3 import SO3RMSNorm, embed_scalars, num_coeffs, recompute

from ._block import EncoderBlock
from ._sampling import farthest_point_sampling, gather_points, knn

__all__ = ["SphericalEncoder"]

_EPS = 1e-9  # metres: edges shorter than this (duplicate points, a point at a query) are ignored


class SphericalEncoder(nn.Module):
    """SE(3)-equivariant point-cloud encoder: ``enc(xyz, rgb, query) -> (B, Q, out_channels, (lmax+1)**2)``.

    Args:
        lmax: maximum degree ``L`` of the spherical features.
        channels: widths ``(C_0, ..., C_G)``: the input embedding, then one per graph level (each level halves the
            points).
        out_channels: width of the output on every query node.
        k: neighbours per point in the graph levels.
        n_heads: attention heads (must divide every width in ``channels``).
        activation: feed-forward nonlinearity: ``"s2"`` (S2 grid, approximately equivariant), ``"separable"``, or
            ``"gate"`` (exactly equivariant).
        s2_res: S2 grid ``(res_beta, res_alpha)`` of the ``"s2"``/``"separable"`` activations; larger is more accurate.
        mmax: maximum order in the edge frame (default ``lmax``).
        in_channels: per-point invariant inputs (3 for rgb).
        ffn_ratio: feed-forward hidden width as a multiple of the level's input width.
        n_rbf: Gaussian radial basis functions of edge length (log-spaced).
        radial_range: ``(r_min, r_max)`` metres covered by the radial basis: from below the closest neighbour spacing
            to the scene's extent around the query (edges outside all look alike).
        act: pointwise function of the activations (``silu``, ``gelu``, ...).

    Inputs of :meth:`forward`: ``xyz (B, N, 3)`` metres, translation-canonicalised (points minus a reference point);
    ``rgb (B, N, in_channels)`` invariant per-point features (colour in [0, 1]); ``query (B, Q, 3)`` the positions the
    output lives at (gripper positions, same frame). ``N`` must leave at least 2 points at every level.

    ``checkpoint_blocks`` (attribute, default off): while gradients are recorded, each level's block keeps only its
    inputs and runs again in the backward pass (``torch.utils.checkpoint``): the same values and gradients, the
    activations of one level at a time.
    """

    checkpoint_blocks: bool = False

    def __init__(self, lmax: int = 2, channels: tuple[int, ...] = (16, 32, 64, 128, 256), out_channels: int = 128,
                 k: int = 16, n_heads: int = 4, activation: str = "s2", s2_res: tuple[int, int] = (10, 20),
                 mmax: int | None = None, in_channels: int = 3, ffn_ratio: float = 2.0, n_rbf: int = 32,
                 radial_range: tuple[float, float] = (0.005, 2.0), act: str = "silu"):
        super().__init__()
        channels = tuple(int(c) for c in channels)
        if not channels or min(channels) < 1 or out_channels < 1 or k < 1:
            raise ValueError("need non-empty positive channels, out_channels and k; "
                             f"got {channels}, {out_channels}, {k}")
        bad = [c for c in channels if c % n_heads]
        if bad:
            raise ValueError(f"n_heads={n_heads} must divide every width in channels={channels}")
        self.lmax, self.mmax = lmax, lmax if mmax is None else mmax
        self.channels, self.out_channels, self.k, self.in_channels = channels, out_channels, k, in_channels
        self.embed = nn.Linear(in_channels, channels[0])

        def block(c_in: int, c_out: int, has_target: bool, first: bool) -> EncoderBlock:
            # the first block reads degree-0 features only: in the edge frame they sit at (l, m) = (0, 0) alone, so the
            # general path would rotate and multiply exact zeros; its scalar-input path computes the same function
            return EncoderBlock(c_in, c_out, lmax, self.mmax, n_heads, alpha_channels=max(4, c_in // n_heads),
                                n_rbf=n_rbf, radial_range=tuple(radial_range), radial_hidden=max(8, c_in // 2),
                                ffn_ratio=ffn_ratio, activation=activation, s2_res=s2_res, act=act,
                                targets_have_features=has_target, scalar_input=first)

        self.blocks = nn.ModuleList(block(a, b, True, n == 0)
                                    for n, (a, b) in enumerate(zip(channels[:-1], channels[1:])))
        self.origin = block(channels[-1], out_channels, False, len(channels) == 1)
        self.out_norm = SO3RMSNorm(out_channels, lmax)

    @property
    def n_levels(self) -> int:
        """Graph levels ``G`` (the origin convolution comes on top)."""
        return len(self.blocks)

    def level_sizes(self, n_points: int) -> list[int]:
        """Points at every level, ``[N, N // 2, ..., N // 2^G]``; the origin convolution pools the last onto the
        queries."""
        sizes = [n_points]
        for _ in range(self.n_levels):
            sizes.append(sizes[-1] // 2)
        if min(sizes) < 2:
            raise ValueError(f"{n_points} points are too few for {self.n_levels} halving levels "
                             f"(need >= {2 ** (self.n_levels + 1)})")
        return sizes

    def _check(self, xyz: torch.Tensor, rgb: torch.Tensor, query: torch.Tensor) -> None:
        if xyz.dim() != 3 or xyz.shape[-1] != 3:
            raise ValueError(f"xyz must be (B, N, 3), got {tuple(xyz.shape)}")
        if rgb.shape != (*xyz.shape[:2], self.in_channels):
            raise ValueError(f"rgb must be (B, N, {self.in_channels}) = {(*xyz.shape[:2], self.in_channels)}, "
                             f"got {tuple(rgb.shape)}")
        if query.dim() != 3 or query.shape[0] != xyz.shape[0] or query.shape[-1] != 3:
            raise ValueError(f"query must be (B, Q, 3) with B = {xyz.shape[0]}, got {tuple(query.shape)}")

    def forward(self, xyz: torch.Tensor, rgb: torch.Tensor, query: torch.Tensor) -> torch.Tensor:
        """``xyz (B, N, 3)``, ``rgb (B, N, in_channels)``, ``query (B, Q, 3)`` ->
        ``(B, Q, out_channels, (lmax+1)**2)``. One farthest point sampling for all levels (every level's sample is a
        prefix of the first's); :func:`sdp.encoders.reference.spherical_encoder` is the plain definition."""
        self._check(xyz, rgb, query)
        B = xyz.shape[0]
        sizes = self.level_sizes(xyz.shape[1])
        x = embed_scalars(self.embed(rgb), self.lmax)  # (B, N, C_0, K)
        src = xyz
        if self.n_levels:
            order = farthest_point_sampling(xyz, sizes[1])  # (B, N/2): every level's sample is a prefix
        for n, block in enumerate(self.blocks):
            T = sizes[n + 1]
            tgt_idx = order[:, :T] if n == 0 else torch.arange(T, device=xyz.device).expand(B, T)
            tgt = gather_points(src, tgt_idx)  # (B, T, 3)
            idx, valid = knn(tgt, src, self.k, tgt_idx, _EPS)  # (B, T, k)
            r = gather_points(src, idx) - tgt[:, :, None]  # (B, T, k, 3) source minus target, metres
            x_tgt = x[:, :T] if n > 0 else gather_points(x, tgt_idx)  # later levels: a prefix
            x = recompute(self.checkpoint_blocks, block, x, x_tgt, r, idx, valid)  # kept or recomputed (sdp.so3)
            src = tgt
        P = src.shape[1]
        r = src[:, None] - query[:, :, None]  # (B, Q, P, 3): every remaining point onto every query
        idx = torch.arange(P, device=xyz.device).expand(*r.shape[:3])
        valid = r.detach().pow(2).sum(-1) > _EPS * _EPS
        y = self.origin(x, None, r, idx, valid)  # (B, Q, out, K)
        return self.out_norm(y)

    def extra_repr(self) -> str:
        return (f"lmax={self.lmax}, mmax={self.mmax}, channels={self.channels}, out_channels={self.out_channels}, "
                f"k={self.k}, K={num_coeffs(self.lmax)}")
