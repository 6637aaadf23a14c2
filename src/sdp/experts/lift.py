"""The scripted expert of ``lift`` (:class:`~sdp.envs.tasks.lift.LiftTask`): a top-down grasp of the block at one of its
four sides' yaws, then a lift 15-20 cm along the table normal.

``expert(task, sim, rng)`` plans it in the table frame for the current episode (:func:`sdp.experts.make_expert`).
"""

from __future__ import annotations

from sdp.envs.tasks.lift import HALF
from sdp.experts.base import PhaseExpert
from sdp.experts.primitives import lift_phase, pick_phases


def expert(task, sim, rng) -> PhaseExpert:
    return PhaseExpert(sim, pick_phases(sim, rng, task.cube, HALF, symmetry=4)
                       + [lift_phase(sim, rng, rng.uniform(0.15, 0.2))])
