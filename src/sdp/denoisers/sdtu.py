"""SDTU: the spherical denoising temporal U-net of SDP (the paper's SDTU figure).

A 1-D U-net over the action horizon whose features are spherical: every layer is a per-degree temporal convolution
(:class:`~sdp.so3.SphericalConv1d`), an equivariant RMS norm and an S2 (or gated) activation; residual blocks are
conditioned by spherical FiLM on the scene feature and the diffusion-step embedding (degree 0). Down/up-sampling by
strided / transposed per-degree convolutions, with skip connections, as in Diffuser and Diffusion Policy.

Caching: the condition's projection is linear, so :meth:`SDTU.project_condition` computes the scene part of every SFiLM
once per action chunk and :meth:`SDTU.project_time` the timestep part of every SFiLM for any number of steps at once;
:meth:`SDTU.forward` then only adds the two at each denoising step.

Fast path: :meth:`SDTU.forward` runs every layer on the coefficient-major layout ``(K, B, T, C)`` (the layers'
``forward_cm`` methods, :mod:`sdp.so3._coeff_major`): one conversion at the input and one at the output, and in
between one matrix product per degree without transposes or concatenations. :func:`sdp.denoisers.reference.sdtu` is
the plain definition (every layer's ``forward`` in the public layout, the condition projected at every call), the test
oracle it equals to float precision (``tests/denoisers/test_sdtu.py``, ``tests/test_performance_equivalence.py``).
"""

from __future__ import annotations

import torch
from torch import nn

from sdp.so3 import (
    SO3Linear,
    SO3RMSNorm,
    SphericalConv1d,
    SphericalDownsample1d,
    SphericalFiLM,
    SphericalUpsample1d,
    TimestepEmbedding,
    from_coeff_major,
    make_activation,
    num_coeffs,
    recompute,
    to_coeff_major,
)

__all__ = ["SphericalConvBlock", "SphericalResBlock", "SDTU"]


class SphericalConvBlock(nn.Module):
    """Per-degree temporal conv -> equivariant RMS norm -> activation. ``(B, T, C_in, K) -> (B, T, C_out, K)``."""

    def __init__(self, in_channels: int, out_channels: int, lmax: int, kernel_size: int, activation: str,
                 s2_res: tuple[int, int]):
        super().__init__()
        self.conv = SphericalConv1d(in_channels, out_channels, lmax, kernel_size)
        self.norm = SO3RMSNorm(out_channels, lmax)
        self.act = make_activation(activation, out_channels, lmax, s2_res)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.norm(self.conv(x)))

    def forward_cm(self, z: torch.Tensor) -> torch.Tensor:
        """Coefficient-major ``(K, B, T, C_in) -> (K, B, T, C_out)``; equals :meth:`forward`."""
        return self.act.forward_cm(self.norm.forward_cm(self.conv.forward_cm(z)))


