"""``bi-handover``: arm 0 picks up a bar that only it can reach and hands it to arm 1 in the air (two arms).

Each arm has a limited reach (its TCP is kept on its own side: arm 0 at world ``y <= +3 cm``, arm 1 at ``y >= -3 cm``),
so arm 1 cannot get the bar from the table and arm 0 cannot bring it to arm 1's side: the bar has to change hands, and
the hand-over needs the two arms in step (arm 1 must hold before arm 0 lets go).

Bar: a yellow 18 x 3 x 3 cm bar (80 g, friction 1.0), placed on arm 0's side of the table (table-frame ``y`` in
[-26, -15] cm, both ends at table ``y < -9 cm``, so at world ``y < -5.5 cm``) with a uniform yaw.
Success: arm 1 holds the bar (both of its pads
touch it), arm 0 does not touch it, the bar's centre is at world ``y > 5 cm`` and its bottom 8 cm or more above the
table plane. Step limit 400 (20 s).

Expert: arm 0 grasps the bar's far half from above, lifts it and brings it over the table centre, 20 cm up, with the
bar along the world ``y`` axis; arm 1 grasps the other half from above; arm 0 opens and backs away; arm 1 carries the
bar to its side.
"""

from __future__ import annotations

import numpy as np

from sdp.geometry.rotations import planar_yaw, rot_z

from ..experts.base import Phase, PhaseExpert, pick_yaw, speed_steps
from ..experts.primitives import hold_phase, in_hand_offset, lift_phase, pick_phases, tcp_for_object, with_arm
from ..gripper import UPRIGHT
from .base import Task, TaskXML
from .objects import box_body

__all__ = ["HandoverTask"]

BAR = (0.09, 0.015, 0.015)  # half sizes, metres
REACH = 0.03  # metres past the middle (world y = 0) that each arm can reach
HANDOVER = np.array([0.0, 0.0, 0.20])  # world frame, metres: the bar centre at the hand-over
GRASP_ALONG = 0.05  # metres from the bar centre to each grasp point


class HandoverTask(Task):
    name = "bi-handover"
    n_arms = 2
    max_episode_steps = 400
    summary = "arm 0 picks up the bar on its side and hands it over to arm 1, which carries it to its side"
    success_text = ("arm 1 holds the bar (both pads touch it), arm 0 does not touch it, bar centre at world y > 5 cm, "
                    "bar bottom >= 8 cm above the table plane")

    def workspace(self, arm: int):
        lo, hi = super().workspace(arm)
        if arm == 0:
            hi[1] = REACH
        else:
            lo[1] = -REACH
        return lo, hi

    def xml(self) -> TaskXML:
        return TaskXML(objects=box_body("bar", BAR, 0.08, (0.95, 0.8, 0.15, 1)))

    def bind(self, sim) -> None:
        self.bar = sim.model.body("bar").id
        self.bar_geoms = sim.subtree_geoms("bar")

    def place(self, sim, rng) -> dict:
        # rejection sampling in the table frame (the same scene at every tilt level): both ends at table y < -9 cm,
        # which keeps them at world y < -5.5 cm for tilts up to 30 degrees (out of arm 1's reach)
        while True:
            xy = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.26, -0.15)])
            yaw = rng.uniform(-np.pi, np.pi)
            if xy[1] + BAR[0] * abs(np.sin(yaw)) < -0.09:
                break
        self.place_free(sim, "bar_free", xy, yaw, BAR[2] + 0.001)
        return {"object_xy": xy.tolist(), "object_yaw": float(yaw)}

    def success(self, sim) -> bool:
        p = sim.data.xpos[self.bar]
        if p[1] <= 0.05 or self.height_above_table(sim, p) - BAR[2] < 0.08:
            return False
        return sim.grasping(1, self.bar_geoms) and not sim.touching(sim.gripper_geoms[0], self.bar_geoms)

    def metrics(self, sim) -> dict:
        p = sim.data.xpos[self.bar]
        return {"bar_y": float(p[1]), "bar_height": self.height_above_table(sim, p) - BAR[2]}

    def expert(self, sim, rng) -> PhaseExpert:
        tab = sim.table
        speed = rng.uniform(0.8, 1.2)
        # arm 0 grasps the half of the bar that is farther from arm 1 (lower world y)
        yaw = planar_yaw(tab.R.T @ sim.data.xmat[self.bar].reshape(3, 3))
        axis_w = tab.R @ np.array([np.cos(yaw), np.sin(yaw), 0.0])
        along0 = -GRASP_ALONG if axis_w[1] > 0 else GRASP_ALONG
        handover = HANDOVER + np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.01, 0.01), rng.uniform(-0.02, 0.02)])
        held = {}

        def to_handover(s):
            off, _ = in_hand_offset(s, self.bar, arm=0)
            _, R = s.command
            # turn gripper 0 upright in the world with the bar along world y (the bar lies along the gripper's y axis)
            R0 = min((rot_z(a) @ UPRIGHT for a in (0.0, np.pi)), key=lambda Rc: np.linalg.norm(Rc - R[0]))
            return with_arm(s, 0, tcp_for_object(handover, R0, off), R0)

        def grasp1(height: float):
            def target(s):
                p_bar, R_bar = s.data.xpos[self.bar], s.data.xmat[self.bar].reshape(3, 3)
                ax = R_bar[:, 0] if R_bar[1, 0] > 0 else -R_bar[:, 0]  # bar axis pointing to +y
                if "R1" not in held:
                    _, R = s.command
                    held["R1"] = rot_z(pick_yaw(rng, np.eye(3), R[1], np.arctan2(ax[1], ax[0]) + np.pi / 2, 2,
                                                explore=0.0)) @ UPRIGHT
                p = p_bar + GRASP_ALONG * ax + np.array([0.0, 0.0, height])
                return with_arm(s, 1, p, held["R1"])
            return target

        def retreat0(s):
            p, R = s.command
            return with_arm(s, 0, p[0] + np.array([0.0, -0.1, 0.08]), R[0])

        def carry1(s):
            p, R = s.command
            goal = p[1] + np.array([rng.uniform(-0.03, 0.03), rng.uniform(0.16, 0.2), rng.uniform(-0.04, 0.0)])
            return with_arm(s, 1, goal, R[1])

        pre1 = rng.uniform(0.07, 0.11)
        dz1 = rng.uniform(-0.004, 0.002)
        return PhaseExpert(sim, [
            *pick_phases(sim, rng, self.bar, BAR[2], symmetry=2, yaw_offset=np.pi / 2, arm=0, speed=speed,
                         along=along0),
            lift_phase(sim, rng, rng.uniform(0.06, 0.09), arm=0, seconds=0.9),
            Phase("to_handover", to_handover, speed_steps(rng, 1.8, speed), [1.0, -1.0]),
            Phase("pregrasp1", grasp1(pre1), speed_steps(rng, 1.8, speed), [1.0, -1.0]),
            Phase("descend1", grasp1(dz1), speed_steps(rng, 0.9, speed), [1.0, -1.0]),
            hold_phase(rng, 0.4, [1.0, 1.0], "close1"),
            hold_phase(rng, 0.4, [-1.0, 1.0], "release0"),
            Phase("retreat0", retreat0, speed_steps(rng, 0.9, speed), [-1.0, 1.0]),
            Phase("carry1", carry1, speed_steps(rng, 1.6, speed), [-1.0, 1.0]),
            hold_phase(rng, 0.8, [-1.0, 1.0]),
        ])
