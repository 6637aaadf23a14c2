"""Mixed precision (``torch.autocast``, as ``sdp train --mixed-precision bf16|fp16`` turns on): what runs in which
dtype.

Autocast casts the inputs of matrix products to the low-precision dtype and leaves most other operations alone. Two
kinds of code need more than that:

- geometry (rotations, SVD projections, nearest neighbours, edge frames, Wigner matrices) and the loss must stay in
  float32: neighbour ranks and rotation matrices in bf16 would be wrong, and ``det`` / SVD have no bf16 kernels. They
  run under :func:`full_precision`.
- the fast paths' custom autograd functions and ``out=`` products, which autocast does not reach (their backward runs
  outside autocast; an ``out=`` product refuses mixed dtypes). They compute in :func:`compute_dtype` explicitly, with
  autocast off inside.
"""

from __future__ import annotations

import torch

__all__ = ["compute_dtype", "full_precision"]


def compute_dtype(x: torch.Tensor) -> torch.dtype:
    """The dtype a matrix product of the floating-point tensor ``x`` runs in here: autocast's low-precision dtype
    while autocast is on for ``x``'s device, otherwise ``x``'s own."""
    kind = x.device.type
    if x.is_floating_point() and x.dtype != torch.float64 and torch.is_autocast_enabled(kind):
        return torch.get_autocast_dtype(kind)
    return x.dtype


def full_precision(device: torch.device | str) -> torch.autocast:
    """A context in which autocast is off on ``device`` (a no-op where it was off)."""
    kind = torch.device(device).type
    return torch.autocast(kind, enabled=False)
