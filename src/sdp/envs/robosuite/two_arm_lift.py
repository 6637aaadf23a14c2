"""``rs-two-arm-lift``: robosuite's TwoArmLift (two Pandas lift a pot by its two handles) on the tilted table.

Robots: robosuite's ``env_configuration="parallel"``: both robots at ``x = -0.56`` (where the single Panda of
``rs-lift`` stands), robot 0 at ``y = -0.25``, robot 1 at ``y = +0.25``, facing ``+x``; arm 0 of the observations and
actions is robot 0 (the embedded bimanual convention: arm 0 at ``-y``). Each handle bar is then about 56 cm in front
of its robot and the grasp closes along the robot's own ``y``, the Panda's natural top-down grasp. In robosuite's
"opposed" layout (the robots at ``y = -+0.56``, facing each other) a handle is only 40 cm from its robot and 0-15 cm
above its base: at tilt 30 the arm on the low side folded onto its joint limits (wrist and elbow; 1 of seeds 0-19
failed so, with an earlier expert that turned the wrist on the way to the pre-grasp pose; the parallel layout with
the present expert: seeds 0-50 all succeeded in screening).

Pot: robosuite's ``PotWithHandlesObject`` (a 14 cm cube box without a lid, 1.2 kg, a hollow handle 9 cm out on either
side, its 2 cm thick bar 12-14 cm above the pot's bottom); handle 0 (green, the pot's ``+y``) faces robot 0.
"""

from __future__ import annotations

import numpy as np

from sdp.geometry.rotations import planar_yaw

from ..experts.base import Phase, PhaseExpert, down_rotation, speed_steps
from ..experts.primitives import hold_phase
from ..success import touches_other
from ..tasks.base import sample_in_rect
from .tasks import SETTLE_BEFORE_CLOSE, RobosuiteTask, place_on_table

__all__ = ["RsTwoArmLiftTask"]


