"""``rs-two-arm-lift`` (robosuite's TwoArmLift, two Pandas): shapes for two arms, both arms' frames at the start, the
tilt protocol, the tilt-aware success check, the replay of the expert's actions in a fresh environment, and collection
-> validation of a two-arm file. Skipped without robosuite."""

import h5py
import numpy as np
import pytest
from _robosuite_cases import assert_replays, collect_and_validate, hold_action, run_expert

from sdp.envs import make_env
from sdp.envs.robosuite import INSTALL_HINT, available

pytestmark = pytest.mark.skipif(not available(), reason=f"robosuite not installed ({INSTALL_HINT})")

TASK = "rs-two-arm-lift"
SMALL = (128, 96)  # camera images of the point clouds (the default 256 x 192 costs 4 times the rendering)


@pytest.fixture(scope="module")
def env():
    e = make_env(TASK, 30.0, n_points=256, image_size=SMALL)
    yield e
    e.close()


def test_shapes_and_start_frames(env):
    from sdp.envs.env import START_JITTER

    env.tilt_deg = 30.0
    obs, info = env.reset(seed=0)
    assert env.n_arms == 2 and env.action_space.shape == (2, 13)
    assert obs["point_cloud"].shape == (256, 6) and obs["ee_pos"].shape == (2, 3)
    assert obs["ee_rot"].shape == (2, 3, 3) and obs["gripper"].shape == (2, 1)
    assert all(v.dtype == np.float32 for v in obs.values()) and env.observation_space.contains(obs)
    homes = env.task.homes(env.sim)
    for i in range(2):  # each arm at its own home (arm 0 at -y: robot 0), upright, open
        assert np.abs(obs["ee_pos"][i] - homes[i]).max() <= START_JITTER + 2e-4
        np.testing.assert_allclose(obs["ee_rot"][i], np.diag([1.0, -1.0, -1.0]), atol=2e-3)
        assert obs["gripper"][i, 0] == pytest.approx(0.08, abs=2e-3)
        base = env.sim.data.xpos[env.sim.model.body(env.rs_env.robots[i].robot_model.root_body).id]
        assert np.sign(base[1]) == np.sign(obs["ee_pos"][i, 1]) == (-1 if i == 0 else 1)
    # handle i faces arm i
    for i in range(2):
        handle = env.sim.data.geom_xpos[env.task.bars[i]]
        assert np.sign(handle[1]) == (-1 if i == 0 else 1)
    near = np.linalg.norm(obs["point_cloud"][:, :3] - env.sim.data.xpos[env.task.pot], axis=1) < 0.12
    assert near.sum() > 20  # the pot is seen
    obs2, reward, terminated, truncated, info = env.step(hold_action(obs))
    assert obs2["ee_pos"].shape == (2, 3) and reward == 0.0 and not terminated and not truncated
    assert {"lift_height", "pot_tilt_deg", "robosuite_success"} <= set(info)
    with pytest.raises(ValueError, match="shape"):
        env.step(hold_action(obs)[:1])


def test_tilt_protocol(env):
    """Seed s: the same pot placement in the table frame at every tilt level, after settling."""
    poses = {}
    for tilt in (0.0, 15.0, 30.0):
        env.tilt_deg = tilt
        _, info = env.reset(seed=8)
        tab = env.table
        p, R = env.sim.body_pose(env.task.pot)
        poses[tilt] = (info, tab.to_table(p), tab.R.T @ R)
    a, pa, Ra = poses[0.0]
    assert a["tilt_deg"] == 0.0 and abs(np.pi - a["object_yaw"]) <= env.task.YAW_RANGE
    for tilt in (15.0, 30.0):
        b, pb, Rb = poses[tilt]
        assert abs(b["tilt_deg"]) > 1.0
        np.testing.assert_allclose(a["object_xy"], b["object_xy"])
        assert a["object_yaw"] == b["object_yaw"]
        np.testing.assert_allclose(pb, pa, atol=3e-3)
        np.testing.assert_allclose(pb[2], env.task.half, atol=2e-3)  # on its bottom
        assert np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1))) < 2.0


def test_tilt_aware_success(env):
    """Constructed poses on a 30 degree table: lifted 11 cm along the normal and level with the table succeeds (30
    degrees off world vertical; robosuite's check misses it); resting, lifted 8 cm, or tipped 40 degrees does not;
    robosuite's check calls a pot resting 25 cm uphill lifted."""
    from sdp.geometry.rotations import rot_x, rot_z

    env.tilt_deg = 30.0
    env.reset(seed=1, options={"tilt": (30.0, 0.0)})
    sim, task, tab = env.sim, env.task, env.table
    yaw = rot_z(np.pi)

    def pose(xy, lift, R_table):
        sim.set_free_pose(task.pot_joint, tab.to_world([xy[0], xy[1], task.half + lift]), tab.R @ R_table)
        sim.forward()
        return task.success(sim), task.robosuite_success(sim)

    assert pose((0, 0), 0.11, yaw) == (True, False)
    assert task.metrics(sim)["pot_tilt_deg"] == pytest.approx(0.0, abs=1e-6)
    assert not pose((0, 0), 0.0, yaw)[0]
    assert not pose((0, 0), 0.08, yaw)[0]
    assert not pose((0, 0), 0.16, yaw @ rot_x(np.radians(40.0)))[0]  # tipped: one handle let go
    up = tab.R.T @ np.array([0.0, 0.0, 1.0])
    up = up[:2] / np.linalg.norm(up[:2])  # uphill, table frame
    assert pose(0.25 * up, 0.0, yaw) == (False, True)  # resting uphill: robosuite says lifted
    assert task.bottom_height(sim) == pytest.approx(0.0, abs=1e-9)


def test_expert_actions_replay_in_a_fresh_env(env):
    """The same episode in another environment: success at the same step. (Not bit for bit: the start joints are
    solved from the previous episode's, so an environment's history moves them by micrometres.)"""
    env.tilt_deg = 30.0
    info, actions = run_expert(env, seed=3)
    assert info["success"] and info["step"] == len(actions) < env.max_episode_steps
    assert abs(info["tilt_deg"]) > 1.0
    fresh = make_env(TASK, 30.0, point_cloud=False)
    try:
        assert_replays(fresh, 3, info, actions, ("lift_height",), atol=1e-4)
    finally:
        fresh.close()


def test_collect_then_validate(tmp_path):
    from sdp.data.demos import actions_to_env, read_demo

    out = tmp_path / "rs_two_arm_lift.hdf5"
    collect_and_validate(TASK, out, n_arms=2, env_kwargs={"image_size": SMALL})
    with h5py.File(out, "r") as f:
        g = f["data/demo_0"]
        for r in ("robot0", "robot1"):
            assert {f"{r}_eef_pos", f"{r}_eef_quat", f"{r}_gripper_qpos"} <= set(g["obs"])
    d = read_demo(out, "demo_1")  # the file's actions replay to success
    env = make_env(TASK, 15.0, point_cloud=False)
    try:
        obs, _ = env.reset(seed=int(d["attrs"]["seed"]))
        for t, a in enumerate(actions_to_env(d["actions"], 2)):
            for i in range(2):
                np.testing.assert_allclose(obs["ee_pos"][i], d["obs"][f"robot{i}_eef_pos"][t], atol=1e-3)
            obs, _, _, _, info = env.step(a)
        assert info["success"]
    finally:
        env.close()
