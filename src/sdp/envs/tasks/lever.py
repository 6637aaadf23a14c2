"""``lever``: turn a hinged lever by 60 degrees or more (one arm), like the paper's Turn_Lever.

Lever: an orange 16 x 2.5 x 2 cm bar (100 g) on a hub that turns about a pin perpendicular to the table, mounted on a
post 2.5 cm above the surface; the pin has dry friction (0.08 N m, so the lever stays put on a tilted table) and damping.
The mount is clamped to the table at a random position (+-10 cm) with the bar at a uniform yaw. Success: the hinge has
turned counter-clockwise (about the table normal) by 60 degrees or more. Step limit 250 (12.5 s).

Expert: lowers the closed fingers beside the bar, 10-13 cm from the pin, and pushes it along a circular arc of 70-85
degrees about the pin, turning the gripper with the bar.
"""

from __future__ import annotations

import numpy as np

from sdp.data.rotations import rot_z

from ..experts.base import Phase, PhaseExpert, down_rotation, speed_steps
from ..gripper import TIP_OFFSET
from .base import Task, TaskXML, sample_in_rect

__all__ = ["LeverTask"]

BAR = (0.08, 0.0125, 0.01)  # half sizes, metres; the bar spans 0..16 cm from the pin
POST_H = 0.025  # metres, bar bottom above the table
GOAL = np.deg2rad(60.0)


class LeverTask(Task):
    name = "lever"
    n_arms = 1
    max_episode_steps = 250
    summary = "turn the hinged lever counter-clockwise by 60 degrees"
    success_text = "hinge angle >= 60 deg counter-clockwise about the table normal"

    def xml(self) -> TaskXML:
        bx, by, bz = BAR
        body = f"""
      <body name="lever_base">
        <geom name="lever_post" type="cylinder" size="0.018 {POST_H / 2}" pos="0 0 {POST_H / 2}" rgba="0.3 0.3 0.33 1"/>
        <body name="lever" pos="0 0 {POST_H}">
          <joint name="lever_hinge" type="hinge" axis="0 0 1" range="-0.5 2.4" damping="0.05" frictionloss="0.08" armature="0.002"/>
          <geom name="lever_hub" type="cylinder" size="0.021 {bz}" pos="0 0 {bz}" mass="0.03" rgba="0.25 0.25 0.28 1"/>
          <geom name="lever_bar" type="box" size="{bx} {by} {bz}" pos="{bx} 0 {bz}" mass="0.1" rgba="0.95 0.55 0.1 1"/>
        </body>
      </body>"""
        return TaskXML(table_children=body)

    def bind(self, sim) -> None:
        m = sim.model
        self.hinge_q = int(m.jnt_qposadr[m.joint("lever_hinge").id])

    def place(self, sim, rng) -> dict:
        xy = sample_in_rect(rng, (0.1, 0.1), (0.0, 0.0))
        yaw = rng.uniform(-np.pi, np.pi)
        sim.set_attached_pose("lever_base", [xy[0], xy[1], 0.0], rot_z(yaw))
        self.pivot, self.yaw0 = xy, yaw
        return {"pivot_xy": xy.tolist(), "lever_yaw": float(yaw)}

    def angle(self, sim) -> float:
        """Hinge angle in radians (counter-clockwise about the table normal)."""
        return float(sim.data.qpos[self.hinge_q])

    def success(self, sim) -> bool:
        return self.angle(sim) >= GOAL

    def metrics(self, sim) -> dict:
        return {"lever_angle_deg": float(np.rad2deg(self.angle(sim)))}

    def expert(self, sim, rng) -> PhaseExpert:
        tab = sim.table
        speed = rng.uniform(0.8, 1.25)
        r = rng.uniform(0.10, 0.13)
        sweep = np.deg2rad(rng.uniform(72.0, 85.0))
        side = BAR[1] + 0.012  # bar half width + closed-finger half extent
        clear = rng.uniform(0.01, 0.02)
        yaw_g = rng.choice([0.0, np.pi / 2]) + rng.choice([0.0, np.pi])  # closing axis along or across the bar
        h_tcp = POST_H + rng.uniform(-0.012, -0.006) + TIP_OFFSET  # fingertips just below the bar
        theta0 = self.yaw0 + self.angle(sim)

        def contact(theta: float, gap: float, height: float) -> np.ndarray:
            u = np.array([np.cos(theta), np.sin(theta)])
            v = np.array([-np.sin(theta), np.cos(theta)])
            xy = self.pivot + r * u - (side + gap) * v
            return tab.to_world([xy[0], xy[1], height])

        def rot(theta: float) -> np.ndarray:
            return down_rotation(tab.R, theta + yaw_g)

        def fixed(theta, gap, height):
            return lambda s: (contact(theta, gap, height)[None], rot(theta)[None])

        def arc(s, start):
            def f(x: float):
                th = theta0 + x * sweep
                gap = clear * max(0.0, 1.0 - x / 0.08) - 0.004 * min(1.0, x / 0.08)
                return contact(th, gap, h_tcp)[None], rot(th)[None]
            return f

        steps = speed_steps(rng, r * sweep / 0.045, speed)
        end = theta0 + sweep
        return PhaseExpert(sim, [
            Phase("approach", fixed(theta0, clear, h_tcp + rng.uniform(0.07, 0.11)), speed_steps(rng, 1.6, speed), [1.0]),
            Phase("descend", fixed(theta0, clear, h_tcp), speed_steps(rng, 0.9, speed), [1.0]),
            Phase("turn", None, steps, [1.0], path=arc),
            Phase("retreat", fixed(end, 0.03, h_tcp + 0.08), speed_steps(rng, 0.8, speed), [1.0]),
        ])
