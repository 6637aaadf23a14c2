"""examples/real_robot_loop.py drives a policy through select_action with the stub camera and robot."""

import importlib.util
import pathlib

import numpy as np
import torch
from _tiny_policy import TinyConfig, TinyPolicy

EXAMPLE = pathlib.Path(__file__).resolve().parents[2] / "examples" / "real_robot_loop.py"


def _example():
    spec = importlib.util.spec_from_file_location("real_robot_loop", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_observation_from_the_stub_camera():
    ex = _example()
    workspace = ((0.2, -0.4, -0.05), (0.9, 0.4, 0.6))
    obs = ex.observation([ex.StubCamera()], ex.StubRobot(), 32, workspace)
    assert obs["point_cloud"].shape == (1, 32, 6) and obs["ee_rot"].shape == (1, 1, 3, 3)
    pts = obs["point_cloud"][0].numpy()
    assert np.allclose(pts[:, 2], 0.05, atol=1e-5)  # only the block's top survives the table removal
    assert np.allclose(pts[:, 3:], [200 / 255, 30 / 255, 30 / 255], atol=1e-6)


def test_control_loop_calls_select_action_once_per_step():
    ex = _example()
    policy = TinyPolicy(TinyConfig(n_action_steps=2))
    calls = []
    real = policy.predict_action

    def counting(obs, **kw):
        calls.append(obs["ee_pos"].shape)
        return real(obs, **kw)

    policy.predict_action = counting
    robot = ex.StubRobot()
    stats = ex.control_loop(policy, [ex.StubCamera()], robot, steps=7, rate_hz=1000.0,
                            workspace=((0.2, -0.4, -0.05), (0.9, 0.4, 0.6)))
    assert stats["steps"] == 7 and len(robot.commands) == 7
    assert len(calls) == 4 and calls[0] == (1, 2, 1, 3)  # a new chunk every n_action_steps = 2 steps, To = 2 history
    for a in robot.commands:
        R = a[0, 3:12].reshape(3, 3).T
        assert a.shape == (1, 13) and np.allclose(R.T @ R, np.eye(3), atol=1e-5) and np.linalg.det(R) > 0
    # the commanded pose became the robot's state, which the next observation reports
    assert np.allclose(robot.state()["ee_pos"], robot.commands[-1][:, :3])
    assert torch.is_tensor(policy.select_action(ex.observation([ex.StubCamera()], robot, 32,
                                                               ((0.2, -0.4, -0.05), (0.9, 0.4, 0.6)))))
