"""Base configuration dataclass shared by every policy: validated, presets by name, JSON round trip, string
overrides."""

from __future__ import annotations

import dataclasses
import json
import typing
from typing import Any, ClassVar

__all__ = ["PolicyConfig"]


def _parse_value(text: str, annotation: Any) -> Any:
    """Parse a ``--set key=value`` string according to a dataclass field's annotation."""
    ann = annotation
    origin = typing.get_origin(ann)
    if ann in (bool, "bool"):
        low = text.strip().lower()
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"expected a boolean, got {text!r}")
    if ann in (int, "int"):
        return int(text)
    if ann in (float, "float"):
        return float(text)
    if ann in (str, "str"):
        return text
    if origin is tuple or (isinstance(ann, str) and ann.startswith("tuple")):
        parts = [p for p in text.replace("(", "").replace(")", "").replace(" ", "").split(",") if p]
        return tuple(float(p) if "." in p or "e" in p.lower() else int(p) for p in parts)
    # unions such as "float | None" or "str | None"
    if isinstance(ann, str) and "None" in ann and text.strip().lower() in ("none", "null"):
        return None
    if isinstance(ann, str):
        for name, typ in (("int", int), ("float", float)):
            if ann.startswith(name):
                return typ(text)
        return text
    return json.loads(text)


@dataclasses.dataclass
class PolicyConfig:
    """Fields every policy has. Subclasses add their own fields and presets.

    Attributes:
        n_arms: number of arms ``A`` (1 or 2).
        n_obs_steps: observation history ``To``.
        horizon: predicted action steps ``H``.
        n_action_steps: actions executed per prediction (``<= horizon - n_obs_steps + 1``).
        n_points: points ``N`` per point cloud the model expects.
        binary_gripper: execute each predicted gripper command as fully open or fully closed (the nearer end of the
            training range: the sign of the normalised command) instead of the sampled value. Demonstrated commands
            are usually binary; a hesitant sample in between makes a weak grasp.
    """

    n_arms: int = 1
    n_obs_steps: int = 2
    horizon: int = 16
    n_action_steps: int = 8
    n_points: int = 1024
    binary_gripper: bool = False

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {}

    def __post_init__(self) -> None:
        if self.n_arms not in (1, 2):
            raise ValueError(f"n_arms must be 1 or 2, got {self.n_arms}")
        if self.n_obs_steps < 1:
            raise ValueError(f"n_obs_steps must be >= 1, got {self.n_obs_steps}")
        if self.horizon < 1 or self.n_action_steps < 1:
            raise ValueError(f"horizon and n_action_steps must be >= 1, got {self.horizon}, {self.n_action_steps}")
        if self.n_action_steps > self.horizon - self.n_obs_steps + 1:
            raise ValueError(
                f"n_action_steps={self.n_action_steps} exceeds horizon - n_obs_steps + 1 = "
                f"{self.horizon - self.n_obs_steps + 1}"
            )
        if self.n_points < 4:
            raise ValueError(f"n_points must be >= 4, got {self.n_points}")

    @classmethod
    def preset(cls, name: str, **overrides: Any):
        """The named preset with ``overrides`` applied; raises listing the known presets."""
        if name not in cls.PRESETS:
            raise ValueError(f"unknown preset {name!r} for {cls.__name__}; known: {sorted(cls.PRESETS)}")
        return cls(**{**cls.PRESETS[name], **overrides})

    def to_dict(self) -> dict[str, Any]:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]):
        """Inverse of :meth:`to_dict`; unknown keys raise (no silent typos)."""
        fields = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - set(fields))
        if unknown:
            raise ValueError(f"unknown {cls.__name__} keys: {unknown}")
        return cls(**{k: tuple(v) if isinstance(v, list) and "tuple" in str(fields[k].type) else v
                      for k, v in d.items()})

    def with_overrides(self, overrides: dict[str, Any]):
        """A copy with fields replaced; string values (from ``--set key=value``) are parsed by the field's type."""
        fields = {f.name: f for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - set(fields))
        if unknown:
            raise ValueError(f"unknown {type(self).__name__} keys: {unknown}; known: {sorted(fields)}")
        parsed = {k: (_parse_value(v, fields[k].type) if isinstance(v, str) else v) for k, v in overrides.items()}
        return dataclasses.replace(self, **parsed)
