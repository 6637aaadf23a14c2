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

from ..experts.base import Phase, PhaseExpert, down_rotation, speed_steps
from ..gripper import PAD_HALF_WIDTH, TIP_OFFSET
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

    # ---- expert ------------------------------------------------------------------------------------------------------
    def expert(self, sim, rng) -> PhaseExpert:
        speed = rng.uniform(0.8, 1.25)
        c0, R0 = self.eraser_table(sim)
        plan = _PushPlan.draw(self, sim.table, self._expert_aim(sim, rng, c0, R0), rng)
        return PhaseExpert(sim, plan.phases(rng, speed, c0))

    def _expert_aim(self, sim, rng, c0: np.ndarray, R0: np.ndarray) -> np.ndarray:
        """The expert's aim point (3,), table frame, in the table plane: 6 cm past the red edge, at the eraser's place
        along the edge +-4 cm, within +-6 cm of the edge's middle; moved to an end of that range when pushing towards
        it would push the eraser (centre ``c0``, rotation ``R0``) end on (within 30 degrees of its long axis)."""
        y_aim = float(np.clip(self.in_mat(sim)[1] + rng.uniform(-0.04, 0.04), -0.06, 0.06))
        long_axis = R0[:, 0]

        def aim_xy(y: float) -> np.ndarray:
            return self.mat_xy + self.mat_R[:2, :2] @ np.array([MAT_HALF + 0.06, y])  # table frame

        def end_on(y: float) -> float:
            d = aim_xy(y) - c0[:2]
            return abs(d @ long_axis[:2]) / np.linalg.norm(d)  # cos of the angle between the push and the long axis

        if end_on(y_aim) > np.cos(np.deg2rad(30.0)):  # the eraser points at the aim: push it a little sideways instead
            y_aim = min((-0.06, 0.06), key=end_on)
        return np.append(aim_xy(y_aim), 0.0)


