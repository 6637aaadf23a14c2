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

from ..success import touches_other
from ..tasks.base import sample_in_rect
from .tasks import RobosuiteTask, place_on_table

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