class RsTwoArmLiftTask(RobosuiteTask):
    """``rs-two-arm-lift``: robosuite's TwoArmLift on the tilted table.

    Placement (table frame, from the episode's stream; robosuite's sampler is overridden): the pot centre uniform in a
    6 x 6 cm square around the table centre (as robosuite's), its yaw ``pi + u`` with ``u`` uniform in
    ``+-YAW_RANGE`` = 30 degrees, so that handle 0 always faces robot 0. robosuite draws ``+-60`` degrees; the half
    range keeps each handle bar within 8 cm (along ``x``) of straight in front of its robot and the grasp within 30
    degrees of the Panda's natural one (the wider range was not tried).

    Success (tilt-aware): the pot's bottom more than ``LIFT`` = 10 cm above the table plane, along its normal, and the
    pot's axis within ``MAX_TILT`` = 30 degrees of the table normal. robosuite's ``_check_success`` compares the *world
    height* of the pot centre less 7 cm with the world height of the flat top plus 10 cm, and its 30 degree condition
    (in the reward only, not in ``_check_success``) compares the pot's axis with world ``z``. On a tilted table both
    are wrong: a pot resting 25 cm uphill on a 30 degree table is "lifted" by height before anything moved, a pot lifted
    over the downhill half is missed, and a pot carried level with the tilted table top is 30 degrees off world ``z``.
    Here the bottom point (the centre less 7 cm along the pot's own axis) is measured along the table normal and the
    pot's axis against the table normal. Step limit 300 (15 s).
    """

    name = "rs-two-arm-lift"
    home_offsets = ((-0.05, -0.18, 0.28), (-0.05, 0.18, 0.28))  # robot 0 at -y, robot 1 at +y (flat-top centre, world)
    CONFIGURATION = "parallel"
    LIFT = 0.10  # metres of the pot's bottom above the table plane (robosuite's threshold)
    MAX_TILT = np.deg2rad(30.0)  # the pot's axis against the table normal (robosuite's reward: against world z)
    HALF_RANGE = (0.03, 0.03)  # metres, half extents of the placement square (robosuite's)
    YAW_RANGE = np.deg2rad(30.0)  # half range of the yaw about pi (robosuite: 60 degrees)

    def make_kwargs(self) -> dict:
        return {"env_name": self.spec.robosuite_env, "robots": ["Panda", "Panda"],
                "env_configuration": self.CONFIGURATION}

    def bind(self, sim) -> None:
        env = sim.env
        pot = env.pot
        self.pot = int(env.pot_body_id)
        self.pot_joint = pot.joints[0]
        self.half = float(pot.body_half_size[2])  # centre to bottom, along the pot's axis
        # the handle bars (the centre geom of each hollow handle): the grasp points
        self.bars = [sim.model.geom(f"{pot.naming_prefix}handle{i}_c").id for i in range(2)]
        self.pot_geoms = {sim.model.geom(g).id for g in pot.contact_geoms}

    def place(self, sim, rng, forced: dict | None = None) -> dict:
        xy = sample_in_rect(rng, self.HALF_RANGE)
        yaw = np.pi + rng.uniform(-self.YAW_RANGE, self.YAW_RANGE)
        return place_on_table(sim, self.pot_joint, self.half, xy, yaw, forced)

    def bottom_height(self, sim) -> float:
        """Height (metres) of the pot's bottom centre above the table plane, along its normal."""
        R = sim.data.xmat[self.pot].reshape(3, 3)
        return float(sim.table.to_table(sim.data.xpos[self.pot] - self.half * R[:, 2])[2])

    def pot_tilt(self, sim) -> float:
        """Angle (radians) between the pot's axis and the table normal."""
        z = sim.data.xmat[self.pot].reshape(3, 3)[:, 2]
        return float(np.arccos(np.clip(z @ sim.table.normal, -1.0, 1.0)))

    def success(self, sim) -> bool:
        return self.bottom_height(sim) > self.LIFT and self.pot_tilt(sim) < self.MAX_TILT

    def supported(self, sim) -> bool:
        return touches_other(sim.data, self.pot_geoms)

    def phases(self, sim) -> dict[str, bool]:
        return {"grasped": any(sim.grasping(a, self.pot_geoms) for a in range(2)),
                "lifted": self.bottom_height(sim) > self.LIFT}

    def metrics(self, sim) -> dict:
        return {"lift_height": self.bottom_height(sim), "pot_tilt_deg": float(np.rad2deg(self.pot_tilt(sim)))}

    @staticmethod
    def _grasp_rotation(sim, arm: int, p: np.ndarray, yaw: float) -> np.ndarray:
        """The top-down TCP rotation closing along ``yaw`` or ``yaw + pi`` (table frame) at ``p`` whose joint solution
        (from the arm's current joints) has the larger margin to the joint limits."""
        a = sim.arms[arm]
        best, best_margin = None, -np.inf
        for y in (yaw, yaw + np.pi):
            R = down_rotation(sim.table.R, y)
            try:
                q = sim.solve_joints(arm, p, R, q0=sim.data.qpos[a.joint_qadr].copy())
            except RuntimeError:
                continue
            margin = float(np.min(np.minimum(q - a.joint_range[:, 0], a.joint_range[:, 1] - q)))
            if margin > best_margin:
                best, best_margin = R, margin
        return down_rotation(sim.table.R, yaw) if best is None else best

    def expert(self, sim, rng) -> PhaseExpert:
        """Both arms at once: turn in place to the grasp rotation (closing across the bar, pointing into the table);
        move above the handle bar (7-11 cm along the table normal); descend until the TCP is at the bar's height;
        settle; close; lift both 13-16 cm along the normal together; hold. Of the bar's two closing directions each
        arm takes the one whose joint solution keeps farther from the joint limits. The plan is made from the pot's
        pose when the expert is made (after the reset)."""
        tab = sim.table
        speed = rng.uniform(0.8, 1.25)
        pre_h = rng.uniform(0.07, 0.11)
        pre_off = [np.append(rng.uniform(-0.01, 0.01, size=2), 0.0) for _ in range(2)]
        along = rng.uniform(-0.005, 0.005, size=2)  # grasp point along each bar (the fingers fit +-2.5 cm)
        grasp_dz = rng.uniform(-0.008, 0.0)
        lift = rng.uniform(0.13, 0.16)
        yaw = planar_yaw(tab.R.T @ sim.data.xmat[self.pot].reshape(3, 3))
        bars, rots = [], []
        for i in range(2):
            c = tab.to_table(sim.data.geom_xpos[self.bars[i]])
            bar_dir = tab.R.T @ sim.data.geom_xmat[self.bars[i]].reshape(3, 3)[:, 0]
            bars.append(c + along[i] * np.append(bar_dir[:2], 0.0))
            rots.append(self._grasp_rotation(sim, i, tab.to_world(bars[i] + [0.0, 0.0, pre_h]), yaw + np.pi / 2))
        rots = np.stack(rots)

        def grasp_poses(height: float, offsets=((0.0, 0.0, 0.0),) * 2):
            p = np.stack([tab.to_world(bars[i] + [0.0, 0.0, height] + offsets[i]) for i in range(2)])
            return lambda s: (p, rots)

        def up(s):
            p, R = s.command
            return p + lift * tab.normal, R

        return PhaseExpert(sim, [
            Phase("turn", lambda s: (s.command[0], rots), speed_steps(rng, 0.8, speed), [-1.0, -1.0]),
            Phase("pregrasp", grasp_poses(pre_h, pre_off), speed_steps(rng, 1.6, speed), [-1.0, -1.0]),
            Phase("descend", grasp_poses(grasp_dz), speed_steps(rng, 1.2, speed), [-1.0, -1.0]),
            hold_phase(rng, SETTLE_BEFORE_CLOSE, [-1.0, -1.0], "settle"),
            Phase("close", grasp_poses(grasp_dz), speed_steps(rng, 0.5, 1.0), [1.0, 1.0]),
            Phase("lift", up, speed_steps(rng, 1.8, speed), [1.0, 1.0]),
            hold_phase(rng, 1.0, [1.0, 1.0]),
        ])
