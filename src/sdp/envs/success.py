"""The success rule of every task: the task's check held for K control steps, with its objects not in free flight.

A task's *check* (``task.success(sim)``) is a test of one state: the block is 10 cm up, the nut is on the peg. One
state is easy to fake: a policy that knocks a block upwards passes it for a step while the block flies. The rule
every environment applies on top of the check (:class:`HoldCounter`, one per environment)::

    supported_t = the task's objects each touch something (a gripper, the table, another object): not in free flight
    counted_t   = check_t and supported_t
    success_t   = counted_t at K consecutive control steps up to t (K = hold_steps, default 10: half a second at 20 Hz)

``hold_steps=1, supported=False`` is the instantaneous test every result before this rule used ("hold-1"); every
episode record carries both (``success``: the rule in force, ``success_hold1``: the check at any step), so old and new
numbers can be put side by side. The episode ends when the rule's success is reached (or at the step limit).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .scene import CONTROL_HZ

__all__ = ["SuccessRule", "HoldCounter", "HOLD_SECONDS", "DEFAULT_RULE", "HOLD1_RULE", "touching",
           "touches_other"]

HOLD_SECONDS = 0.5  # simulated seconds the check must hold (the default rule)


@dataclass(frozen=True)
class SuccessRule:
    """When an episode counts as a success.

    Attributes:
        hold_steps: consecutive control steps the check must pass (``>= 1``).
        supported: also require the task's objects to touch something (not in free flight).
    """

    hold_steps: int = int(round(HOLD_SECONDS * CONTROL_HZ))
    supported: bool = True

    def __post_init__(self):
        if isinstance(self.hold_steps, bool) or int(self.hold_steps) != self.hold_steps or self.hold_steps < 1:
            raise ValueError(f"hold_steps must be an integer >= 1, got {self.hold_steps!r}")

    @classmethod
    def from_seconds(cls, hold_s: float, supported: bool = True) -> SuccessRule:
        """The rule holding for ``hold_s`` simulated seconds (at least one control step)."""
        if not float(hold_s) >= 0.0:
            raise ValueError(f"hold_s must be >= 0 seconds, got {hold_s!r}")
        return cls(max(1, int(round(float(hold_s) * CONTROL_HZ))), bool(supported))

    @property
    def name(self) -> str:
        """``"hold-10+supported"`` (the default), ``"hold-1"`` (the instantaneous test), ..."""
        return f"hold-{self.hold_steps}" + ("+supported" if self.supported else "")

    def describe(self) -> str:
        """One line for tables: ``"success held 10 control steps (...), objects not in free flight"``."""
        text = (f"success held {self.hold_steps} control step{'s' * (self.hold_steps > 1)} "
                f"({self.hold_steps / CONTROL_HZ:g} s)")
        return text + (", objects not in free flight" if self.supported else "")

    def to_dict(self) -> dict:
        return {**asdict(self), "name": self.name, "hold_s": self.hold_steps / CONTROL_HZ}


DEFAULT_RULE = SuccessRule()
HOLD1_RULE = SuccessRule(hold_steps=1, supported=False)


class HoldCounter:
    """The rule applied step by step in one episode: :meth:`update` once per control step.

    Attributes (after each update): ``success`` (the rule's success reached, sticky), ``success_step`` (the step it was
    reached), ``check_ever`` and ``first_check_step`` (the task's check alone, hold-1), ``phases`` (names of the
    task's phase flags seen true at any step, in first-seen order).
    """

    def __init__(self, rule: SuccessRule = DEFAULT_RULE):
        self.rule = rule
        self.reset()

    def reset(self) -> None:
        self.run = 0
        self.success = False
        self.success_step: int | None = None
        self.check_ever = False
        self.first_check_step: int | None = None
        self.phases: list[str] = []

    def update(self, step: int, check: bool, supported: bool, phases: dict | None = None) -> bool:
        """Take step ``step``'s check and support; returns whether the rule's success holds now (sticky)."""
        if check and not self.check_ever:
            self.check_ever, self.first_check_step = True, int(step)
        counted = bool(check) and (bool(supported) or not self.rule.supported)
        self.run = self.run + 1 if counted else 0
        if self.run >= self.rule.hold_steps and not self.success:
            self.success, self.success_step = True, int(step)
        for name, flag in (phases or {}).items():
            if flag and name not in self.phases:
                self.phases.append(name)
        return self.success

    def facts(self) -> dict:
        """What the episode record keeps of the rule (JSON-able)."""
        return {"success": self.success, "success_step": self.success_step, "success_hold1": self.check_ever,
                "first_check_step": self.first_check_step, "phases": list(self.phases)}


def touching(data, geoms_a, geoms_b) -> bool:
    """Whether any active contact of MuJoCo ``data`` joins a geom of ``geoms_a`` and one of ``geoms_b`` (id sets)."""
    n = data.ncon
    if n == 0:
        return False
    g1, g2 = data.contact.geom1[:n], data.contact.geom2[:n]
    a, b = np.fromiter(geoms_a, dtype=np.int64), np.fromiter(geoms_b, dtype=np.int64)
    return bool(((np.isin(g1, a) & np.isin(g2, b)) | (np.isin(g2, a) & np.isin(g1, b))).any())


def touches_other(data, geoms) -> bool:
    """Whether a geom of ``geoms`` touches any geom outside the set: the body is not in free flight."""
    n = data.ncon
    if n == 0:
        return False
    g1, g2 = data.contact.geom1[:n], data.contact.geom2[:n]
    a = np.fromiter(geoms, dtype=np.int64)
    in1, in2 = np.isin(g1, a), np.isin(g2, a)
    return bool((in1 ^ in2).any())
