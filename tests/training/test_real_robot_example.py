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
    pts = obs["point_cloud"][0]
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
    stats = ex.control_loop(ex.LocalPolicy(policy), [ex.StubCamera()], robot, steps=7, rate_hz=1000.0,
                            workspace=((0.2, -0.4, -0.05), (0.9, 0.4, 0.6)), n_points=32)
    assert stats["steps"] == 7 and len(robot.commands) == 7
    assert len(calls) == 4 and calls[0] == (1, 2, 1, 3)  # a new chunk every n_action_steps = 2 steps, To = 2 history
    for a in robot.commands:
        R = a[0, 3:12].reshape(3, 3).T
        assert a.shape == (1, 13) and np.allclose(R.T @ R, np.eye(3), atol=1e-5) and np.linalg.det(R) > 0
    # the commanded pose became the robot's state, which the next observation reports
    assert np.allclose(robot.state()["ee_pos"], robot.commands[-1][:, :3])
    step = ex.observation([ex.StubCamera()], robot, 32, ((0.2, -0.4, -0.05), (0.9, 0.4, 0.6)))
    assert torch.is_tensor(policy.select_action({k: torch.as_tensor(v) for k, v in step.items()}))


def test_control_loop_through_a_policy_server():
    import threading

    from sdp.client import PolicyClient
    from sdp.serving.server import PolicyServer

    ex = _example()
    policy = TinyPolicy(TinyConfig(n_action_steps=2))
    robot = ex.StubRobot()
    with PolicyServer(policy, port=0) as server:
        stop = threading.Event()
        thread = threading.Thread(target=server.serve, kwargs={"stop": stop, "max_requests": 50}, daemon=True)
        thread.start()
        try:
            for asynchronous in (False, True):
                with PolicyClient(port=server.port, timeout_s=60, asynchronous=asynchronous) as client:
                    stats = ex.control_loop(client, [ex.StubCamera()], robot, steps=7, rate_hz=1000.0,
                                            workspace=((0.2, -0.4, -0.05), (0.9, 0.4, 0.6)), n_points=32)
                assert stats["steps"] == 7
        finally:
            stop.set()
            thread.join(timeout=60)
    assert len(robot.commands) == 14 and all(a.shape == (1, 13) for a in robot.commands)
