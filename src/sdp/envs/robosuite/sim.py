"""The simulator layer over a robosuite environment: the same interface as :class:`sdp.envs.sim.Sim` (the table pose,
TCP poses and commands, fingers, free bodies), so the embedded experts, observers and controls run on it unchanged.

**Tilting robosuite's table.** robosuite's ``TableArena`` is a static body ``table`` (a box with its origin at the
centre of the box, legs as visual children). Its pose lives in the compiled model (``model.body_pos``,
``model.body_quat``), which MuJoCo reads at every forward pass, so :meth:`SuiteSim.set_table` rotates it in place
about the centre of its top, once per episode, before the episode's first forward pass, exactly as the embedded
:class:`~sdp.envs.sim.Sim` does: no XML is edited and nothing is recompiled (robosuite runs with ``hard_reset=False``:
the model is built once). Objects are then put on the tilted top in the table frame (:meth:`SuiteSim.set_free_pose`).
The robot, its mount and the floor stay where robosuite puts them, and gravity stays ``-z``. The legs are hidden:
rotated with the top they would cut through the floor.

**Gripper frame and TCP.** As in the embedded benchmark (:mod:`sdp.envs.gripper`): ``x`` = closing direction (finger 1
at ``+x``), ``z`` = approach (palm to fingertips), ``y = z x x``; the TCP lies between the fingers
:data:`~sdp.envs.gripper.TIP_OFFSET` behind the fingertips. It is a fixed offset from robosuite's ``grip_site`` (the
point the OSC controller tracks), found from the finger geometry when the simulator is made: the site frame turned by
a constant signed permutation (a quarter turn about the approach axis for the Panda, the difference between robosuite's
hand body, whose quaternion is ``robot0_eef_quat``, and the site), and a shift along the approach axis. Observations
and actions both use this frame.

**What the cameras draw.** The observation cameras draw the robot's collision meshes (robosuite's geom group 0,
coloured like its visual meshes) and the objects' visual geoms; the pictures draw every visual geom. The robot's
visual meshes have about ten times the triangles of its collision meshes, too many for software rendering at the
embedded benchmark's step rate (docs/benchmark.md); the arm's points lie on its collision hull, within a few mm of
its visual surface. :meth:`SuiteSim.split_render_groups` sorts the geoms: robot collision in group 0, object visuals in
group 1, robot and arena visuals in group 4 (:data:`PICTURE_GROUPS`), everything else (object and arena collision
geoms, robosuite's target markers) in group 5.

**Control.** Each control step moves the commanded TCP towards the action's target by at most
:data:`~sdp.envs.sim.MAX_LINEAR_SPEED` and :data:`~sdp.envs.sim.MAX_ANGULAR_SPEED` (and into the reach box), converts
it to the grip site's pose and hands it to robosuite's OSC_POSE controller in absolute mode with world-frame input
(``input_type="absolute"``, ``input_ref_frame="world"``; action ``[p (3), axis-angle (3), gripper]`` per arm) for one
robosuite step (``control_freq`` 20: 25 physics steps of 2 ms). The gripper command goes to robosuite unchanged: its
sign opens (-) or closes (+) the fingers at robosuite's fixed rate.
"""

from __future__ import annotations

import mujoco
import numpy as np

from sdp.geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle

from ..gripper import TIP_OFFSET
from ..sim import MAX_ANGULAR_SPEED, MAX_LINEAR_SPEED, mj_mat_to_quat
from ..success import touching
from ..tilt import TableTilt

__all__ = ["SuiteSim", "ArmRef", "OBSERVATION_GROUPS", "PICTURE_GROUPS"]

OBSERVATION_GROUPS = (0, 1)  # geom groups the observation cameras draw (see "What the cameras draw")
PICTURE_GROUPS = (1, 4)  # ... and the pictures and videos
_HIDDEN = 5  # geoms drawn by neither


def _signed_permutation(M: np.ndarray, tol: float = 1e-3) -> np.ndarray:
    """``M`` rounded to the nearest signed permutation matrix; raises when it is not one (to ``tol``)."""
    P = np.round(M)
    if not (np.allclose(np.abs(P).sum(axis=0), 1) and np.allclose(M, P, atol=tol)):
        raise RuntimeError(f"the gripper frame is not an axis permutation of the grip site's:\n{M}")
    return P


