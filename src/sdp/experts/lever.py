"""The scripted expert of ``lever`` (:class:`~sdp.envs.tasks.lever.LeverTask`): the fingertips down beside the lever's
bar, then an arc about the hinge to an aim angle in the red sector, and away.

``expert(task, sim, rng)`` plans it in the table frame for the current episode (:func:`sdp.experts.make_expert`).
"""

from __future__ import annotations

import numpy as np

from sdp.envs.gripper import TIP_OFFSET
from sdp.envs.tasks.lever import BAR, POST_H
from sdp.experts.base import Phase, PhaseExpert, down_rotation, speed_steps

AIM = (69.0, 81.0)  # degrees, the expert's aim angles


def expert(task, sim, rng) -> PhaseExpert:
    tab = sim.table
    speed = rng.uniform(0.8, 1.25)
    r = rng.uniform(0.10, 0.13)
    aim = np.deg2rad(rng.uniform(*AIM))
    side = BAR[1] + 0.012  # bar half width + closed-finger half extent
    clear = rng.uniform(0.01, 0.02)
    yaw_g = rng.choice([0.0, np.pi / 2]) + rng.choice([0.0, np.pi])  # closing axis along or across the bar
    h_tcp = POST_H + rng.uniform(-0.012, -0.006) + TIP_OFFSET  # fingertips just below the bar
    theta0 = task.yaw0 + task.angle(sim)
    lead = np.deg2rad(2.0)  # the bar runs about this far ahead of the fingers' arc angle (4 mm press)
    sweep = aim - lead - task.angle(sim)

    def contact(theta: float, gap: float, height: float) -> np.ndarray:
        u = np.array([np.cos(theta), np.sin(theta)])
        v = np.array([-np.sin(theta), np.cos(theta)])
        xy = task.pivot + r * u - (side + gap) * v
        return tab.to_world([xy[0], xy[1], height])

    def rot(theta: float) -> np.ndarray:
        return down_rotation(tab.R, theta + yaw_g)

    def fixed(theta, gap, height):
        return lambda s: (contact(theta, gap, height)[None], rot(theta)[None])

    def arc(s, start):
        def f(x: float):
            th = theta0 + x * sweep
            gap = clear * max(0.0, 1.0 - x / 0.08) - 0.004 * min(1.0, x / 0.08)
            return contact(th, gap, h_tcp)[None], rot(th)[None]
        return f

    steps = speed_steps(rng, r * sweep / 0.045, speed)
    end = theta0 + sweep
    return PhaseExpert(sim, [
        Phase("approach", fixed(theta0, clear, h_tcp + rng.uniform(0.07, 0.11)), speed_steps(rng, 1.6, speed),
              [1.0]),
        Phase("descend", fixed(theta0, clear, h_tcp), speed_steps(rng, 0.9, speed), [1.0]),
        Phase("turn", None, steps, [1.0], path=arc),
        Phase("backoff", fixed(end, 0.02, h_tcp), speed_steps(rng, 0.4, speed), [1.0]),
        Phase("retreat", fixed(end, 0.03, h_tcp + 0.08), speed_steps(rng, 0.8, speed), [1.0]),
    ])
