"""``push``: push the eraser off the mat across its red edge, and leave it lying there (one arm), like Push_Eraser.

Region: a blue 22 x 22 cm mat, 6 mm thick (it survives the table removal of the point cloud), at a random offset
(+-5 cm) and yaw on the table. One edge is the goal edge, marked twice: a red band 3 cm wide along it on the mat's top
(colour, 7 mm above the table), and two red posts (1.6 cm wide, 3.5 cm tall) just beyond the edge's corners
(geometry, for policies that ignore colour). Eraser: 6 x 2.8 x 2.5 cm, 40 g, friction 0.8, uniformly inside the mat
(centre at least 4.5 cm from its edges) with a uniform yaw.

Mat frame: origin at the mat centre, ``x`` the outward normal of the red edge (the edge is ``x = 11 cm``), in the table
plane. Success (all at one step):

1. *across the red edge*: the whole eraser is past the red edge line (its point nearest the mat, along ``x``, at
   ``x >= 11.3 cm``), its centre at most 12 cm past the edge and between the edge's ends (``|y| <= 11 cm``);
2. *lying on the table*: the eraser touches the table top, its centre is at most 2 cm above the table plane (lying on a
   face, not standing on an end, not in the air) and it moves slower than 5 cm/s;
3. *let go*: no part of the gripper touches it.

Step limit 250 (12.5 s).

Expert: chooses an aim point past the red edge (within +-6 cm of the edge's middle), lowers the closed fingers behind
the eraser on the line from the aim point through the eraser's centre, against the face that line leaves the eraser
by, and pushes towards the aim point in short segments, each re-aimed through the eraser's current centre (so the
eraser translates and drifts are corrected) until the eraser is 0.8-2.5 cm past the edge; then backs off 1.5 cm and
lifts away.
"""

from __future__ import annotations

import numpy as np

from sdp.geometry.rotations import rot_z

from .base import Task, TaskXML, sample_in_rect
from .objects import box_body

__all__ = ["PushTask", "support", "ray_exit"]

MAT_HALF = 0.11  # metres
MAT_THICK = 0.006  # metres
BAND = 0.03  # metres, width of the red band along the goal edge
POST_R, POST_H = 0.008, 0.035  # metres, the red posts beyond the goal edge's corners
POST_XY = (MAT_HALF + 0.012, MAT_HALF + 0.045)  # metres, post centres at (x, +-y) in the mat frame, clear of the exits
ERASER = (0.03, 0.014, 0.0125)  # half sizes, metres
CLEAR = 0.003  # metres: the eraser's nearest point past the red edge line
ZONE = 0.12  # metres: the eraser centre at most this far past the red edge
MAX_HEIGHT = 0.02  # metres: the eraser centre above the table plane (lying on a face: 1.25 or 1.4 cm)
MAX_SPEED = 0.05  # m/s
RED = "0.85 0.12 0.1 1"


def support(R_table: np.ndarray, u: np.ndarray, half=ERASER) -> float:
    """Half extent (metres) of a box with half sizes ``half`` and rotation ``R_table`` (3, 3) along unit ``u`` (3,)."""
    return float(np.abs(np.asarray(R_table).T @ u) @ np.asarray(half))


def ray_exit(R_table: np.ndarray, u: np.ndarray, half=ERASER) -> tuple[float, int]:
    """Distance (metres) from a box's centre along unit ``u`` (3,) to its surface, and the axis (0-2) of the face it
    leaves by."""
    c = np.abs(np.asarray(R_table).T @ u)
    t = np.asarray(half) / np.maximum(c, 1e-12)
    k = int(np.argmin(t))
    return float(t[k]), k


