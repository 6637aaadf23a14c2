"""Named settings of :class:`~sdp.encoders.SphericalEncoder` (constructor keyword arguments) and their point counts.

The one place of these numbers: SDP's presets of the same names (``SDPConfig.PRESETS`` in :mod:`sdp.policies.sdp`)
take their encoder settings and point counts from here, ``SDPConfig``'s encoder defaults are ``paper``, and every
diffusion policy's ``cpu-small`` preset takes its point count from here.
"""

from __future__ import annotations

from typing import Any

__all__ = ["ENCODER_PRESETS", "PRESET_N_POINTS", "encoder_preset"]

ENCODER_PRESETS: dict[str, dict[str, Any]] = {
    # the published network: 1024 -> 512 -> 256 -> 128 -> 64 -> query, widths 16..256, 128 out, lmax = mmax = 2
    "paper": dict(lmax=2, channels=(16, 32, 64, 128, 256), out_channels=128, k=16, n_heads=8, activation="s2",
                  s2_res=(10, 20), n_rbf=32),
    # lean: 256 -> 128 -> 64 -> 32 -> query, widths 8..64, 64 out (the cost of both: docs/encoder.md)
    "cpu-small": dict(lmax=2, channels=(8, 16, 32, 64), out_channels=64, k=16, n_heads=4, activation="s2",
                      s2_res=(10, 20), n_rbf=32),
}

PRESET_N_POINTS = {"paper": 1024, "cpu-small": 256}
"""Input points each preset is meant for (the encoder itself takes any ``N`` that leaves 2 points at the last level)."""


def encoder_preset(name: str) -> dict[str, Any]:
    """A copy of the keyword arguments of preset ``name``: ``SphericalEncoder(**encoder_preset("paper"))``."""
    if name not in ENCODER_PRESETS:
        raise ValueError(f"unknown encoder preset {name!r}; choose one of {sorted(ENCODER_PRESETS)}")
    return dict(ENCODER_PRESETS[name])
