"""The scripted expert of ``rs-lift`` (:class:`~sdp.envs.robosuite.tasks.RsLiftTask`): the embedded lift expert's
motions with a pause before closing (the OSC arm lags its target).

``expert(task, sim, rng)`` plans it in the table frame for the current episode (:func:`sdp.experts.make_expert`).
"""

from __future__ import annotations

from sdp.experts.base import PhaseExpert
from sdp.experts.primitives import hold_phase, lift_phase, pick_phases
from sdp.experts.robosuite import SETTLE_BEFORE_CLOSE


def expert(task, sim, rng) -> PhaseExpert:
    """The embedded lift expert's motions (pre-grasp, descend, close, lift 10-15 cm along the normal), with a
    pause before closing: the OSC arm lags its moving target by centimetres, the floating gripper does not."""
    pregrasp, descend, close = pick_phases(sim, rng, task.cube, task.half, symmetry=4)
    return PhaseExpert(sim, [pregrasp, descend, hold_phase(rng, SETTLE_BEFORE_CLOSE, [-1.0], "settle"), close,
                             lift_phase(sim, rng, rng.uniform(0.10, 0.15))])
