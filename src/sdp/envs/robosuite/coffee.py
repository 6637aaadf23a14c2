"""``rs-coffee``: the paper's Coffee (MimicGen's D0 variant, built here: :mod:`sdp.envs.robosuite.scenes`) on the
tilted table: a Panda picks the coffee pod up, puts it into the machine's pod holder and closes the machine's hinged
lid over it.

The machine is a static body standing on the tilted top at its table-frame spot (the pose is written into the compiled
model per episode, as ``rs-square``'s pegs); its lid is a child body on a hinge, opened to 120 degrees at the start of
every episode. MimicGen's machine is free but stays put at its D0 placement (the robot only pushes its lid).
"""

from __future__ import annotations

import numpy as np

from sdp.geometry.rotations import rot_z

from ..sim import mj_mat_to_quat
from ..success import touches_other
from . import scenes
from .tasks import BuiltSceneTask, place_on_table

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



