"""MJCF helpers for the task objects, and the planar yaw of an object resting on the table."""

from __future__ import annotations

__all__ = ["box_body", "rgba_str"]


def rgba_str(rgba) -> str:
    return " ".join(f"{v:.3f}" for v in rgba)


def box_body(name: str, half, mass: float, rgba, friction=(1.0, 0.005, 0.0001), condim: int = 4) -> str:
    """A free box body ``name`` (joint ``name_free``, geom ``name``) with half sizes ``half`` (metres) and ``mass``
    (kg).

    Its pose is set at reset, so the XML position is only a placeholder away from everything else.
    """
    h = " ".join(f"{v:.4f}" for v in half)
    f = " ".join(f"{v:g}" for v in friction)
    return (f'<body name="{name}" pos="0 0 -0.5"><freejoint name="{name}_free"/>'
            f'<geom name="{name}" type="box" size="{h}" mass="{mass}" rgba="{rgba_str(rgba)}" friction="{f}" '
            f'condim="{condim}"/>'
            f'</body>')
