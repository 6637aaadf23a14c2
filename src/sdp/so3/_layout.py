"""Layout of spherical Fourier feature tensors.

A spherical feature tensor has shape ``(..., C, (L+1)**2)``: ``C`` channels, each holding the real spherical-harmonic
coefficients of degrees ``0..L``. The coefficients of degree ``l`` sit at ``l*l:(l+1)*(l+1)``, ordered by order
``m = -l..l`` in e3nn's real basis. In that basis the degree-1 block is ordered ``(x, y, z)`` and its Wigner-D matrix
equals the rotation matrix itself, so a 3-vector goes straight into slots ``1:4``.

Glossary of axis letters used in docstrings across the package:

- ``B`` batch, ``To`` observation history, ``H`` prediction horizon, ``T`` time axis inside a network,
- ``A`` arms, ``N`` points, ``C`` channels, ``K = (L+1)**2`` spherical coefficients, ``L`` maximum degree.
"""

from __future__ import annotations

import torch

from ._cache import constant_cache

__all__ = [
    "num_coeffs",
    "lmax_from_coeffs",
    "degree_slice",
    "degree_of_coeff",
    "order_of_coeff",
    "embed_scalars",
    "embed_vectors",
    "degree_block",
    "block_norms",
    "add_to_degree0",
]


def num_coeffs(lmax: int) -> int:
    """Number of coefficients ``(lmax + 1)**2`` of a signal truncated at degree ``lmax``."""
    if lmax < 0:
        raise ValueError(f"lmax must be >= 0, got {lmax}")
    return (lmax + 1) ** 2


def lmax_from_coeffs(k: int) -> int:
    """Inverse of :func:`num_coeffs`; raises when ``k`` is not a perfect square."""
    lmax = int(round(int(k) ** 0.5)) - 1  # int(): while tracing a size can be a 0-d tensor
    if lmax < 0 or (lmax + 1) ** 2 != k:
        raise ValueError(f"a spherical feature axis must have (L+1)**2 entries, got {k}")
    return lmax


def degree_slice(l: int) -> slice:
    """Slice of the degree-``l`` block inside the coefficient axis."""
    return slice(l * l, (l + 1) * (l + 1))


@constant_cache
def _degree_list(lmax: int) -> tuple[int, ...]:
    return tuple(l for l in range(lmax + 1) for _ in range(2 * l + 1))


def degree_of_coeff(lmax: int, device: torch.device | None = None) -> torch.Tensor:
    """``(K,)`` long tensor: the degree ``l`` of every coefficient."""
    return torch.tensor(_degree_list(lmax), dtype=torch.long, device=device)


def order_of_coeff(lmax: int, device: torch.device | None = None) -> torch.Tensor:
    """``(K,)`` long tensor: the order ``m`` (``-l..l``) of every coefficient."""
    return torch.tensor([m for l in range(lmax + 1) for m in range(-l, l + 1)], dtype=torch.long, device=device)


def embed_scalars(s: torch.Tensor, lmax: int) -> torch.Tensor:
    """Scalars ``(..., C)`` -> spherical features ``(..., C, K)`` with only degree 0 set."""
    out = s.new_zeros(*s.shape, num_coeffs(lmax))
    out[..., 0] = s
    return out


def embed_vectors(v: torch.Tensor, lmax: int) -> torch.Tensor:
    """3-vectors ``(..., C, 3)`` (x, y, z) -> spherical features ``(..., C, K)`` with only degree 1 set.

    Rotating ``v`` by ``R`` rotates the output by the Wigner-D matrix of ``R`` (``D^1(R) == R`` in our basis).
    """
    if v.shape[-1] != 3:
        raise ValueError(f"embed_vectors expects a last axis of 3 (x, y, z), got shape {tuple(v.shape)}")
    if lmax < 1:
        raise ValueError("embed_vectors needs lmax >= 1")
    out = v.new_zeros(*v.shape[:-1], num_coeffs(lmax))
    out[..., 1:4] = v
    return out


def degree_block(x: torch.Tensor, l: int) -> torch.Tensor:
    """The degree-``l`` block ``(..., C, 2l+1)`` of spherical features ``x`` (a view)."""
    return x[..., degree_slice(l)]


def block_norms(x: torch.Tensor, eps: float = 0.0) -> torch.Tensor:
    """Rotation-invariant norms of every degree block: ``(..., C, K)`` -> ``(..., C, L+1)``.

    With ``eps > 0`` returns ``sqrt(|x_l|^2 + eps^2)``, which is smooth at zero.
    """
    lmax = lmax_from_coeffs(x.shape[-1])
    sq = torch.stack([x[..., degree_slice(l)].pow(2).sum(-1) for l in range(lmax + 1)], dim=-1)
    return (sq + eps * eps).sqrt()


def add_to_degree0(x: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``x (..., C, K)`` plus ``bias (C,)`` on degree 0 only, as one broadcast add (no copy of ``x`` by
    concatenation)."""
    return x + torch.nn.functional.pad(bias[:, None], (0, x.shape[-1] - 1))
