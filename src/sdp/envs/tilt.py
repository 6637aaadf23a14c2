"""Table tilts and the table frame.

A tilt level ``T`` (degrees) draws the table rotation ``R = Rz(d) Rx(t) Rz(d)^T`` with ``t ~ U[-T, T]`` and
``d ~ U[-180, 180]`` degrees: a tilt by ``t`` about the horizontal axis ``Rz(d) e_x`` (docs/design.md section 8). The
table frame has its origin at the centre of the table top and its ``z`` axis along the surface normal ``R e_z``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sdp.geometry.rotations import rot_x, rot_z

__all__ = ["TableTilt", "sample_tilt", "tilt_matrix"]


def tilt_matrix(t_rad: float, d_rad: float) -> np.ndarray:
    """``Rz(d) Rx(t) Rz(d)^T`` (3, 3): a rotation by ``t`` about the horizontal axis at azimuth ``d``."""
    Rz = rot_z(d_rad)
    return Rz @ rot_x(t_rad) @ Rz.T


@dataclass(frozen=True)
class TableTilt:
    """One drawn table pose: tilt ``t`` and axis azimuth ``d`` (radians), the rotation ``R`` (3, 3) and ``origin``
    (3,) (metres)."""

    t: float
    d: float
    R: np.ndarray
    origin: np.ndarray

    @property
    def normal(self) -> np.ndarray:
        """Unit surface normal (3,) in the world frame."""
        return self.R[:, 2].copy()

    def to_world(self, p_table) -> np.ndarray:
        """Table-frame points ``(..., 3)`` -> world frame."""
        return np.asarray(p_table, dtype=np.float64) @ self.R.T + self.origin

    def to_table(self, p_world) -> np.ndarray:
        """World-frame points ``(..., 3)`` -> table frame."""
        return (np.asarray(p_world, dtype=np.float64) - self.origin) @ self.R

    def rot_to_world(self, R_table) -> np.ndarray:
        """A rotation ``(..., 3, 3)`` given in the table frame -> world frame."""
        return self.R @ np.asarray(R_table, dtype=np.float64)

    def as_pose(self) -> np.ndarray:
        """Homogeneous ``(4, 4)`` pose of the table frame in the world."""
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.R, self.origin
        return T


def sample_tilt(rng: np.random.Generator, tilt_deg: float, origin=(0.0, 0.0, 0.0)) -> TableTilt:
    """Draw a table pose for tilt level ``tilt_deg`` (the bound ``T``, degrees; 0 gives the flat table).

    Draws ``t`` then ``d`` from ``rng`` (always two draws, so the rest of an episode's random stream does not depend on
    ``T``).
    """
    if tilt_deg < 0 or tilt_deg > 90:
        raise ValueError(f"tilt level must be in [0, 90] degrees, got {tilt_deg}")
    u_t, u_d = rng.uniform(-1.0, 1.0, size=2)
    t = np.deg2rad(tilt_deg) * u_t
    d = np.pi * u_d
    return TableTilt(float(t), float(d), tilt_matrix(t, d), np.asarray(origin, dtype=np.float64))
