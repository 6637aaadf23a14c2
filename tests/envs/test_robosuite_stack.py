"""``rs-stack`` (robosuite Stack on the tilted table): shapes, the tilt protocol, the tilt-aware success check on
constructed states (and where robosuite's world-height check disagrees), a held cube is no success, the replay of an
expert's actions, collection -> validation. tests/envs/test_tasks.py runs its generic checks on ``rs-stack`` too."""


import numpy as np
import pytest
from _robosuite_cases import check_expert_replays, collect_and_validate, hold_action

from sdp.envs import GYM_IDS, TASKS, make_env
from sdp.envs.robosuite import INSTALL_HINT, available
from sdp.experts import make_expert

needs_robosuite = pytest.mark.skipif(not available(), reason=f"robosuite not installed ({INSTALL_HINT})")


@pytest.fixture(scope="module")
def env():
    if not available():
        pytest.skip(f"robosuite not installed ({INSTALL_HINT})")
    e = make_env("rs-stack", 30.0, n_points=256)
    yield e
    e.close()


def _put(env, cube: str, xyz, yaw: float = 0.0):
    """Put cube ``"a"`` or ``"b"`` at table-frame ``xyz`` (its centre) with ``yaw``, velocities zero."""
    from sdp.geometry.rotations import rot_z

    tab, task = env.table, env.task
    joint = task.a_joint if cube == "a" else task.b_joint
    env.sim.set_free_pose(joint, tab.to_world(xyz), tab.rot_to_world(rot_z(yaw)))


def _checks(env):
    env.sim.forward()  # contacts of the constructed state
    return env.task.success(env.sim), env.task.robosuite_success(env.sim)


@needs_robosuite
def test_reset_and_step_shapes(env):
    env.tilt_deg = 30.0
    obs, info = env.reset(seed=0)
    assert set(obs) == {"point_cloud", "ee_pos", "ee_rot", "gripper"}
    assert obs["point_cloud"].shape == (256, 6) and obs["ee_pos"].shape == (1, 3)
    assert obs["ee_rot"].shape == (1, 3, 3) and obs["gripper"].shape == (1, 1)
    assert all(v.dtype == np.float32 for v in obs.values()) and env.observation_space.contains(obs)
    assert env.task.half_a == pytest.approx(0.02) and env.task.half_b == pytest.approx(0.025)
    pc, rgb = obs["point_cloud"][:, :3], obs["point_cloud"][:, 3:]
    assert ((pc - env.table.origin) @ env.table.normal).min() > 0.0  # the table is removed
    for body, (hi, lo), half in ((env.task.a, (0, 1), env.task.half_a), (env.task.b, (1, 0), env.task.half_b)):
        near = np.linalg.norm(pc - env.sim.data.xpos[body], axis=1) < half * 1.6
        assert near.sum() > 10 and np.mean(rgb[near, hi] > 1.5 * rgb[near, lo]) > 0.9  # red A, green B, both seen
    assert len(info["object_xy"]) == 2 and len(info["object_yaw"]) == 2
    assert np.linalg.norm(np.subtract(*info["object_xy"])) > env.task.MIN_DISTANCE
    obs2, reward, terminated, truncated, info = env.step(hold_action(obs))
    assert reward == 0.0 and not terminated and not truncated and info["step"] == 1
    assert {"height_over_base", "lateral_offset", "lift_height", "robosuite_success"} <= set(info)
    assert info["lift_height"] == pytest.approx(0.0, abs=3e-3)


