"""``lever``: turn a hinged lever counter-clockwise into its red target sector and let go of it (one arm), like
Turn_Lever.

Lever: an orange 16 x 2.5 x 2 cm bar (100 g) on a hub that turns about a pin perpendicular to the table, mounted on a
post 2.5 cm above the surface; the pin has dry friction (0.08 N m, so the lever stays put on a tilted table) and
damping, and turns at most 175 degrees either way from the start (a stop in the hub). The mount is clamped to the table
at a random position (+-10 cm) with the bar at a uniform yaw (hinge angle 0).

Target sector: hinge angles 65 to 85 degrees counter-clockwise (about the table normal) from the start, marked beyond
the bar's tip (radius 19 cm from the pin, clear of the bar) by two red posts (1.6 cm wide, 3.5 cm tall) at the sector's
edges and a red block (8 mm tall) on its middle line: geometry and colour the point cloud keeps.

Success (all at one step, held for 1 s of consecutive control steps):

1. *in the sector, turned the right way*: the hinge angle (unwrapped, counter-clockwise positive) is within 65-85
   degrees, so a clockwise turn or an overshoot past 85 degrees does not count;
2. *at rest*: the lever turns slower than 0.1 rad/s;
3. *let go*: no part of the gripper touches the lever.

Step limit 250 (12.5 s).

Expert: lowers the closed fingers beside the bar, 10-13 cm from the pin, and pushes it along a circular arc about the
pin (turning the gripper with the bar) until the bar reaches an aim angle drawn in 69-81 degrees; the pin's friction
stops the bar there. Then it backs the fingers off the bar sideways, lifts away and holds still.
"""

from __future__ import annotations

import numpy as np

from sdp.geometry.rotations import rot_z

from .base import Task, TaskXML, sample_in_rect

__all__ = ["LeverTask"]

BAR = (0.08, 0.0125, 0.01)  # half sizes, metres; the bar spans 0..16 cm from the pin
POST_H = 0.025  # metres, bar bottom above the table
RANGE = np.deg2rad((-175.0, 175.0))  # hinge range, radians
SECTOR = np.deg2rad((65.0, 85.0))  # target sector of the hinge angle, radians, counter-clockwise
MARK_R = 0.19  # metres, radius of the sector marks from the pin
MARK_POST = (0.008, 0.035)  # radius and height of the red posts at the sector's edges, metres
MARK_BLOCK = (0.012, 0.006, 0.004)  # half sizes of the red block on the sector's middle line, metres (8 mm tall)
MAX_SPIN = 0.1  # rad/s
HOLD = 1.0  # seconds the success state must last
RED = "0.85 0.12 0.1 1"


class LeverTask(Task):
    name = "lever"
    n_arms = 1
    max_episode_steps = 250
    summary = "turn the hinged lever counter-clockwise into the red sector (65-85 deg) and let go of it"
    success_text = ("hinge angle 65-85 deg counter-clockwise about the table normal (the red sector), lever at rest "
                    "(< 0.1 rad/s), gripper not touching it, all held for 1 s")

    def xml(self) -> TaskXML:
        bx, by, bz = BAR
        lo, hi = RANGE  # the scene compiles angles in radians
        marks = ""
        for k, a in enumerate(SECTOR):
            marks += (f'<geom name="lever_mark{k}" type="cylinder" size="{MARK_POST[0]} {MARK_POST[1] / 2}" '
                      f'pos="{MARK_R * np.cos(a):.5f} {MARK_R * np.sin(a):.5f} {MARK_POST[1] / 2}" rgba="{RED}"/>')
        mid = float(np.mean(SECTOR))
        qm = f"{np.cos(mid / 2):.6f} 0 0 {np.sin(mid / 2):.6f}"
        marks += (f'<geom name="lever_mark_mid" type="box" size="{MARK_BLOCK[0]} {MARK_BLOCK[1]} {MARK_BLOCK[2]}" '
                  f'pos="{MARK_R * np.cos(mid):.5f} {MARK_R * np.sin(mid):.5f} {MARK_BLOCK[2]}" quat="{qm}" '
                  f'rgba="{RED}"/>')
        body = f"""
      <body name="lever_base">
        <geom name="lever_post" type="cylinder" size="0.018 {POST_H / 2}" pos="0 0 {POST_H / 2}" rgba="0.3 0.3 0.33 1"/>
        {marks}
        <body name="lever" pos="0 0 {POST_H}">
          <joint name="lever_hinge" type="hinge" axis="0 0 1" limited="true" range="{lo:.5f} {hi:.5f}"
                 damping="0.05" frictionloss="0.08" armature="0.002"/>
          <geom name="lever_hub" type="cylinder" size="0.021 {bz}" pos="0 0 {bz}" mass="0.03" rgba="0.25 0.25 0.28 1"/>
          <geom name="lever_bar" type="box" size="{bx} {by} {bz}" pos="{bx} 0 {bz}" mass="0.1" rgba="0.95 0.55 0.1 1"/>
        </body>
      </body>"""
        return TaskXML(table_children=body)

    def bind(self, sim) -> None:
        m = sim.model
        j = m.joint("lever_hinge").id
        self.hinge_q, self.hinge_v = int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])
        self.lever_geoms = sim.subtree_geoms("lever")
        self.gripper_geoms = sim.gripper_geoms[0]
        self._since = None

    def place(self, sim, rng) -> dict:
        xy = sample_in_rect(rng, (0.1, 0.1), (0.0, 0.0))
        yaw = rng.uniform(-np.pi, np.pi)
        sim.set_attached_pose("lever_base", [xy[0], xy[1], 0.0], rot_z(yaw))
        self.pivot, self.yaw0 = xy, yaw
        self._since = None
        return {"pivot_xy": xy.tolist(), "lever_yaw": float(yaw)}

    def angle(self, sim) -> float:
        """Hinge angle in radians (counter-clockwise about the table normal, unwrapped; 0 at the start)."""
        return float(sim.data.qpos[self.hinge_q])

    def spin(self, sim) -> float:
        """Hinge angular velocity, rad/s."""
        return float(sim.data.qvel[self.hinge_v])

    def settled(self, sim) -> bool:
        """The one-step success state: in the sector, at rest, not touched by the gripper."""
        a = self.angle(sim)
        if not (SECTOR[0] <= a <= SECTOR[1]) or abs(self.spin(sim)) > MAX_SPIN:
            return False
        return not sim.touching(self.lever_geoms, self.gripper_geoms)

    def success(self, sim) -> bool:
        """:meth:`settled` at every control step of the last ``HOLD`` seconds (asked once per step by the env)."""
        t = float(sim.data.time)
        if not self.settled(sim):
            self._since = None
            return False
        if self._since is None or self._since > t:
            self._since = t
        return t - self._since >= HOLD - 1e-6

    def metrics(self, sim) -> dict:
        return {"lever_angle_deg": float(np.rad2deg(self.angle(sim)))}

