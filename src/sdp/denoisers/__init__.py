"""Denoisers: the spherical temporal U-net (SDTU) of SDP, the plain 1-D conditional U-net of Diffusion Policy
(:mod:`.unet1d`) and the vector-neuron temporal U-net of the EquiBot-style baseline (:mod:`.vn_unet`)."""

from .sdtu import SDTU, SphericalConvBlock, SphericalResBlock

__all__ = ["SDTU", "SphericalConvBlock", "SphericalResBlock"]
