"""A thin layer over one MuJoCo model and data: ids, poses, the table pose, grippers, contacts, and the arm controller.

Everything is in the world frame, metres and radians. Rotations are (3, 3) matrices whose columns are the body axes.

Arm control (one control step of :meth:`Sim.control`, 25 physics steps at 2 ms): the commanded TCP pose moves from the
previous command towards the new one at most ``MAX_LINEAR_SPEED`` and ``MAX_ANGULAR_SPEED``, interpolated over the
control step; the mocap body that the gripper is welded to follows the command but is kept within
``MAX_TRACKING_OFFSET`` (and ``MAX_TRACKING_ANGLE``) of the gripper's actual pose, so that pushing into the table or an
object gives a bounded force (an impedance-controlled arm) instead of an explosion.
"""

from __future__ import annotations

import mujoco
import numpy as np

from sdp.geometry.rotations import matrix_to_wxyz

from .gripper import MAX_OPENING, command_to_opening
from .scene import CONTROL_HZ, PHYSICS_DT
from .success import touching
from .tilt import TableTilt

__all__ = ["Sim", "MAX_LINEAR_SPEED", "MAX_ANGULAR_SPEED"]

MAX_LINEAR_SPEED = 0.6  # m/s of the commanded TCP
MAX_ANGULAR_SPEED = 3.0  # rad/s of the commanded TCP
MAX_TRACKING_OFFSET = 0.03  # m between the mocap target and the gripper
MAX_TRACKING_ANGLE = 0.35  # rad between the mocap target and the gripper
_INTERP_CHUNKS = 5  # mocap updates per control step


def mj_mat_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) -> unit quaternion (w, x, y, z), MuJoCo's C routine (fast for single rotations)."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(9))
    return q


def mj_quat_to_mat(q: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) -> rotation matrix (3, 3), MuJoCo's C routine."""
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(q, dtype=np.float64))
    return R.reshape(3, 3)


def _log(q_from: np.ndarray, q_to: np.ndarray) -> np.ndarray:
    """Rotation vector ``w`` (3,), radians, in the frame of ``q_from``, with ``q_from * exp(w) = q_to``."""
    w = np.empty(3)
    mujoco.mju_subQuat(w, np.asarray(q_to, dtype=np.float64), np.asarray(q_from, dtype=np.float64))
    return w


