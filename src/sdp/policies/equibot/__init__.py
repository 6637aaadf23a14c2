"""EquiBot-style baseline: vector-neuron (degree 1) encoder and temporal U-net, SO(3) equivariant.

:class:`EquiBotPolicy` and :class:`EquiBotConfig` (``policy.py``); the denoiser :class:`VNUnet1D` (``vn_unet.py``).
"""

from .policy import EquiBotConfig, EquiBotPolicy
from .vn_unet import VNUnet1D

__all__ = ["EquiBotConfig", "EquiBotPolicy", "VNUnet1D"]
