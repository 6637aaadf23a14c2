"""Denoisers: the spherical temporal U-net (SDTU) of SDP and the plain 1-D conditional U-net of Diffusion Policy."""

from .sdtu import SDTU, SphericalConvBlock, SphericalResBlock

__all__ = ["SDTU", "SphericalConvBlock", "SphericalResBlock"]
