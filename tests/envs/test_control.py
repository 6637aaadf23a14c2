"""The arm controller: absolute pose tracking, rotation projection, bounded speed, reach limits, gripper opening."""

import numpy as np

from sdp.envs import make_env
from sdp.geometry.rotations import rot_x, rot_z


def action(pos, R, g):
    return np.concatenate([pos, R.T.reshape(-1), [g]])[None]


def test_tracks_absolute_pose_and_projects_rotation():
    env = make_env("lift", 0.0, point_cloud=False)
    try:
        obs, _ = env.reset(seed=0)
        target = obs["ee_pos"][0] + np.array([0.05, -0.04, -0.06])
        R = rot_z(0.6) @ rot_x(0.3) @ np.diag([1.0, -1.0, -1.0])
        noisy = R * 1.3  # not a rotation: the env projects it back onto R
        for _ in range(40):
            obs, *_ = env.step(action(target, noisy, -1.0))
        np.testing.assert_allclose(obs["ee_pos"][0], target, atol=2e-3)
        np.testing.assert_allclose(obs["ee_rot"][0], R, atol=5e-3)
        # closing with nothing between the fingers: opening goes to zero
        for _ in range(10):
            obs, *_ = env.step(action(target, R, 1.0))
        assert obs["gripper"][0, 0] < 2e-3
    finally:
        env.close()


def test_speed_is_bounded():
    env = make_env("lift", 0.0, point_cloud=False)
    try:
        obs, _ = env.reset(seed=0)
        p0 = obs["ee_pos"][0].copy()
        obs, *_ = env.step(action(p0 + np.array([0.3, 0.0, 0.0]), obs["ee_rot"][0].astype(float), -1.0))
        moved = np.linalg.norm(obs["ee_pos"][0] - p0)
        assert 0.01 < moved <= 0.6 / 20 + 1e-3  # at most 0.6 m/s at 20 Hz
    finally:
        env.close()


def test_handover_reach_limits():
    env = make_env("bi-handover", 0.0, point_cloud=False)
    try:
        obs, _ = env.reset(seed=0)
        R = obs["ee_rot"].astype(float)
        far = np.stack([action(np.array([0.0, 0.3, 0.2]), R[0], -1.0)[0],
                        action(np.array([0.0, -0.3, 0.2]), R[1], -1.0)[0]])
        for _ in range(40):
            obs, *_ = env.step(far)
        assert obs["ee_pos"][0, 1] < 0.035 and obs["ee_pos"][1, 1] > -0.035
    finally:
        env.close()


def test_physics_error_is_recovered(monkeypatch):
    """A MuJoCo collision error inside a step restores the state, nudges the objects and runs the step again."""
    import mujoco

    env = make_env("stack", 0.0, point_cloud=False)
    try:
        obs, _ = env.reset(seed=0)
        real_step, calls = mujoco.mj_step, []

        def flaky(m, d, nstep=1):
            calls.append(d.time)
            if len(calls) == 2:
                d.qpos[:] += 0.5  # garbage that the recovery must undo
                raise mujoco.FatalError("mj_narrowphase: collision function returned 9 contacts")
            return real_step(m, d, nstep=nstep)

        monkeypatch.setattr(mujoco, "mj_step", flaky)
        a = np.concatenate([obs["ee_pos"][0], obs["ee_rot"][0].T.reshape(-1), [-1.0]])[None]
        obs2, _, _, _, info = env.step(a)
        assert info["physics_recoveries"] == 1 and calls[1] == calls[2]  # the failed chunk was re-run from its start
        np.testing.assert_allclose(obs2["ee_pos"], obs["ee_pos"], atol=1e-3)
    finally:
        env.close()


def test_random_actions_stay_physical():
    """Arbitrary targets (as an untrained policy sends) never blow the simulation up: finite, bounded velocities."""
    from sdp.geometry.rotations import axis_angle_to_matrix

    rng = np.random.default_rng(0)
    for task in ("stack", "bi-lift"):
        env = make_env(task, 30.0, point_cloud=False)
        try:
            obs, _ = env.reset(seed=1)
            A = env.n_arms
            for _ in range(60):
                p = obs["ee_pos"] + rng.normal(scale=0.1, size=(A, 3))
                R = np.stack([axis_angle_to_matrix(rng.normal(size=3)) for _ in range(A)])
                a = np.concatenate([p, np.swapaxes(R, -1, -2).reshape(A, 9), rng.uniform(-1, 1, (A, 1))], axis=1)
                obs, *_ = env.step(a)
                assert all(np.isfinite(v).all() for v in obs.values())
                assert np.abs(env.sim.data.qvel).max() < 50.0
        finally:
            env.close()
