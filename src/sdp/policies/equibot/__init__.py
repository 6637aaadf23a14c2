"""EquiBot-style baseline: vector-neuron (degree 1) encoder and temporal U-net, SO(3) equivariant.

:class:`EquiBotPolicy` (``policy.py``) and :class:`EquiBotConfig` (``configuration.py``); its denoiser
:class:`~sdp.denoisers.vn_unet.VNUnet1D`.
"""

from sdp.denoisers.vn_unet import VNUnet1D

from .policy import EquiBotConfig, EquiBotPolicy

__all__ = ["EquiBotConfig", "EquiBotPolicy", "VNUnet1D"]