class SphericalResBlock(nn.Module):
    """Residual block: conv block, SFiLM by the condition, conv block, plus a per-degree linear skip.

    The SFiLM condition is ``[scene (C_s channels, all degrees), timestep embedding (C_t channels, degree 0)]``; its
    projection is split into :meth:`project_scene` (once per chunk) and the timestep part (per denoising step).
    ``time_gain``: the timestep part also gives every channel of every degree ``l >= 1`` an invariant gain
    (:func:`~sdp.so3.spherical_film`'s ``s_l``; zero at initialisation), so that the vector features can be scaled by
    the noise level, which the paper's SFiLM leaves to the scene's degree-``l`` part alone.
    Shapes: ``x (B, T, C_in, K)``, scene projection ``(B, 1, 2 C_out, K)``, ``t_emb (B, C_t)`` -> ``(B, T, C_out, K)``;
    :meth:`forward_cm` is the same on the coefficient-major layout.
    """

    def __init__(self, in_channels: int, out_channels: int, scene_channels: int, time_channels: int, lmax: int,
                 kernel_size: int, activation: str, s2_res: tuple[int, int], time_gain: bool = False):
        super().__init__()
        self.out_channels, self.lmax, self.time_gain = out_channels, lmax, time_gain
        self.block1 = SphericalConvBlock(in_channels, out_channels, lmax, kernel_size, activation, s2_res)
        self.film = SphericalFiLM(scene_channels, out_channels, lmax)
        n_gain = lmax * out_channels if time_gain else 0
        self.time_proj = nn.Linear(time_channels, 2 * out_channels + n_gain, bias=False)
        if time_gain:
            with torch.no_grad():
                self.time_proj.weight[2 * out_channels:].zero_()
        self.block2 = SphericalConvBlock(out_channels, out_channels, lmax, kernel_size, activation, s2_res)
        self.skip = (SO3Linear(in_channels, out_channels, lmax, bias=False) if in_channels != out_channels
                     else nn.Identity())

    def project_scene(self, scene: torch.Tensor) -> torch.Tensor:
        """``scene (B, C_s, K) -> (B, 1, 2 C_out, K)`` (with the degree-0 bias)."""
        return self.film.project(scene)[:, None]

    def _split_time(self, tp: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Timestep projection ``(..., 2C [+ L C])`` -> degree-0 shift ``(..., 2C)`` and gains ``(..., L, C)`` or
        None."""
        c = 2 * self.out_channels
        if not self.time_gain:
            return tp, None
        return tp[..., :c], tp[..., c:].unflatten(-1, (self.lmax, self.out_channels))

    def forward(self, x: torch.Tensor, scene_proj: torch.Tensor, t_emb: torch.Tensor) -> torch.Tensor:
        tp, gain = self._split_time(self.time_proj(t_emb)[:, None, :])  # (B, 1, 2 C_out): degree 0 only
        cond = torch.cat([scene_proj[..., :1] + tp[..., None], scene_proj[..., 1:]], dim=-1)
        h = self.film.modulate(self.block1(x), cond, None if gain is None else gain.transpose(-1, -2))
        return self.block2(h) + self.skip(x)

    def project_scene_cm(self, scene: torch.Tensor) -> torch.Tensor:
        """Coefficient-major ``scene (K, B, C_s) -> (K, B, 1, 2 C_out)`` (with the degree-0 bias)."""
        return self.film.project_cm(scene)[:, :, None]

    def project_time(self, t_emb: torch.Tensor) -> torch.Tensor:
        """Timestep part of the SFiLM condition: ``t_emb (..., C_t) -> (..., 1, 2 C_out [+ L C_out])`` (degree 0
        shift, then the gains of ``time_gain``)."""
        return self.time_proj(t_emb)[..., None, :]

    def forward_cm(self, z: torch.Tensor, scene_proj: torch.Tensor, time_proj: torch.Tensor) -> torch.Tensor:
        """``z (K, B, T, C_in)``, ``scene_proj (K, B, 1, 2 C_out)``, ``time_proj (B, 1, 2 C_out [+ L C_out])`` ->
        ``(K, B, T, C_out)``."""
        shift, gain = self._split_time(time_proj)
        gain = None if gain is None else gain.movedim(-2, 0)  # (L, B, 1, C_out)
        h = self.film.modulate_cm(self.block1.forward_cm(z), scene_proj, shift, gain)
        skip = z if isinstance(self.skip, nn.Identity) else self.skip.forward_cm(z)
        return self.block2.forward_cm(h) + skip


class SDTU(nn.Module):
    """Spherical denoising temporal U-net.

    Args:
        in_channels: channels of the noisy trajectory features (``5 A`` for ``A`` arms in ``rho_1^4 + rho_0``).
        out_channels: channels of the predicted noise features.
        scene_channels: channels ``C_s`` of the scene condition ``(B, C_s, K)``.
        lmax: maximum degree.
        dims: channel widths per U-net level (published: 200, 400, 800).
        kernel_size: temporal kernel of the convolutions (5).
        time_channels: size of the diffusion-step embedding.
        activation: ``"s2"`` (full S2 grid activation, every degree reaches degree 0), ``"gate"`` (exact) or
            ``"separable"`` (EquiformerV2's; no geometry reaches degree 0, kept for ablation).
        s2_res: S2 grid ``(res_beta, res_alpha)`` for the grid activations.
        time_gain: timestep-dependent invariant gains on the degrees ``l >= 1`` in every SFiLM
            (:class:`SphericalResBlock`).

    Shapes: ``x (B, T, C_in, K)``, ``t (B,)``, scene ``(B, C_s, K)`` -> ``(B, T, C_out, K)``; ``T`` divisible by
    ``2**(len(dims)-1)``.

    ``checkpoint_blocks`` (attribute, default off): while gradients are recorded, each residual block keeps only its
    inputs and runs again in the backward pass (``torch.utils.checkpoint``): the same values and gradients for about
    a third more compute, and the activations of one block at a time instead of all of them.
    """

    checkpoint_blocks: bool = False

    def __init__(self, in_channels: int, out_channels: int, scene_channels: int, lmax: int = 2,
                 dims: tuple[int, ...] = (200, 400, 800), kernel_size: int = 5, time_channels: int = 64,
                 activation: str = "s2", s2_res: tuple[int, int] = (16, 32), time_gain: bool = False):
        super().__init__()
        self.lmax, self.dims = lmax, tuple(dims)
        self.in_channels, self.out_channels, self.scene_channels = in_channels, out_channels, scene_channels
        self.time_embedding = TimestepEmbedding(time_channels, lmax)

        def res(cin: int, cout: int) -> SphericalResBlock:
            return SphericalResBlock(cin, cout, scene_channels, time_channels, lmax, kernel_size, activation, s2_res,
                                     time_gain)

        widths = [in_channels, *dims]
        n = len(dims)
        self.down = nn.ModuleList()
        for i, (cin, cout) in enumerate(zip(widths[:-1], widths[1:])):
            last = i == n - 1
            self.down.append(nn.ModuleList([res(cin, cout), res(cout, cout),
                                             nn.Identity() if last else SphericalDownsample1d(cout, lmax)]))
        self.mid = nn.ModuleList([res(dims[-1], dims[-1]), res(dims[-1], dims[-1])])
        self.up = nn.ModuleList()
        for cin, cout in reversed(list(zip(widths[1:-1], widths[2:]))):
            self.up.append(nn.ModuleList([res(2 * cout, cin), res(cin, cin), SphericalUpsample1d(cin, lmax)]))
        self.final = nn.Sequential(
            SphericalConvBlock(dims[0], dims[0], lmax, kernel_size, activation, s2_res),
            SphericalConv1d(dims[0], out_channels, lmax, kernel_size=1),
        )

    def _run_block(self, block: SphericalResBlock, *args: torch.Tensor) -> torch.Tensor:
        """``block.forward_cm(*args)``, recomputed in the backward pass when :attr:`checkpoint_blocks` is on."""
        return recompute(self.checkpoint_blocks, block.forward_cm, *args)

    def res_blocks(self) -> list[SphericalResBlock]:
        """Every residual block, in the order :meth:`forward` uses them."""
        blocks = [b for level in self.down for b in level[:2]] + list(self.mid)
        return blocks + [b for level in self.up for b in level[:2]]

    def _check_scene(self, scene: torch.Tensor) -> None:
        k = num_coeffs(self.lmax)
        if scene.dim() != 3 or scene.shape[1:] != (self.scene_channels, k):
            raise ValueError(f"SDTU scene condition must be (B, {self.scene_channels}, {k}), got {tuple(scene.shape)}")

    def _check_input(self, x: torch.Tensor) -> None:
        k = num_coeffs(self.lmax)
        if x.dim() != 4 or x.shape[2:] != (self.in_channels, k):
            raise ValueError(f"SDTU input must be (B, T, {self.in_channels}, {k}), got {tuple(x.shape)}")
        factor = 2 ** (len(self.dims) - 1)
        if x.shape[1] % factor:
            raise ValueError(f"SDTU time axis must be divisible by {factor}, got T={x.shape[1]}")

    def project_condition(self, scene: torch.Tensor) -> list[torch.Tensor]:
        """The scene part of every SFiLM projection, computed once per action chunk: ``scene (B, C_s, K)`` -> one
        coefficient-major ``(K, B, 1, 2 C)`` tensor per residual block (the form :meth:`forward` takes)."""
        self._check_scene(scene)
        scene_cm = to_coeff_major(scene)  # (K, B, C_s)
        return [b.project_scene_cm(scene_cm) for b in self.res_blocks()]

    def project_time(self, t: torch.Tensor) -> list[torch.Tensor]:
        """The timestep part of every SFiLM projection: ``t (N,)`` -> one ``(N, 1, 2 C)`` tensor per residual block.

        ``N`` may cover several denoising steps at once (``N = steps * B``); split the results along the first axis.
        """
        t_emb = self.time_embedding.embed(t)  # (N, C_t): the embedding lives on degree 0
        return [b.project_time(t_emb) for b in self.res_blocks()]

    def forward(self, x: torch.Tensor, t: torch.Tensor, scene: torch.Tensor | None = None,
                projected: list[torch.Tensor] | None = None,
                time_projected: list[torch.Tensor] | None = None) -> torch.Tensor:
        """Predict the noise features ``(B, T, C_out, K)`` (fast path, see the module docstring).

        Give either the ``scene`` condition or its cached ``projected`` form (:meth:`project_condition`);
        ``time_projected`` (:meth:`project_time` of ``t``) may be given to skip the timestep embedding.
        """
        self._check_input(x)
        if projected is None:
            if scene is None:
                raise ValueError("SDTU.forward needs the scene condition or its projection")
            projected = self.project_condition(scene)
        if time_projected is None:
            time_projected = self.project_time(t)
        proj, tproj = iter(projected), iter(time_projected)
        run = self._run_block
        skips = []
        h = to_coeff_major(x)  # (K, B, T, C_in)
        for block1, block2, down in self.down:
            h = run(block1, h, next(proj), next(tproj))
            h = run(block2, h, next(proj), next(tproj))
            skips.append(h)
            h = h if isinstance(down, nn.Identity) else down.forward_cm(h)
        for block in self.mid:
            h = run(block, h, next(proj), next(tproj))
        for block1, block2, up in self.up:
            h = torch.cat([h, skips.pop()], dim=-1)
            h = run(block1, h, next(proj), next(tproj))
            h = run(block2, h, next(proj), next(tproj))
            h = up.forward_cm(h)
        block, conv = self.final
        return from_coeff_major(conv.forward_cm(block.forward_cm(h)))