class PushTask(Task):
    name = "push"
    n_arms = 1
    max_episode_steps = 250
    summary = "push the eraser off the blue mat across its red edge and leave it lying there"
    success_text = ("whole eraser past the red edge (centre <= 12 cm past it, between its ends), lying on the table "
                    "(centre <= 2 cm above it, touching it, < 5 cm/s), gripper not touching it")

    def xml(self) -> TaskXML:
        posts = "".join(f'<geom name="mat_post{k}" type="cylinder" size="{POST_R} {POST_H / 2}" '
                        f'pos="{POST_XY[0]} {s * POST_XY[1]} {POST_H / 2}" rgba="{RED}"/>'
                        for k, s in enumerate((1, -1)))
        mat = (f'<body name="mat"><geom name="mat" type="box" size="{MAT_HALF} {MAT_HALF} {MAT_THICK / 2}" '
               f'pos="0 0 {MAT_THICK / 2}" rgba="0.2 0.35 0.75 1" friction="0.8 0.005 0.0001"/>'
               f'<geom name="mat_band" class="visual" type="box" size="{BAND / 2} {MAT_HALF} 0.0005" '
               f'pos="{MAT_HALF - BAND / 2} 0 {MAT_THICK + 0.0005}" rgba="{RED}"/>{posts}</body>')
        return TaskXML(table_children=mat,
                       objects=box_body("eraser", ERASER, 0.04, (0.92, 0.9, 0.82, 1), friction=(0.8, 0.005, 0.0001)))

    def bind(self, sim) -> None:
        m = sim.model
        self.eraser = m.body("eraser").id
        self.eraser_geoms = sim.subtree_geoms("eraser")
        self.table_geoms = {m.geom("table_top").id}
        self.gripper_geoms = sim.gripper_geoms[0]
        j = m.joint("eraser_free").id
        self.eraser_vadr = int(m.jnt_dofadr[j])

    def place(self, sim, rng) -> dict:
        mat_xy = sample_in_rect(rng, (0.05, 0.05), (0.03, 0.0))
        mat_yaw = rng.uniform(-np.pi, np.pi)
        sim.set_attached_pose("mat", [mat_xy[0], mat_xy[1], 0.0], rot_z(mat_yaw))
        self.mat_xy, self.mat_yaw = mat_xy, mat_yaw
        self.mat_R = rot_z(mat_yaw)  # mat frame -> table frame
        local = sample_in_rect(rng, (MAT_HALF - 0.045,) * 2)
        yaw = rng.uniform(-np.pi, np.pi)
        xy = mat_xy + self.mat_R[:2, :2] @ local
        self.place_free(sim, "eraser_free", xy, yaw, MAT_THICK + ERASER[2] + 0.001)
        return {"mat_xy": mat_xy.tolist(), "mat_yaw": float(mat_yaw),
                "object_xy": xy.tolist(), "object_yaw": float(yaw)}

    # ---- geometry ----------------------------------------------------------------------------------------------------
    def eraser_table(self, sim) -> tuple[np.ndarray, np.ndarray]:
        """Eraser centre (3,) and rotation (3, 3) in the table frame (metres)."""
        tab = sim.table
        return tab.to_table(sim.data.xpos[self.eraser]), tab.R.T @ sim.data.xmat[self.eraser].reshape(3, 3)

    def in_mat(self, sim) -> np.ndarray:
        """Eraser centre in the mat frame, table plane (2,), metres (``x``: towards the red edge)."""
        p, _ = self.eraser_table(sim)
        return self.mat_R[:2, :2].T @ (p[:2] - self.mat_xy)

    def past_edge(self, sim) -> float:
        """How far (metres) the eraser's point nearest the mat is past the red edge line (negative: not all past it)."""
        _, R = self.eraser_table(sim)
        return float(self.in_mat(sim)[0] - support(R, self.mat_R[:, 0]) - MAT_HALF)

    def outside(self, sim) -> float:
        """How far (metres) the eraser centre is outside the mat rectangle, across any edge (negative: inside)."""
        return float(np.max(np.abs(self.in_mat(sim))) - MAT_HALF)

    def success(self, sim) -> bool:
        c = self.in_mat(sim)
        if c[0] > MAT_HALF + ZONE or abs(c[1]) > MAT_HALF or self.past_edge(sim) < CLEAR:
            return False
        p, _ = self.eraser_table(sim)
        v = sim.data.qvel[self.eraser_vadr:self.eraser_vadr + 3]  # free joint: linear velocity, world frame
        if p[2] > MAX_HEIGHT or float(np.linalg.norm(v)) > MAX_SPEED:
            return False
        return (sim.touching(self.eraser_geoms, self.table_geoms)
                and not sim.touching(self.eraser_geoms, self.gripper_geoms))

    def metrics(self, sim) -> dict:
        return {"outside": self.outside(sim), "past_edge": self.past_edge(sim)}

    def phases(self, sim) -> dict[str, bool]:
        return {"touched": sim.touching(self.eraser_geoms, self.gripper_geoms),
                "past_edge": self.past_edge(sim) >= CLEAR}




