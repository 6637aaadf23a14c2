"""The scripted expert of ``stack`` (:class:`~sdp.envs.tasks.stack.StackTask`): grasp the red block top-down, lift,
carry it over the green one, lower it, open and retreat along the normal.

``expert(task, sim, rng)`` plans it in the table frame for the current episode (:func:`sdp.experts.make_expert`).
"""

from __future__ import annotations

from sdp.envs.tasks.stack import HALF_A, HALF_B
from sdp.experts.base import Phase, PhaseExpert, speed_steps
from sdp.experts.primitives import hold_phase, in_hand_offset, lift_phase, pick_phases, tcp_for_object


def expert(task, sim, rng) -> PhaseExpert:
    tab = sim.table
    speed = rng.uniform(0.8, 1.25)
    clearance = rng.uniform(0.03, 0.06)  # red bottom above the green top while carrying
    release = rng.uniform(0.002, 0.008)  # red bottom above the green top when the gripper opens
    held = {}

    def above_base(gap):
        def target(s):
            if "offset" not in held:
                held["offset"], _ = in_hand_offset(s, task.a)
            _, R = s.command
            top = tab.to_table(s.data.xpos[task.b])
            goal = tab.to_world([top[0], top[1], 2 * HALF_B + HALF_A + gap])
            return tcp_for_object(goal, R[0], held["offset"])[None], R[0][None]
        return target

    return PhaseExpert(sim, [
        *pick_phases(sim, rng, task.a, HALF_A, symmetry=4, speed=speed),
        lift_phase(sim, rng, 2 * HALF_B + clearance + 0.01, seconds=1.0),
        Phase("carry", above_base(clearance), speed_steps(rng, 1.6, speed), [1.0]),
        Phase("lower", above_base(release), speed_steps(rng, 0.9, speed), [1.0]),
        hold_phase(rng, 0.4, [-1.0], "release"),
        Phase("retreat", _retreat(tab), speed_steps(rng, 0.8, speed), [-1.0]),
    ])


def _retreat(tab, height: float = 0.08):
    def target(s):
        p, R = s.command
        return (p[0] + height * tab.normal)[None], R[0][None]
    return target
