"""Precision settings: TF32 for a block of code, ``with tf32(True): ...`` (NVIDIA GPUs of the Ampere generation and
later), and the mixed-precision names.

TF32 keeps float32 storage and rounds the inputs of matrix products and convolutions to a 10-bit mantissa; PyTorch
leaves it off for matrix products by default. It is a process-wide switch, so it is set for the run and restored after.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch

__all__ = ["tf32", "AUTOCAST_DTYPES"]

AUTOCAST_DTYPES = {"no": None, "bf16": torch.bfloat16, "fp16": torch.float16}
"""``mixed_precision`` settings (``sdp train``, ``sdp bench``) and the autocast dtype each one means."""


@contextlib.contextmanager
def tf32(enabled: bool) -> Iterator[None]:
    """Within the block, CUDA matrix products and cuDNN convolutions use TF32 if ``enabled`` (else as before)."""
    saved = (torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32)
    if enabled:
        torch.backends.cuda.matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True
    try:
        yield
    finally:
        torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = saved