class _PushPlan:
    """One push demonstration: its aim point and drawn sizes, and the closed-loop targets and checks of its phases.

    Targets and checks read the simulation when a phase starts. ``d`` is the current push direction (3,), table
    frame (``None`` before the first approach); ``fixed`` keeps it for the descent that follows an approach; ``redo``
    says the pusher has left the push line and must come round again.
    """

    def __init__(self, task: PushTask, tab, aim: np.ndarray, flip: float, h_tcp: float, back_gap: float, gap: float,
                 seg: float, up: float):
        self.task, self.tab, self.aim, self.flip = task, tab, aim, flip
        self.h_tcp, self.back_gap, self.gap, self.seg, self.up = h_tcp, back_gap, gap, seg, up
        self.d: np.ndarray | None = None
        self.fixed = False
        self.redo = False

    @classmethod
    def draw(cls, task: PushTask, tab, aim: np.ndarray, rng) -> _PushPlan:
        """The plan towards ``aim`` with its sizes drawn from ``rng`` (in this order: finger flip, push height, back
        gap, goal gap past the edge, segment length, re-approach lift)."""
        flip = np.pi if rng.random() < 0.5 else 0.0
        h_tcp = MAT_THICK + rng.uniform(0.005, 0.01) + TIP_OFFSET  # fingertips 5-10 mm above the mat
        back_gap = rng.uniform(0.012, 0.025)  # pusher clearance behind the eraser when it comes down
        gap = rng.uniform(0.008, 0.025)  # the eraser this far past the red edge
        seg = rng.uniform(0.018, 0.026)  # metres advanced per closed-loop push segment
        up = rng.uniform(0.03, 0.05)  # lift of a re-approach
        return cls(task, tab, aim, flip, h_tcp, back_gap, gap, seg, up)

    def push_dir(self, c: np.ndarray) -> np.ndarray:
        """Unit push direction (3,), table frame: towards the aim point; kept once the eraser nears the edge."""
        t = self.task
        if self.d is not None and t.mat_R[:2, 0] @ (c[:2] - t.mat_xy) > MAT_HALF - 0.02:
            return self.d
        d = self.aim - np.array([c[0], c[1], 0.0])
        return d / np.linalg.norm(d)

    def pusher(self, d: np.ndarray) -> np.ndarray:
        """Closed fingers pushing with a y face square to ``d`` (table frame): the closing axis across ``d``."""
        return down_rotation(self.tab.R, float(np.arctan2(d[1], d[0])) + np.pi / 2 + self.flip)

    def behind(self, height: float):
        """Above or at the start of a push: ``back_gap`` behind the eraser on the line to the aim point."""
        def target(s):
            c, R_obj = self.task.eraser_table(s)
            d = self.d if self.d is not None and self.fixed else self.push_dir(c)
            self.d, self.fixed = d, True
            p = np.array([c[0], c[1], height]) - (support(R_obj, d) + 0.016 + self.back_gap) * d
            return self.tab.to_world(p)[None], self.pusher(d)[None]
        return target

    def pushed(self, s) -> bool:
        return self.task.past_edge(s) >= self.gap

    def on_line(self, s) -> bool:
        """Skip the re-approach: pushed, or the pusher is behind the eraser on its push line and the line has not
        turned."""
        if self.pushed(s):
            self.redo = False
            return True
        c, R_obj = self.task.eraser_table(s)
        d = self.push_dir(c)
        rel = self.tab.to_table(s.ee_pose(0)[0])[:2] - c[:2]
        along, across = rel @ d[:2], abs(rel @ np.array([-d[1], d[0]]))
        ok = along < -support(R_obj, d) and across < 0.015 and d @ self.d > np.cos(np.deg2rad(35.0))
        self.redo = not ok
        self.fixed = False
        return ok

    def no_redo(self, s) -> bool:
        return not self.redo

    def push_segment(self, s):
        """Re-aimed every segment: the pusher on the line from the aim point through the eraser's centre, ``seg`` past
        the contact."""
        c, R_obj = self.task.eraser_table(s)
        d = self.d = self.push_dir(c)
        p = np.array([c[0], c[1], self.h_tcp]) - (support(R_obj, d) + PAD_HALF_WIDTH - 0.004 - self.seg) * d
        return self.tab.to_world(p)[None], self.pusher(d)[None]

    def backoff(self, s):
        p, _ = s.ee_pose(0)
        return (p - 0.015 * (self.tab.R @ self.d))[None], s.command[1]

    def lift(self, s):
        p, R = s.command
        return p + self.up * self.tab.normal, R

    def retreat(self, s):
        return s.command[0] + 0.08 * self.tab.normal, s.command[1]

    def phases(self, rng, speed: float, c0: np.ndarray) -> list[Phase]:
        """The expert's phases for an eraser starting at ``c0`` (3,), table frame, their durations drawn from ``rng``
        at speed factor ``speed``: approach above and behind the eraser, descend, then push segments (each after an
        optional lift, re-approach and descent when the pusher has left the push line) until pushed, back off, retreat.
        """
        travel = np.linalg.norm(self.aim[:2] - c0[:2]) + 0.02
        n_seg = int(np.ceil(travel / self.seg)) + 8  # generous: the segments stop once pushed
        steps = speed_steps(rng, self.seg / 0.08, speed)
        h_tcp, up = self.h_tcp, self.up
        redo = [Phase("lift", self.lift, speed_steps(rng, 0.4, speed), [1.0], skip=self.on_line),
                Phase("reapproach", self.behind(h_tcp + up), speed_steps(rng, 0.8, speed), [1.0], skip=self.no_redo),
                Phase("descend", self.behind(h_tcp), speed_steps(rng, 0.5, speed), [1.0], skip=self.no_redo)]
        push = [ph for _ in range(n_seg)
                for ph in (*redo, Phase("push", self.push_segment, steps, [1.0], linear=True, skip=self.pushed))]
        return [
            Phase("prepush", self.behind(h_tcp + rng.uniform(0.06, 0.1)), speed_steps(rng, 1.6, speed), [1.0]),
            Phase("descend", self.behind(h_tcp), speed_steps(rng, 0.9, speed), [1.0]),
            *push,
            Phase("backoff", self.backoff, speed_steps(rng, 0.4, speed), [1.0]),
            Phase("retreat", self.retreat, speed_steps(rng, 0.8, speed), [1.0]),
        ]
