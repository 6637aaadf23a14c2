"""Reference implementation of the SDTU: a test oracle, written as the definition.

:func:`sdtu` runs every layer's ``forward`` in the public layout ``(B, T, C, K)`` and projects the whole condition
(scene and timestep) in every residual block at every call: no coefficient-major layout, no cached projections. The
SDTU never calls it; tests (tests/denoisers, tests/test_performance_equivalence.py) compare :meth:`SDTU.forward` with
it, values and gradients.
"""

from __future__ import annotations

import torch

from .sdtu import SDTU

__all__ = ["sdtu"]


def sdtu(denoiser: SDTU, x: torch.Tensor, t: torch.Tensor, scene: torch.Tensor) -> torch.Tensor:
    """:class:`SDTU`: noisy features ``x (B, T, C_in, K)``, steps ``t (B,)``, scene condition ``(B, C_s, K)`` ->
    predicted features ``(B, T, C_out, K)``."""
    denoiser._check_input(x)
    denoiser._check_scene(scene)
    t_emb = denoiser.time_embedding(t)[..., 0]  # (B, C_t)
    blocks = iter(denoiser.res_blocks())

    def res(h: torch.Tensor) -> torch.Tensor:
        b = next(blocks)
        return b(h, b.project_scene(scene), t_emb)

    skips = []
    h = x
    for _, _, down in denoiser.down:
        h = res(res(h))
        skips.append(h)
        h = down(h)
    for _ in denoiser.mid:
        h = res(h)
    for _, _, up in denoiser.up:
        h = torch.cat([h, skips.pop()], dim=2)
        h = up(res(res(h)))
    return denoiser.final(h)
