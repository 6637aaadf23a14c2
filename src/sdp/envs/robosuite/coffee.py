"""``rs-coffee``: the paper's Coffee (MimicGen's D0 variant, built here: :mod:`sdp.envs.robosuite.scenes`) on the
tilted table: a Panda picks the coffee pod up, puts it into the machine's pod holder and closes the machine's hinged
lid over it.

The machine is a static body standing on the tilted top at its table-frame spot (the pose is written into the compiled
model per episode, as ``rs-square``'s pegs); its lid is a child body on a hinge, opened to 120 degrees at the start of
every episode. MimicGen's machine is free but stays put at its D0 placement (the robot only pushes its lid).
"""

from __future__ import annotations

import numpy as np

from sdp.geometry.rotations import planar_yaw, rot_z

from ..experts.base import Phase, PhaseExpert, down_rotation, speed_steps
from ..experts.primitives import hold_phase, in_hand_offset, pick_phases, wait_phases
from ..gripper import TIP_OFFSET
from ..sim import mj_mat_to_quat
from ..success import touches_other
from . import scenes
from .tasks import SETTLE_BEFORE_CLOSE, BuiltSceneTask, place_on_table

__all__ = ["RsCoffeeTask"]


class RsCoffeeTask(BuiltSceneTask):
    """``rs-coffee``: the machine (a 17.3 x 20.1 x 22.1 cm body, a pod holder of 2.5 cm inner radius and 5.6 cm in
    front of it under a hinged 5.9 x 8.8 cm lid) and the pod (4.62 cm tall, a 2.3 cm lip on a 2 cm body, 6 g);
    :class:`~sdp.envs.robosuite.scenes.CoffeeSize`.

    Placement (table frame, the episode's stream; MimicGen's D0 ranges): the machine at ``(0, -10)`` cm turned -30
    degrees about the normal, its holder towards the pod; the pod standing, its centre uniform in ``x`` -13 to -7 cm,
    ``y`` 17 to 23 cm from the centre of the top; the lid open at 120 degrees.

    Success (MimicGen's check, measured in the machine's frame): (1) the pod in the holder: its axis within
    ``cup_outer - lip_radius`` (6.5 mm) of the holder's in the machine's plane, its bottom at most ``SEATED`` above the
    holder's floor, its axis within ``UPRIGHT_TOL`` of the holder's; (2) the lid closed: its hinge angle under
    ``LID_CLOSED``. Nothing asks the gripper to let go (MimicGen's neither). Step limit 600 control steps.
    """

    name = "rs-coffee"
    home_offsets = ((-0.12, 0.15, 0.25),)  # over the pod's side: the default home's open hand reaches the machine
    MACHINE_XY = (0.0, -0.10)  # metres, table frame (MimicGen D0)
    MACHINE_YAW = -np.pi / 6
    X_RANGE = (-0.13, -0.07)  # metres, pod centre, table frame (MimicGen D0)
    Y_RANGE = (0.17, 0.23)
    LID_OPEN = 2 * np.pi / 3  # radians, the lid at the start (MimicGen's)
    LID_CLOSED = np.deg2rad(15.0)  # MimicGen's lid check
    SEATED = 0.02  # metres of the pod's bottom above the holder's floor at most (MimicGen's insertion tolerance)
    UPRIGHT_TOL = np.deg2rad(20.0)
    GRASP_BELOW_TOP = 0.012  # metres from the pod's top down to the TCP at the grasp (expert)
    CARRY_CLEAR = 0.03  # metres of the pod's bottom above the holder's rim during the carry (expert)
    RELEASE_IN = 0.018  # metres of the pod in the holder when the fingers let go (expert)
    CARRY_SECONDS = 2.4  # nominal duration of the carry (expert)

    def bind(self, sim) -> None:
        env, m = sim.env, sim.model
        machine, pod = env.objects["machine"], env.objects["pod"]
        self.machine = int(env.obj_body_id["machine"])
        self.lid = m.body(f"{machine.naming_prefix}lid_root").id
        hinge = m.joint(machine.joints[0])
        self.hinge_qadr, self.hinge_dadr = int(hinge.qposadr[0]), int(hinge.dofadr[0])
        self.machine_geoms = {m.geom(g).id for g in machine.contact_geoms}
        self.pod = int(env.obj_body_id["pod"])
        self.pod_joint = pod.joints[0]
        self.pod_geoms = {m.geom(g).id for g in pod.contact_geoms}
        self.finger_geoms = sim.finger_geoms(0)

    def place(self, sim, rng, forced: dict | None = None) -> dict:
        tab = sim.table
        sim.model.body_pos[self.machine] = tab.to_world(self.machine_origin())
        sim.model.body_quat[self.machine] = mj_mat_to_quat(tab.R @ rot_z(self.MACHINE_YAW))
        sim.data.qpos[self.hinge_qadr] = self.LID_OPEN
        sim.data.qvel[self.hinge_dadr] = 0.0
        xy = np.array([rng.uniform(*self.X_RANGE), rng.uniform(*self.Y_RANGE)])
        return place_on_table(sim, self.pod_joint, scenes.COFFEE.pod_height / 2, xy, 0.0, forced)

    # ---- geometry (machine frame: scenes.CoffeeSize's) ---------------------------------------------------------------
    def machine_R(self) -> np.ndarray:
        """The machine's rotation in the table frame."""
        return rot_z(self.MACHINE_YAW)

    def machine_origin(self) -> np.ndarray:
        """The machine's origin (3,) in the table frame (on the top)."""
        return np.array([*self.MACHINE_XY, 0.0])

    def to_table(self, p_machine) -> np.ndarray:
        """A machine-frame point (3,) in the table frame."""
        return self.machine_origin() + self.machine_R() @ np.asarray(p_machine, dtype=np.float64)

    def pod_in_machine(self, sim) -> tuple[np.ndarray, np.ndarray]:
        """The pod's centre (3,) and axis (3,) in the machine frame."""
        tab, Rm = sim.table, self.machine_R()
        p = Rm.T @ (tab.to_table(sim.data.xpos[self.pod]) - self.machine_origin())
        axis = Rm.T @ tab.R.T @ sim.data.xmat[self.pod].reshape(3, 3)[:, 2]
        return p, axis

    def lid_angle(self, sim) -> float:
        """The lid's hinge angle (radians; 0 closed)."""
        return float(sim.data.qpos[self.hinge_qadr])

    def pod_offsets(self, sim) -> tuple[float, float, float]:
        """``(off, height, tilt)``: the pod's axis from the holder's in the machine's plane (metres), its bottom above
        the holder's floor (metres), the angle between the two axes (radians; the pod is symmetric end to end)."""
        c = scenes.COFFEE
        p, axis = self.pod_in_machine(sim)
        cup = c.cup_centre
        off = float(np.hypot(*(p - cup)[:2]))
        height = float(p[2] - abs(axis[2]) * c.pod_height / 2 - cup[2])
        return off, height, float(np.arccos(np.clip(abs(axis[2]), -1.0, 1.0)))

    def seated(self, sim) -> bool:
        c = scenes.COFFEE
        off, height, tilt = self.pod_offsets(sim)
        return off < c.cup_outer - c.lip_radius and -0.002 < height < self.SEATED and tilt < self.UPRIGHT_TOL

    def closed(self, sim) -> bool:
        return self.lid_angle(sim) < self.LID_CLOSED

    def success(self, sim) -> bool:
        return self.seated(sim) and self.closed(sim)

    def supported(self, sim) -> bool:
        return touches_other(sim.data, self.pod_geoms)

    def phases(self, sim) -> dict[str, bool]:
        return {"grasped": sim.grasping(0, self.pod_geoms), "inserted": self.seated(sim), "closed": self.closed(sim)}

    def metrics(self, sim) -> dict:
        off, height, tilt = self.pod_offsets(sim)
        return {"pod_offset": off, "pod_height": height, "pod_tilt_deg": float(np.rad2deg(tilt)),
                "lid_angle_deg": float(np.rad2deg(self.lid_angle(sim)))}

    # ---- expert ------------------------------------------------------------------------------------------------------
    def expert(self, sim, rng) -> PhaseExpert:
        """Grasp the pod near its top from above, closing along the hinge's axis (the hand is thin across it, so it
        passes in front of the open lid), lift it clear of the holder, carry it over the holder, wait until it is
        still, re-centre it from its measured pose (twice), lower it ``RELEASE_IN`` into the holder and let it drop in;
        then, the fingers closed, go up, back over the open lid, down behind it, push it forward past upright and
        press it shut from above, and hold."""
        c = scenes.COFFEE
        speed = rng.uniform(0.8, 1.25)
        m = _CoffeeMoves(self, sim.table, rng)
        pod_yaw = planar_yaw(sim.table.R.T @ sim.data.xmat[self.pod].reshape(3, 3))
        pregrasp, align, descend, close = pick_phases(sim, rng, self.pod, c.pod_height - self.GRASP_BELOW_TOP,
                                                      symmetry=2, yaw_offset=self.MACHINE_YAW - pod_yaw,
                                                      speed=speed, align_height=0.03)
        return PhaseExpert(sim, [
            pregrasp, *wait_phases(sim, [-1.0], tol=0.006), align, *wait_phases(sim, [-1.0]), descend,
            hold_phase(rng, SETTLE_BEFORE_CLOSE, [-1.0], "settle"), *wait_phases(sim, [-1.0]), close,
            Phase("lift", m.lift, speed_steps(rng, 1.0, speed), [1.0]),
            Phase("carry", m.carry, speed_steps(rng, self.CARRY_SECONDS, speed), [1.0]),
            *wait_phases(sim, [1.0], body=self.pod),
            Phase("centre", m.centre, speed_steps(rng, 0.4, 1.0), [1.0]), *wait_phases(sim, [1.0], body=self.pod),
            Phase("centre2", m.centre, speed_steps(rng, 0.3, 1.0), [1.0]), *wait_phases(sim, [1.0], body=self.pod),
            Phase("insert", m.insert, speed_steps(rng, 0.8, speed), [1.0], linear=True),
            *wait_phases(sim, [1.0], seconds=0.3),
            hold_phase(rng, 0.4, [-1.0], "release"),
            Phase("retreat", m.retreat, speed_steps(rng, 0.6, speed), [-1.0]),
            Phase("over", m.over_lid, speed_steps(rng, 1.0, speed), [1.0]),
            Phase("back", m.back_over_lid, speed_steps(rng, 0.8, speed), [1.0], linear=True),
            *wait_phases(sim, [1.0], tol=0.01),
            Phase("behind", m.behind_lid, speed_steps(rng, 0.6, speed), [1.0], linear=True),
            *wait_phases(sim, [1.0], tol=0.006),
            Phase("push", m.push, speed_steps(rng, 1.4, speed), [1.0], linear=True),
            Phase("press", m.press, speed_steps(rng, 1.0, speed), [1.0], linear=True),
            hold_phase(rng, 0.6, [1.0], "hold"),
            Phase("up", m.up, speed_steps(rng, 0.6, speed), [1.0]),
        ])


