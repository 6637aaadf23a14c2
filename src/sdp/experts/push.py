"""The scripted expert of ``push`` (:class:`~sdp.envs.tasks.push.PushTask`): an aim point past the red edge, then
closed-loop pushes of the eraser from behind with the fingers' side, re-aimed from the eraser's measured pose
(:class:`_PushPlan`).

``expert(task, sim, rng)`` plans it in the table frame for the current episode (:func:`sdp.experts.make_expert`).
"""

from __future__ import annotations

import numpy as np

from sdp.envs.gripper import PAD_HALF_WIDTH, TIP_OFFSET
from sdp.envs.tasks.push import MAT_HALF, MAT_THICK, PushTask, support
from sdp.experts.base import Phase, PhaseExpert, down_rotation, speed_steps


# ---- expert ------------------------------------------------------------------------------------------------------
def expert(task, sim, rng) -> PhaseExpert:
    speed = rng.uniform(0.8, 1.25)
    c0, R0 = task.eraser_table(sim)
    plan = _PushPlan.draw(task, sim.table, _expert_aim(task, sim, rng, c0, R0), rng)
    return PhaseExpert(sim, plan.phases(rng, speed, c0))


def _expert_aim(task, sim, rng, c0: np.ndarray, R0: np.ndarray) -> np.ndarray:
    """The expert's aim point (3,), table frame, in the table plane: 6 cm past the red edge, at the eraser's place
    along the edge +-4 cm, within +-6 cm of the edge's middle; moved to an end of that range when pushing towards
    it would push the eraser (centre ``c0``, rotation ``R0``) end on (within 30 degrees of its long axis)."""
    y_aim = float(np.clip(task.in_mat(sim)[1] + rng.uniform(-0.04, 0.04), -0.06, 0.06))
    long_axis = R0[:, 0]

    def aim_xy(y: float) -> np.ndarray:
        return task.mat_xy + task.mat_R[:2, :2] @ np.array([MAT_HALF + 0.06, y])  # table frame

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