class ArmRef:
    """Ids of one arm of a robosuite robot: joints, fingers, grip site, and the grip site -> TCP transform."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, robot, arm: str):
        self.robot, self.arm = robot, arm
        self.site = model.site(robot.gripper[arm].important_sites["grip_site"]).id
        self.joint_qadr = np.asarray(robot._ref_joint_pos_indexes, dtype=np.int64)
        self.joint_dof = np.asarray(robot._ref_joint_vel_indexes, dtype=np.int64)
        self.joint_range = np.array([model.jnt_range[model.joint(robot.robot_joints[k]).id]
                                     for k in range(len(robot.robot_joints))])
        fingers = list(robot.gripper[arm].joints)
        if len(fingers) != 2:
            raise RuntimeError(f"expected a parallel gripper with two finger joints, got {fingers}")
        self.finger_qadr = [int(model.jnt_qposadr[model.joint(j).id]) for j in fingers]
        self.finger_range = np.array([model.jnt_range[model.joint(j).id] for j in fingers])
        self.finger_bodies = [int(model.jnt_bodyid[model.joint(j).id]) for j in fingers]
        self.gripper = robot.gripper[arm]
        self.pad_geoms = [{model.geom(g).id for g in self.gripper.important_geoms[k]}
                          for k in ("left_fingerpad", "right_fingerpad")]  # robosuite's two finger-pad groups
        self.R_site_tcp, self.p_site_tcp = self._tcp_transform(model, data)
        self.nominal_q = np.array(robot.init_qpos, dtype=np.float64)  # robosuite's, before any episode moves it

    def _tcp_transform(self, model, data) -> tuple[np.ndarray, np.ndarray]:
        """``(C (3, 3), d (3,))``: TCP rotation ``R_site C`` and position ``p_site + R_site d`` (site frame)."""
        mujoco.mj_kinematics(model, data)
        R_site = data.site_xmat[self.site].reshape(3, 3)
        p_site = data.site_xpos[self.site]
        b1, b2 = self.finger_bodies
        closing = data.xpos[b1] - data.xpos[b2]
        closing -= R_site[:, 2] * (closing @ R_site[:, 2])
        x = closing / np.linalg.norm(closing)
        z = R_site[:, 2]
        C = _signed_permutation(R_site.T @ np.stack([x, np.cross(z, x), z], axis=1))
        # fingertips: the farthest point of the fingers' collision geoms along the approach axis (bounding boxes)
        tip = -np.inf
        for g in range(model.ngeom):
            collides = model.geom_contype[g] or model.geom_conaffinity[g]
            if collides and self._in_finger(model, int(model.geom_bodyid[g])):
                R = R_site.T @ data.geom_xmat[g].reshape(3, 3)  # the geom in the site frame (pose-independent)
                c = R_site.T @ (data.geom_xpos[g] - p_site) + R @ model.geom_aabb[g, :3]
                tip = max(tip, float(c[2] + np.abs(R[2]) @ model.geom_aabb[g, 3:]))
        if not np.isfinite(tip):
            raise RuntimeError("no finger collision geoms found")
        return C, np.array([0.0, 0.0, tip - TIP_OFFSET])

    def _in_finger(self, model, body: int) -> bool:
        while body > 0:
            if body in self.finger_bodies:
                return True
            body = int(model.body_parentid[body])
        return False


class SuiteSim:
    """The :class:`sdp.envs.sim.Sim` interface over a robosuite environment ``rs_env`` (made with the absolute,
    world-frame OSC_POSE controller and ``hard_reset=False``).

    Attributes: ``model``, ``data`` (MuJoCo's own objects), ``n_arms``, ``table`` (:class:`~sdp.envs.tilt.TableTilt`),
    ``table_top`` (world centre of the flat top), ``workspace`` (per arm, the TCP box ``(lo, hi)``), ``recoveries``.
    """

    def __init__(self, rs_env, colours: str = "visual"):
        if colours not in ("visual", "collision"):
            raise ValueError(f"colours must be 'visual' or 'collision', got {colours!r}")
        self.env = rs_env
        self.model: mujoco.MjModel = rs_env.sim.model._model
        self.data: mujoco.MjData = rs_env.sim.data._data
        m = self.model
        self.arms = [ArmRef(m, self.data, robot, arm) for robot in rs_env.robots for arm in robot.arms]
        self.n_arms = len(self.arms)
        if rs_env.action_dim != 7 * self.n_arms:
            raise RuntimeError(f"expected 7 action values per arm, robosuite has {rs_env.action_dim}")
        arena = rs_env.model.mujoco_arena
        self.table_body = m.body("table").id
        self.table_half_thickness = float(arena.table_half_size[2])
        self.table_top = np.asarray(arena.table_top_abs, dtype=np.float64)
        self.table = TableTilt(0.0, 0.0, np.eye(3), self.table_top.copy())
        self.split_render_groups(colours)
        lo, hi = np.array([-0.45, -0.45, -0.25]), np.array([0.45, 0.45, 0.6])
        self.workspace = [(self.table_top + lo, self.table_top + hi) for _ in range(self.n_arms)]
        self.recoveries = 0
        self._cmd_pos = np.zeros((self.n_arms, 3))
        self._cmd_rot = np.tile(np.eye(3), (self.n_arms, 1, 1))
        self.dt = 1.0 / rs_env.control_freq

    def _subtree(self, root: int) -> set[int]:
        m = self.model
        out = {root}
        for b in range(root + 1, m.nbody):
            if int(m.body_parentid[b]) in out:
                out.add(b)
        return out

    def split_render_groups(self, colours: str = "visual") -> None:
        """Move the geoms into the render groups of the module docstring ("What the cameras draw"); hide the table
        legs. ``colours="collision"`` (a scene variant): the cameras draw the objects' collision geoms instead of
        their visual ones, and the robot's collision meshes keep robosuite's colours (no recolouring)."""
        m = self.model
        robot = set().union(*(self._subtree(m.body(r.robot_model.root_body).id) for r in self.env.robots))
        arena = {0, self.table_body}
        for g in range(m.ngeom):
            b, group = int(m.geom_bodyid[g]), int(m.geom_group[g])
            if b in robot:
                m.geom_group[g] = 0 if group == 0 else 4 if group == 1 else _HIDDEN
            elif b in arena:
                m.geom_group[g] = 4 if group == 1 else _HIDDEN
                if m.geom(g).name.startswith("table_leg"):  # rotated with the top they would cut through the floor
                    m.geom_group[g] = _HIDDEN
            elif colours == "collision":
                m.geom_group[g] = 1 if group == 0 else 4 if group == 1 else _HIDDEN
            else:
                m.geom_group[g] = 1 if group == 1 else _HIDDEN
        if colours == "collision":
            return
        for b in robot:  # collision geoms coloured like the body's largest visual mesh
            geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b]
            visual = [g for g in geoms if m.geom_group[g] == 4]
            if not visual:
                continue
            size = [m.mesh_facenum[m.geom_dataid[g]] if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH else 0
                    for g in visual]
            v = visual[int(np.argmax(size))]
            rgba = m.mat_rgba[m.geom_matid[v]] if m.geom_matid[v] >= 0 else m.geom_rgba[v]
            for g in geoms:
                if m.geom_group[g] == 0:
                    m.geom_rgba[g] = rgba

    # ---- table and bodies --------------------------------------------------------------------------------------------
    def set_table(self, tilt: TableTilt) -> None:
        """Rotate the table body about the centre of its top to ``tilt`` (whose origin is that centre)."""
        self.table = tilt
        self.model.body_pos[self.table_body] = tilt.origin + tilt.R @ np.array([0.0, 0.0, -self.table_half_thickness])
        self.model.body_quat[self.table_body] = mj_mat_to_quat(tilt.R)

    def set_free_pose(self, joint: str, pos, R) -> None:
        """Set the pose of a free joint's body (world frame) and zero its velocity."""
        j = self.model.joint(joint).id
        qa, va = self.model.jnt_qposadr[j], self.model.jnt_dofadr[j]
        self.data.qpos[qa:qa + 3] = pos
        self.data.qpos[qa + 3:qa + 7] = mj_mat_to_quat(np.asarray(R))
        self.data.qvel[va:va + 6] = 0.0

    def body_pose(self, body: int | str) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation (3, 3) of a body (after the last forward pass)."""
        b = self.model.body(body).id if isinstance(body, str) else body
        return self.data.xpos[b].copy(), self.data.xmat[b].reshape(3, 3).copy()

    def forward(self) -> None:
        mujoco.mj_forward(self.model, self.data)

    def touching(self, geoms_a, geoms_b) -> bool:
        """Whether any active contact joins a geom of ``geoms_a`` and a geom of ``geoms_b`` (sets of ids)."""
        return touching(self.data, geoms_a, geoms_b)

    def finger_geoms(self, arm: int = 0) -> set[int]:
        """Ids of the colliding geoms of ``arm``'s fingers (pads and finger bodies): what a "let go" check tests."""
        m, ref = self.model, self.arms[arm]
        return {g for g in range(m.ngeom) if ref._in_finger(m, int(m.geom_bodyid[g]))
                and (m.geom_contype[g] or m.geom_conaffinity[g])}

    def grasping(self, arm: int, geoms) -> bool:
        """robosuite's ``_check_grasp``: a geom of each finger-pad group of ``arm`` touches ``geoms``."""
        return all(self.touching(p, geoms) for p in self.arms[arm].pad_geoms)

    # ---- grippers ----------------------------------------------------------------------------------------------------
    def site_to_tcp(self, arm: int, p_site: np.ndarray, R_site: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = self.arms[arm]
        return p_site + R_site @ a.p_site_tcp, R_site @ a.R_site_tcp

    def tcp_to_site(self, arm: int, p_tcp: np.ndarray, R_tcp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = self.arms[arm]
        R_site = R_tcp @ a.R_site_tcp.T
        return p_tcp - R_site @ a.p_site_tcp, R_site

    def ee_pose(self, arm: int) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (3,) and rotation (3, 3) of ``arm`` in the world."""
        s = self.arms[arm].site
        return self.site_to_tcp(arm, self.data.site_xpos[s].copy(), self.data.site_xmat[s].reshape(3, 3).copy())

    def finger_qpos(self, arm: int) -> np.ndarray:
        """Finger joint positions ``(q_1, q_2)`` (2,) in metres; the opening is ``q_1 - q_2``."""
        return self.data.qpos[self.arms[arm].finger_qadr].copy()

    def opening(self, arm: int) -> float:
        q = self.finger_qpos(arm)
        return float(q[0] - q[1])

    def open_fingers(self, arm: int) -> None:
        """Fingers fully open now, and robosuite's gripper command state at "open" (no closing transient)."""
        a = self.arms[arm]
        self.data.qpos[a.finger_qadr[0]] = a.finger_range[0].max()
        self.data.qpos[a.finger_qadr[1]] = a.finger_range[1].min()
        a.gripper.current_action = np.array([1.0, -1.0])

    # ---- start pose --------------------------------------------------------------------------------------------------
    def solve_joints(self, arm: int, p_tcp, R_tcp, q0=None, iters: int = 200, damping: float = 1e-3) -> np.ndarray:
        """Arm joint positions that put the TCP of ``arm`` at ``p_tcp``, ``R_tcp`` (damped least squares on a scratch
        copy of the state, from ``q0`` or robosuite's nominal joints of the robot, never the last episode's start, so an
        episode's start does not depend on the episodes before it); raises when it does not get within 0.1 mm and
        0.01 degrees."""
        a = self.arms[arm]
        m = self.model
        d = mujoco.MjData(m)
        d.qpos[:] = m.qpos0  # the scratch state a function of the model alone (the arm does not depend on the rest)
        d.qpos[a.joint_qadr] = a.nominal_q if q0 is None else q0
        p_site, R_site = self.tcp_to_site(arm, np.asarray(p_tcp, float), np.asarray(R_tcp, float))
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        for _ in range(iters):
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            e_p = p_site - d.site_xpos[a.site]
            e_r = matrix_to_axis_angle(R_site @ d.site_xmat[a.site].reshape(3, 3).T)
            if np.linalg.norm(e_p) < 1e-4 and np.linalg.norm(e_r) < 1.7e-4:
                return d.qpos[a.joint_qadr].copy()
            mujoco.mj_jacSite(m, d, jp, jr, a.site)
            J = np.concatenate([jp, jr])[:, a.joint_dof]
            e = np.concatenate([e_p, e_r])
            dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), e)
            d.qpos[a.joint_qadr] = np.clip(d.qpos[a.joint_qadr] + dq, a.joint_range[:, 0], a.joint_range[:, 1])
        raise RuntimeError(f"no joint solution for the TCP at {p_tcp}")

    def set_command_to_current(self) -> None:
        """The commanded TCP poses := the actual ones (after a reset)."""
        for i in range(self.n_arms):
            self._cmd_pos[i], self._cmd_rot[i] = self.ee_pose(i)

    # ---- control -----------------------------------------------------------------------------------------------------
    def control(self, pos: np.ndarray, rot: np.ndarray, grip: np.ndarray) -> None:
        """One control step: TCP targets ``pos (A, 3)``, ``rot (A, 3, 3)`` (proper rotations), commands ``grip (A,)``
        in [-1, 1] (see the module docstring)."""
        action = np.empty(7 * self.n_arms)
        for i in range(self.n_arms):
            lo, hi = self.workspace[i]
            dp = np.clip(pos[i], lo, hi) - self._cmd_pos[i]
            n = np.linalg.norm(dp)
            self._cmd_pos[i] = self._cmd_pos[i] + dp * min(1.0, MAX_LINEAR_SPEED * self.dt / max(n, 1e-12))
            w = matrix_to_axis_angle(self._cmd_rot[i].T @ rot[i])  # rotation vector in the commanded frame
            a = np.linalg.norm(w)
            w = w * min(1.0, MAX_ANGULAR_SPEED * self.dt / max(a, 1e-12))
            self._cmd_rot[i] = self._cmd_rot[i] @ axis_angle_to_matrix(w)
            p_site, R_site = self.tcp_to_site(i, self._cmd_pos[i], self._cmd_rot[i])
            action[7 * i:7 * i + 7] = np.concatenate([p_site, matrix_to_axis_angle(R_site), [float(grip[i])]])
        self.env.step(action)

    @property
    def command(self) -> tuple[np.ndarray, np.ndarray]:
        """The current commanded TCP poses: positions (A, 3), rotations (A, 3, 3)."""
        return self._cmd_pos.copy(), self._cmd_rot.copy()