class _CoffeeMoves:
    """The targets of :meth:`RsCoffeeTask.expert` after the grasp (each maps the sim to ``(positions (1, 3),
    rotations (1, 3, 3))``, world frame). Heights are the machine frame's (along the table normal); the lid targets are
    fingertip points relative to the hinge, in the machine's ``(y, z)`` plane."""

    BEHIND = -0.075  # metres of the fingertips behind the hinge before the push (the open lid reaches -0.052)

    def __init__(self, task: RsCoffeeTask, tab, rng):
        self.task, self.tab = task, tab
        self.offset = None  # the pod's centre in the TCP frame, measured before the carry
        self.push_height = rng.uniform(0.04, 0.05)  # fingertips above the hinge during the push
        self.push_to = rng.uniform(0.025, 0.035)  # TCP in front of the hinge at the end of the push
        self.press_at = rng.uniform(0.035, 0.05)  # TCP in front of the hinge while pressing

    def _rotation(self) -> np.ndarray:
        """The TCP pointing into the table, closing along the hinge's axis."""
        return down_rotation(self.tab.R, self.task.MACHINE_YAW)

    def hover_centre(self) -> np.ndarray:
        """Where the pod's centre goes over the holder before the insertion (machine frame): on the holder's axis, its
        bottom ``CARRY_CLEAR`` above the rim."""
        c = scenes.COFFEE
        return c.cup_centre + np.array([0.0, 0.0, c.cup_height - c.cup_floor + self.task.CARRY_CLEAR
                                        + c.pod_height / 2])

    def pod_target(self, s):
        """The TCP that puts the pod's centre at :meth:`hover_centre`, the hand's rotation kept."""
        R_tcp = s.command[1][0]
        p = self.tab.to_world(self.task.to_table(self.hover_centre()))
        return (p - R_tcp @ self.offset)[None], R_tcp[None]

    def lift(self, s):
        c = scenes.COFFEE
        p, R = s.command
        top = c.lid_bottom + self.task.CARRY_CLEAR + c.pod_height - self.task.GRASP_BELOW_TOP
        h = self.tab.to_table(p[0])[2]
        return (p[0] + (top - h) * self.tab.normal)[None], R[0][None]

    def carry(self, s):
        self.offset, _ = in_hand_offset(s, self.task.pod)
        return self.pod_target(s)

    def centre(self, s):
        """The command moved by the pod's remaining error over the holder's axis (table frame, at most 3 cm)."""
        p_cmd, R_cmd = s.command
        p, _ = self.task.pod_in_machine(s)
        e = self.task.machine_R() @ (self.hover_centre() - p)
        e = e * min(1.0, 0.03 / max(float(np.linalg.norm(e)), 1e-9))
        return (p_cmd[0] + self.tab.R @ e)[None], R_cmd[0][None]

    def insert(self, s):
        p, R = s.command
        drop = self.task.CARRY_CLEAR + self.task.RELEASE_IN
        return (p[0] - drop * self.tab.normal)[None], R[0][None]

    def retreat(self, s):
        p, R = s.command
        return (p[0] + 0.05 * self.tab.normal)[None], R[0][None]

    def _tcp_at(self, y: float, z: float):
        """The TCP whose fingertips are at ``(y, z)`` from the hinge in the machine's plane (``x`` of the hinge)."""
        c = scenes.COFFEE
        tips = c.hinge + np.array([0.0, y, z])
        p = self.tab.to_world(self.task.to_table(tips + np.array([0.0, 0.0, TIP_OFFSET])))
        return p[None], self._rotation()[None]

    def over_lid(self, s):
        return self._tcp_at(0.04, 0.11)

    def back_over_lid(self, s):
        return self._tcp_at(self.BEHIND, 0.11)

    def behind_lid(self, s):
        return self._tcp_at(self.BEHIND, self.push_height)

    def push(self, s):
        return self._tcp_at(self.push_to, self.push_height)

    def press(self, s):
        c = scenes.COFFEE
        return self._tcp_at(self.press_at, c.lid_half[2] - 0.004)

    def up(self, s):
        p, R = s.command
        return (p[0] + 0.06 * self.tab.normal)[None], R[0][None]