def _exp_mul(q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``q * exp(w)`` for a rotation vector ``w`` (3,) in the frame of ``q`` (w, x, y, z)."""
    angle = float(np.linalg.norm(w))
    if angle < 1e-12:
        return np.array(q, dtype=np.float64)
    dq, out = np.empty(4), np.empty(4)
    mujoco.mju_axisAngle2Quat(dq, np.asarray(w, dtype=np.float64) / angle, angle)
    mujoco.mju_mulQuat(out, np.asarray(q, dtype=np.float64), dq)
    return out


class Sim:
    """One scene: ``model``, ``data``, the current :class:`~sdp.envs.tilt.TableTilt`, and ``n_arms`` grippers."""

    def __init__(self, xml: str, n_arms: int):
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        self.n_arms = n_arms
        m = self.model
        self.substeps = int(round(1.0 / (CONTROL_HZ * PHYSICS_DT)))
        self.table_body = m.body("table").id
        self.gripper_body = [m.body(f"gripper{i}").id for i in range(n_arms)]
        self.mocap = [int(m.body_mocapid[m.body(f"mocap{i}").id]) for i in range(n_arms)]
        self.free_qadr = [int(m.jnt_qposadr[m.joint(f"gripper{i}_free").id]) for i in range(n_arms)]
        self.free_vadr = [int(m.jnt_dofadr[m.joint(f"gripper{i}_free").id]) for i in range(n_arms)]
        self.finger_qadr = [(int(m.jnt_qposadr[m.joint(f"g{i}_a").id]), int(m.jnt_qposadr[m.joint(f"g{i}_b").id]))
                            for i in range(n_arms)]
        self.finger_act = [(m.actuator(f"g{i}_a").id, m.actuator(f"g{i}_b").id) for i in range(n_arms)]
        self.pad_geoms = [(m.geom(f"g{i}_pad_a").id, m.geom(f"g{i}_pad_b").id) for i in range(n_arms)]
        self.gripper_geoms = [self.subtree_geoms(f"gripper{i}") for i in range(n_arms)]
        self.table = TableTilt(0.0, 0.0, np.eye(3), np.zeros(3))
        self.workspace = [(np.full(3, -np.inf), np.full(3, np.inf)) for _ in range(n_arms)]
        gripper_free = {m.joint(f"gripper{i}_free").id for i in range(n_arms)}
        self._object_qadr = [int(m.jnt_qposadr[j]) for j in range(m.njnt)
                             if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE and j not in gripper_free]
        self._state_spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self._state = np.empty(mujoco.mj_stateSize(m, self._state_spec))
        self.recoveries = 0  # physics steps re-run after a MuJoCo collision error (see _step)
        self._cmd_pos = np.zeros((n_arms, 3))
        self._cmd_rot = np.tile(np.eye(3), (n_arms, 1, 1))

    # ---- ids and poses -----------------------------------------------------------------------------------------------
    def subtree_geoms(self, body: str) -> set[int]:
        """Ids of all geoms of ``body`` and its descendants."""
        m = self.model
        root = m.body(body).id
        bodies = {b for b in range(m.nbody) if self._is_descendant(b, root)}
        return {g for g in range(m.ngeom) if m.geom_bodyid[g] in bodies}

    def _is_descendant(self, b: int, root: int) -> bool:
        while b != 0:
            if b == root:
                return True
            b = self.model.body_parentid[b]
        return root == 0

    def body_pose(self, body: int | str) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation (3, 3) of a body (after the last forward pass)."""
        b = self.model.body(body).id if isinstance(body, str) else body
        return self.data.xpos[b].copy(), self.data.xmat[b].reshape(3, 3).copy()

    def set_free_pose(self, joint: str, pos, R) -> None:
        """Set the pose of a free joint's body (world frame) and zero its velocity."""
        j = self.model.joint(joint).id
        qa, va = self.model.jnt_qposadr[j], self.model.jnt_dofadr[j]
        self.data.qpos[qa:qa + 3] = pos
        self.data.qpos[qa + 3:qa + 7] = matrix_to_wxyz(np.asarray(R))
        self.data.qvel[va:va + 6] = 0.0

    def set_table(self, tilt: TableTilt) -> None:
        """Move the (static) table body, and everything attached to it, to ``tilt``."""
        self.table = tilt
        self.model.body_pos[self.table_body] = tilt.origin
        self.model.body_quat[self.table_body] = matrix_to_wxyz(tilt.R)

    def set_attached_pose(self, body: str, pos_table, R_table) -> None:
        """Pose of a static body attached to the table, in the table frame."""
        b = self.model.body(body).id
        self.model.body_pos[b] = pos_table
        self.model.body_quat[b] = matrix_to_wxyz(np.asarray(R_table))

    def forward(self) -> None:
        mujoco.mj_forward(self.model, self.data)

    # ---- grippers ----------------------------------------------------------------------------------------------------
    def ee_pose(self, arm: int) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (3,) and rotation (3, 3) of ``arm`` in the world."""
        return self.body_pose(self.gripper_body[arm])

    def finger_qpos(self, arm: int) -> np.ndarray:
        """Finger joint positions ``(q_a, q_b)`` (2,) in metres; the opening is ``q_a - q_b``."""
        a, b = self.finger_qadr[arm]
        return np.array([self.data.qpos[a], self.data.qpos[b]])

    def opening(self, arm: int) -> float:
        """Distance between the finger pads in metres."""
        q = self.finger_qpos(arm)
        return float(q[0] - q[1])

    def reset_arm(self, arm: int, pos, R, opening: float = MAX_OPENING) -> None:
        """Place gripper ``arm`` (and its mocap target and command) at ``pos``, ``R`` with the fingers at
        ``opening``."""
        R = np.asarray(R, dtype=np.float64)
        qa, va = self.free_qadr[arm], self.free_vadr[arm]
        self.data.qpos[qa:qa + 3] = pos
        self.data.qpos[qa + 3:qa + 7] = matrix_to_wxyz(R)
        self.data.qvel[va:va + 6] = 0.0
        self.data.mocap_pos[self.mocap[arm]] = pos
        self.data.mocap_quat[self.mocap[arm]] = matrix_to_wxyz(R)
        a, b = self.finger_qadr[arm]
        self.data.qpos[a], self.data.qpos[b] = opening / 2, -opening / 2
        ia, ib = self.finger_act[arm]
        self.data.ctrl[ia], self.data.ctrl[ib] = opening / 2, -opening / 2
        self._cmd_pos[arm], self._cmd_rot[arm] = pos, R

    def touching(self, geoms_a, geoms_b) -> bool:
        """Whether any active contact joins a geom of ``geoms_a`` and a geom of ``geoms_b`` (sets of ids)."""
        return touching(self.data, geoms_a, geoms_b)

    def grasping(self, arm: int, geoms) -> bool:
        """Both finger pads of ``arm`` touch ``geoms``."""
        a, b = self.pad_geoms[arm]
        return self.touching({a}, geoms) and self.touching({b}, geoms)

    # ---- control -----------------------------------------------------------------------------------------------------
    def control(self, pos: np.ndarray, rot: np.ndarray, grip: np.ndarray) -> None:
        """One control step: TCP targets ``pos (A, 3)``, ``rot (A, 3, 3)`` (proper rotations), commands ``grip (A,)``
        in [-1, 1]."""
        dt = 1.0 / CONTROL_HZ
        start_p = self._cmd_pos.copy()
        start_q = [mj_mat_to_quat(self._cmd_rot[i]) for i in range(self.n_arms)]
        step_p, step_w = np.zeros((self.n_arms, 3)), np.zeros((self.n_arms, 3))
        for i in range(self.n_arms):
            lo, hi = self.workspace[i]
            dp = np.clip(pos[i], lo, hi) - start_p[i]
            n = np.linalg.norm(dp)
            step_p[i] = dp * min(1.0, MAX_LINEAR_SPEED * dt / max(n, 1e-12))
            w = _log(start_q[i], mj_mat_to_quat(rot[i]))  # rotation vector in the commanded frame
            a = np.linalg.norm(w)
            step_w[i] = w * min(1.0, MAX_ANGULAR_SPEED * dt / max(a, 1e-12))
            width = command_to_opening(grip[i]) / 2
            ia, ib = self.finger_act[i]
            self.data.ctrl[ia], self.data.ctrl[ib] = width, -width
        per_chunk = self.substeps // _INTERP_CHUNKS
        for k in range(1, _INTERP_CHUNKS + 1):
            s = k / _INTERP_CHUNKS
            for i in range(self.n_arms):
                p_cmd = start_p[i] + s * step_p[i]
                q_cmd = _exp_mul(start_q[i], s * step_w[i])
                self._cmd_pos[i] = p_cmd
                self._set_mocap(i, p_cmd, q_cmd)
                if k == _INTERP_CHUNKS:
                    self._cmd_rot[i] = mj_quat_to_mat(q_cmd)
            self._step(per_chunk)
        rest = self.substeps - per_chunk * _INTERP_CHUNKS
        if rest:
            self._step(rest)

    def _step(self, n: int) -> None:
        """``n`` physics steps, recovering from MuJoCo's rare box-box collision error.

        MuJoCo 3.9's box-box collider can report more contacts than it may
        (``mj_narrowphase: collision function returned 9 contacts ...``), a fatal error, for nearly coplanar resting
        boxes (seen once in some ten thousand stacking steps). The state is then restored, the free objects are shifted
        by a few micrometres (deterministically, each by a different amount) and the steps are run again.
        """
        m, d = self.model, self.data
        mujoco.mj_getState(m, d, self._state, self._state_spec)
        for attempt in range(1, 6):
            try:
                mujoco.mj_step(m, d, nstep=n)
                return
            except mujoco.FatalError:
                self.recoveries += 1
                mujoco.mj_resetData(m, d)  # frees the arena the failed step left allocated
                mujoco.mj_setState(m, d, self._state, self._state_spec)
                for k, a in enumerate(self._object_qadr):  # a different shift per object changes their relative pose
                    d.qpos[a] += 1e-5 * attempt * (-1) ** k
                    d.qpos[a + 2] += 2e-5 * attempt * (k + 1)
        mujoco.mj_step(m, d, nstep=n)

    def _set_mocap(self, arm: int, p_cmd: np.ndarray, q_cmd: np.ndarray) -> None:
        """Mocap target = command (position, quaternion w x y z), kept within the tracking limits of the actual pose."""
        b = self.gripper_body[arm]
        p_act, q_act = self.data.xpos[b], self.data.xquat[b]
        off = p_cmd - p_act
        n = np.linalg.norm(off)
        if n > MAX_TRACKING_OFFSET:
            off *= MAX_TRACKING_OFFSET / n
        w = _log(q_act, q_cmd)
        a = np.linalg.norm(w)
        if a > MAX_TRACKING_ANGLE:
            w *= MAX_TRACKING_ANGLE / a
        self.data.mocap_pos[self.mocap[arm]] = p_act + off
        self.data.mocap_quat[self.mocap[arm]] = _exp_mul(q_act, w)

    @property
    def command(self) -> tuple[np.ndarray, np.ndarray]:
        """The current commanded TCP poses: positions (A, 3), rotations (A, 3, 3)."""
        return self._cmd_pos.copy(), self._cmd_rot.copy()
