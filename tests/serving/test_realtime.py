"""Wall-clock episodes (sdp.workflows.realtime): ticks pass while the client blocks, held ticks count as real time."""

import time

import numpy as np

from sdp.workflows.realtime import hold_action, realtime_episodes


class SlowHoldClient:
    """Holds the start pose; every 4th call blocks for ``block_s`` (a chunk being computed)."""

    config = {"n_points": 32, "n_obs_steps": 2, "horizon": 8, "n_action_steps": 4, "n_arms": 1}

    def __init__(self, block_s: float):
        self.block_s, self.calls, self.resets = block_s, 0, 0
        self.stats = {"waits": 0, "wait_s": 0.0}
        self.first = None

    def reset(self):
        self.resets += 1
        self.first = None

    def select_action(self, obs_step):
        if self.calls % 4 == 0:
            time.sleep(self.block_s)
            self.stats["waits"] += 1
        self.calls += 1
        if self.first is None:
            self.first = hold_action({k: v[0].astype(np.float64) for k, v in obs_step.items()})
        return self.first[None]


def test_blocked_calls_cost_ticks_and_the_step_limit_holds():
    client = SlowHoldClient(block_s=0.03)
    res = realtime_episodes(client, "lift", 0.0, episodes=1, seed=5, control_hz=200.0, progress=False)
    (ep,) = res["episodes"]
    assert client.resets == 1 and ep["success"] is False
    assert ep["ticks"] == 200 and ep["policy_actions"] + ep["held"] == ep["ticks"]
    assert ep["held"] >= 4 * (ep["policy_actions"] // 4 - 1)  # each 30 ms block costs at least 4 ticks of 5 ms
    assert 0 < res["held_fraction"] < 1 and res["n"] == 1 and res["successes"] == 0


def test_hold_action_keeps_the_pose():
    rot = np.eye(3)[None]
    a = hold_action({"ee_pos": np.array([[0.1, 0.2, 0.3]]), "ee_rot": rot})
    assert a.shape == (1, 13) and np.allclose(a[0, :3], [0.1, 0.2, 0.3]) and np.allclose(a[0, 3:12], np.eye(3).ravel())
    assert a[0, 12] == -1