@needs_robosuite
def test_tilt_protocol(env):
    """Seed s: the same placement of both cubes in the table frame at every tilt level (after settling)."""
    poses = {}
    for tilt in (0.0, 15.0, 30.0):
        env.tilt_deg = tilt
        _, info = env.reset(seed=8)
        tab = env.table
        poses[tilt] = (info, [tab.to_table(env.sim.data.xpos[b]) for b in (env.task.a, env.task.b)],
                       [tab.R.T @ env.sim.data.xmat[b].reshape(3, 3) for b in (env.task.a, env.task.b)])
    a, pa, Ra = poses[0.0]
    assert a["tilt_deg"] == 0.0 and abs(poses[30.0][0]["tilt_deg"]) > 1.0
    for tilt in (15.0, 30.0):
        b, pb, Rb = poses[tilt]
        np.testing.assert_allclose(a["object_xy"], b["object_xy"])
        assert a["object_yaw"] == b["object_yaw"]
        for k, half in enumerate((env.task.half_a, env.task.half_b)):
            np.testing.assert_allclose(pa[k], pb[k], atol=3e-3)
            assert pb[k][2] == pytest.approx(half, abs=2e-3)
            assert np.degrees(np.arccos(np.clip((np.trace(Ra[k].T @ Rb[k]) - 1) / 2, -1, 1))) < 2.0


@needs_robosuite
def test_constructed_states(env):
    """Stacked succeeds wherever it stands on a 30 degree table; robosuite's world-height check misses a stack on the
    downhill half and passes a cube pushed against the base's side on the uphill half (the table rises to +y for an
    axis of 0 degrees)."""
    env.tilt_deg = 30.0
    task = env.task
    h = task.half_a + task.half_b
    env.reset(seed=1, options={"tilt": (30.0, 0.0)})
    for y, rs_says in ((0.0, True), (-0.1, False)):  # centre, 10 cm downhill (A's centre 1 cm above the flat top)
        _put(env, "b", (0.0, y, task.half_b), 0.3)
        _put(env, "a", (0.004, y - 0.005, task.half_b + h - 1e-4), -0.5)
        assert _checks(env) == (True, rs_says), y
    _put(env, "a", (0.03, -0.1, task.half_b + h - 1e-4))  # A overhanging B's edge: its centre off B's top face
    assert _checks(env) == (False, False)
    _put(env, "a", (0.0, -0.1, task.half_b + h + 0.02))  # 2 cm above B, not touching
    assert _checks(env) == (False, False)
    _put(env, "b", (0.0, 0.1, task.half_b))  # side by side, touching, 10 cm uphill: robosuite calls it stacked
    _put(env, "a", (h - 1e-4, 0.1, task.half_a))
    assert _checks(env) == (False, True)
    env.tilt_deg = 0.0
    env.reset(seed=1)
    _put(env, "b", (0.05, 0.05, task.half_b))
    _put(env, "a", (0.05, 0.05, task.half_b + h - 1e-4))
    assert _checks(env) == (True, True)  # flat table: the two checks agree


@needs_robosuite
def test_held_cube_is_no_success(env):
    """The expert's cube pressed onto the base with the gripper closed: on top, touching, but grasped; opening the
    gripper makes it a success."""
    env.tilt_deg = 30.0
    env.terminate_on_success = False
    try:
        obs, _ = env.reset(seed=4)
        expert = make_expert(env)
        while expert.phase != "release":
            obs, _, _, _, info = env.step(expert.act())
            assert not info["success"]
        press = hold_action(obs, 1.0)
        press[0, :3] -= 0.01 * env.table.normal
        for _ in range(8):
            obs, _, _, _, info = env.step(press)
        assert env.task.grasped(env.sim) and env.task.on_top(env.sim) and not info["check"]
        assert env.sim.touching(env.task.a_geoms, env.task.b_geoms)
        for _ in range(10):
            obs, _, _, _, info = env.step(hold_action(obs, -1.0))
        assert info["check"] and not env.task.grasped(env.sim)
    finally:
        env.terminate_on_success = True


@needs_robosuite
def test_expert_actions_replay_to_the_same_success(env):
    check_expert_replays(env, 3, ("lateral_offset",))


@needs_robosuite
def test_collect_then_validate(tmp_path):
    collect_and_validate("rs-stack", tmp_path / "rs_stack.hdf5")


@needs_robosuite
def test_registered():
    assert "rs-stack" in TASKS and GYM_IDS["rs-stack"] == "SDP/RsStack-v0"
