"""The scripted expert of ``rs-stack`` (:class:`~sdp.envs.robosuite.stack.RsStackTask`): the embedded stack expert's
motions with pauses where the OSC arm has to catch up.

``expert(task, sim, rng)`` plans it in the table frame for the current episode (:func:`sdp.experts.make_expert`).
"""

from __future__ import annotations

from sdp.experts.base import Phase, PhaseExpert, speed_steps
from sdp.experts.primitives import hold_phase, lift_phase, pick_phases, tcp_for_object
from sdp.experts.robosuite import SETTLE_BEFORE_CLOSE


# ---- expert ------------------------------------------------------------------------------------------------------
def expert(task, sim, rng) -> PhaseExpert:
    """The embedded stack expert's motions (grasp A top-down, lift, carry over B, lower, open, retreat along the
    normal), with pauses where the lagging OSC arm has to catch up: before closing, before lowering onto B and
    before opening.

    Where it fails (seeds 44, 66, 90 and 94 of 0-99 at tilt level 30; 94 not examined): with the far side of the
    table tilted down (44, 66) the Panda's shoulder and elbow reach their limits (joints 2 and 4) before the
    gripper, held along the normal, gets down to the cube, so it grasps high or releases A above B; low TCP
    positions near the robot bring the wrist through joint 6 = pi (90), where joints 5 and 7 counter-rotate and
    the grasp turns. A 22 x 22 cm placement square made such failures more frequent, hence robosuite's 16 cm."""
    tab = sim.table
    speed = rng.uniform(0.8, 1.25)
    clearance = rng.uniform(0.03, 0.05)  # A's bottom above B's top while carrying
    release = rng.uniform(0.002, 0.006)  # A's bottom above B's top when the gripper opens
    held = {}
    top_b = 2 * task.half_b + task.half_a

    def above_base(gap):
        def target(s):
            p, R = s.command
            if "offset" not in held:  # A in the TCP frame, taken from the real TCP (the arm has settled)
                p_tcp, R_tcp = s.ee_pose(0)
                held["offset"] = R_tcp.T @ (s.data.xpos[task.a] - p_tcp)
            b = tab.to_table(s.data.xpos[task.b])
            goal = tab.to_world([b[0], b[1], top_b + gap])
            return tcp_for_object(goal, R[0], held["offset"])[None], R[0][None]
        return target

    def retreat(s):
        p, R = s.command
        return (p[0] + 0.08 * tab.normal)[None], R[0][None]

    pregrasp, descend, close = pick_phases(sim, rng, task.a, task.half_a, symmetry=4, speed=speed)
    return PhaseExpert(sim, [
        pregrasp, descend, hold_phase(rng, SETTLE_BEFORE_CLOSE, [-1.0], "settle"), close,
        lift_phase(sim, rng, 2 * task.half_b + clearance + 0.01, seconds=1.0),
        hold_phase(rng, 0.3, [1.0], "settle lift"),
        Phase("carry", above_base(clearance), speed_steps(rng, 1.6, speed), [1.0]),
        hold_phase(rng, 0.3, [1.0], "settle carry"),
        Phase("lower", above_base(release), speed_steps(rng, 0.9, speed), [1.0]),
        hold_phase(rng, 0.3, [1.0], "settle lower"),
        hold_phase(rng, 0.4, [-1.0], "release"),
        Phase("retreat", retreat, speed_steps(rng, 0.8, speed), [-1.0]),
    ])
