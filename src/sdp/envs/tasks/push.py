"""``push``: push the eraser out of the marked region (one arm), like the paper's Push_Eraser.

Region: a blue 22 x 22 cm mat, 6 mm thick (so that it survives the table removal of the point cloud), lying on the table
at a random offset (+-5 cm) and yaw. Eraser: 6 x 2.8 x 2.5 cm, 40 g, friction 0.8, uniformly inside the mat (centre at
least 4.5 cm from its edges) with a uniform yaw. Success: the eraser's centre is 2 cm or more outside the mat rectangle
(measured in the mat frame, in the table plane). Step limit 250 (12.5 s).

Expert: pushes with the closed fingers along one of the eraser's face normals, the one with the shortest way out of the
mat (sometimes the second shortest), from a pre-push pose above and behind the eraser.
"""

from __future__ import annotations

import numpy as np

from sdp.data.rotations import rot_z

from ..experts.base import Phase, PhaseExpert, down_rotation, speed_steps
from ..gripper import PAD_HALF_WIDTH, TIP_OFFSET
from .base import Task, TaskXML, sample_in_rect
from .objects import box_body, planar_yaw

__all__ = ["PushTask"]

MAT_HALF = 0.11  # metres
MAT_THICK = 0.006  # metres
ERASER = (0.03, 0.014, 0.0125)  # half sizes, metres
MARGIN = 0.02  # metres past the mat edge


def exit_distance(xy: np.ndarray, direction: np.ndarray, half: float = MAT_HALF) -> float:
    """Distance from ``xy`` (inside the square ``|x|, |y| <= half``) along unit ``direction`` to the square's boundary."""
    ts = [(np.sign(d) * half - c) / d for c, d in zip(xy, direction) if abs(d) > 1e-9]
    return float(min(t for t in ts if t >= 0))


class PushTask(Task):
    name = "push"
    n_arms = 1
    max_episode_steps = 250
    summary = "push the eraser out of the blue mat"
    success_text = "eraser centre >= 2 cm outside the mat rectangle (mat frame, table plane)"

    def xml(self) -> TaskXML:
        mat = (f'<body name="mat"><geom name="mat" type="box" size="{MAT_HALF} {MAT_HALF} {MAT_THICK / 2}" '
               f'pos="0 0 {MAT_THICK / 2}" rgba="0.2 0.35 0.75 1" friction="0.8 0.005 0.0001"/></body>')
        return TaskXML(table_children=mat,
                       objects=box_body("eraser", ERASER, 0.04, (0.92, 0.9, 0.82, 1), friction=(0.8, 0.005, 0.0001)))

    def bind(self, sim) -> None:
        self.eraser = sim.model.body("eraser").id
        self.mat = sim.model.body("mat").id

    def place(self, sim, rng) -> dict:
        mat_xy = sample_in_rect(rng, (0.05, 0.05), (0.03, 0.0))
        mat_yaw = rng.uniform(-np.pi, np.pi)
        sim.set_attached_pose("mat", [mat_xy[0], mat_xy[1], 0.0], rot_z(mat_yaw))
        self.mat_xy, self.mat_yaw = mat_xy, mat_yaw
        local = sample_in_rect(rng, (MAT_HALF - 0.045,) * 2)
        yaw = rng.uniform(-np.pi, np.pi)
        xy = mat_xy + rot_z(mat_yaw)[:2, :2] @ local
        self.place_free(sim, "eraser_free", xy, yaw, MAT_THICK + ERASER[2] + 0.001)
        return {"mat_xy": mat_xy.tolist(), "mat_yaw": float(mat_yaw), "object_xy": xy.tolist(), "object_yaw": float(yaw)}

    def in_mat(self, sim) -> np.ndarray:
        """Eraser centre in the mat frame, table plane (2,), metres."""
        p = sim.table.to_table(sim.data.xpos[self.eraser])[:2]
        return rot_z(self.mat_yaw)[:2, :2].T @ (p - self.mat_xy)

    def outside(self, sim) -> float:
        """How far (metres) the eraser centre is outside the mat rectangle (negative: inside)."""
        return float(np.max(np.abs(self.in_mat(sim))) - MAT_HALF)

    def success(self, sim) -> bool:
        return self.outside(sim) >= MARGIN

    def metrics(self, sim) -> dict:
        return {"outside": self.outside(sim)}

    def expert(self, sim, rng) -> PhaseExpert:
        tab = sim.table
        speed = rng.uniform(0.8, 1.25)
        R_obj = tab.R.T @ sim.data.xmat[self.eraser].reshape(3, 3)
        yaw = planar_yaw(R_obj)
        local = self.in_mat(sim)
        options = []
        for k in range(4):  # the eraser's four face normals, in the mat frame
            a = yaw + k * np.pi / 2
            d_tab = np.array([np.cos(a), np.sin(a)])
            d_mat = rot_z(self.mat_yaw)[:2, :2].T @ d_tab
            options.append((exit_distance(local, d_mat), a, ERASER[0] if k % 2 == 0 else ERASER[1]))
        options.sort()
        pick = options[1] if rng.random() < 0.25 and options[1][0] < options[0][0] + 0.04 else options[0]
        dist, a, half_along = pick
        d = np.array([np.cos(a), np.sin(a), 0.0])
        # the closed fingers push with their y faces (closing axis across the push direction)
        R = down_rotation(tab.R, a + np.pi / 2 + (np.pi if rng.random() < 0.5 else 0.0))
        h_tcp = MAT_THICK + rng.uniform(0.005, 0.01) + TIP_OFFSET  # fingertips 5-10 mm above the mat
        start_back = half_along + PAD_HALF_WIDTH + rng.uniform(0.015, 0.03)
        goal_out = MARGIN + half_along + rng.uniform(0.015, 0.03)  # the eraser centre this far past the edge
        seg = rng.uniform(0.018, 0.026)  # metres advanced per closed-loop push segment
        ref = {}  # the eraser centre (table frame) when the pre-push starts

        def behind(height: float):
            def target(s):
                c = ref.setdefault("c", tab.to_table(s.data.xpos[self.eraser]))
                return tab.to_world(np.array([c[0], c[1], height]) - start_back * d)[None], R[None]
            return target

        def push_segment(s):
            """Re-aimed every segment: pusher just behind the eraser's current centre on the push line, then ``seg`` further."""
            if self.outside(s) >= goal_out - half_along:
                return s.command
            c = tab.to_table(s.data.xpos[self.eraser])
            R_obj = tab.R.T @ s.data.xmat[self.eraser].reshape(3, 3)
            extent = float(np.abs(R_obj.T @ d) @ np.asarray(ERASER))  # half extent of the box along d
            p = np.array([c[0], c[1], h_tcp]) - (extent + PAD_HALF_WIDTH - 0.004 - seg) * d
            return tab.to_world(p)[None], R[None]

        n_seg = int(np.ceil((dist + goal_out + 0.03) / seg)) + 3
        steps = speed_steps(rng, seg / 0.08, speed)
        return PhaseExpert(sim, [
            Phase("prepush", behind(h_tcp + rng.uniform(0.06, 0.1)), speed_steps(rng, 1.6, speed), [1.0]),
            Phase("descend", behind(h_tcp), speed_steps(rng, 0.9, speed), [1.0]),
            *[Phase("push", push_segment, steps, [1.0], linear=True) for _ in range(n_seg)],
            Phase("retreat", lambda s: (s.command[0] + 0.08 * tab.normal, s.command[1]), speed_steps(rng, 0.8, speed), [1.0]),
        ])
