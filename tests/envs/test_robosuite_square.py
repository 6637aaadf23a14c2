"""The optional robosuite task ``rs-square`` (NutAssemblySquare on the tilted table): shapes, the pegs fixed in the
table frame, the tilt protocol, the tilt-aware success check, the replay of an expert's actions, and collection ->
validation. tests/envs/test_tasks.py runs its generic checks on ``rs-square`` too when robosuite is installed."""

import numpy as np
import pytest
from _robosuite_cases import check_expert_replays, collect_and_validate, hold_action, robosuite_env

from sdp.envs import make_env
from sdp.envs.robosuite import INSTALL_HINT, available
from sdp.envs.success import DEFAULT_RULE
from sdp.experts import make_expert

needs_robosuite = pytest.mark.skipif(not available(), reason=f"robosuite not installed ({INSTALL_HINT})")
PEG_XY = (0.23, 0.10)  # robosuite's square peg, metres from the centre of the top (table frame)


@pytest.fixture(scope="module")
def env():
    yield from robosuite_env("rs-square", 30.0, point_cloud=False)


@needs_robosuite
def test_reset_and_step_shapes():
    e = make_env("rs-square", 15.0, n_points=256)
    try:
        obs, info = e.reset(seed=0)
        assert obs["point_cloud"].shape == (256, 6) and obs["ee_pos"].shape == (1, 3)
        assert obs["ee_rot"].shape == (1, 3, 3) and obs["gripper"].shape == (1, 1)
        assert all(v.dtype == np.float32 for v in obs.values()) and e.observation_space.contains(obs)
        near = np.linalg.norm(obs["point_cloud"][:, :3] - e.sim.data.xpos[e.task.nut], axis=1) < 0.05
        assert near.sum() > 5  # the nut is seen
        obs2, reward, terminated, truncated, info = e.step(hold_action(obs))
        assert reward == 0.0 and not terminated and not truncated and info["step"] == 1
        assert {"nut_height", "peg_offset", "robosuite_success", "object_xy", "object_yaw"} <= set(info)
        assert e.max_episode_steps == 400 and e.rs_env.single_object_mode == 2
        round_nut = e.sim.data.xpos[e.sim.model.body(e.rs_env.nuts[1].root_body).id]
        assert np.all(round_nut[:2] > 5.0)  # robosuite moved the round nut out of the scene
    finally:
        e.close()


@needs_robosuite
def test_pegs_stand_on_the_tilted_table(env):
    """Both pegs keep their table-frame pose at every tilt: along the normal, 13 cm above the top."""
    sim, task = env.sim, env.task
    for tilt in ((0.0, 0.0), (30.0, 0.0), (30.0, 90.0), (20.0, -135.0)):
        env.reset(seed=4, options={"tilt": tilt})
        tab = env.table
        for b in task.pegs:
            p, R = sim.body_pose(b)
            np.testing.assert_allclose(tab.to_table(p), task.peg_local[b], atol=1e-9)
            np.testing.assert_allclose(R[:, 2], tab.normal, atol=1e-9)
        p, R = sim.body_pose(task.peg)
        np.testing.assert_allclose(tab.to_table(p)[:2], PEG_XY, atol=1e-9)
        np.testing.assert_allclose(tab.R.T @ R, np.eye(3), atol=1e-9)  # the square's sides along the table axes
        g = task.peg_geom(sim)
        top = tab.to_table(sim.data.geom_xpos[g] + sim.model.geom_size[g][2] * R[:, 2])
        assert top[2] == pytest.approx(0.13, abs=1e-6)


@needs_robosuite
def test_tilt_protocol(env):
    """Seed s: the same nut placement in the table frame at every tilt level (robosuite's sampler overwritten); the
    nut settles flat there."""
    poses = {}
    for tilt in (0.0, 15.0, 30.0):
        env.tilt_deg = tilt
        _, info = env.reset(seed=8)
        p, R = env.task.nut_table(env.sim)
        poses[tilt] = (info, p, R)
    a, pa, Ra = poses[0.0]
    assert a["tilt_deg"] == 0.0 and abs(poses[30.0][0]["tilt_deg"]) > 1.0
    lo, hi = np.array([-0.115, 0.11]), np.array([-0.11, 0.225])
    assert np.all(np.asarray(a["object_xy"]) >= lo) and np.all(np.asarray(a["object_xy"]) <= hi)
    for tilt in (15.0, 30.0):
        b, pb, Rb = poses[tilt]
        assert b["object_xy"] == a["object_xy"] and b["object_yaw"] == a["object_yaw"]
        np.testing.assert_allclose(pb, pa, atol=3e-3)
        assert np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1))) < 2.0
    np.testing.assert_allclose(pa[:2], a["object_xy"], atol=3e-3)
    assert pa[2] == pytest.approx(env.task.half, abs=2e-3) and Ra[2, 2] > 0.999


@needs_robosuite
def test_tilt_aware_success(env):
    """A nut resting around the peg succeeds at every tilt; robosuite's check (world x, y, height) misses it where
    the table rises towards the peg. Next to the peg, or held, is no success."""
    env.tilt_deg = 30.0
    robosuite_says = []
    for d in (0.0, 90.0, 180.0, -90.0):
        obs, info = env.reset(seed=1, options={"tilt": (30.0, d), "placement": {"object_xy": PEG_XY,
                                                                                  "object_yaw": 0.05}})
        for k in range(DEFAULT_RULE.hold_steps):  # the check holds at once; the success rule after its hold
            obs, reward, terminated, _, info = env.step(hold_action(obs))
            assert info["check"] and info["success"] == (k == DEFAULT_RULE.hold_steps - 1), (d, k, info)
        assert info["success"] and reward == 1.0 and terminated, (d, info)
        assert info["peg_offset"] < 0.005 and info["nut_height"] < 0.005
        robosuite_says.append(info["robosuite_success"])
    assert not all(robosuite_says) and any(robosuite_says)  # the world-frame check depends on the tilt direction
    obs, info = env.reset(seed=1, options={"tilt": (30.0, 0.0), "placement": {"object_xy": (0.23, 0.0)}})
    for _ in range(3):  # beside the peg (10 cm off its axis): no success
        obs, reward, terminated, _, info = env.step(hold_action(obs))
        assert not info["success"] and not terminated
    # on its edge against the peg, centre within robosuite's 3 cm box: the axis misses the hole
    from sdp.geometry.rotations import rot_x

    env.reset(seed=1, options={"tilt": (0.0, 0.0)})
    tab, task = env.table, env.task
    env.sim.set_free_pose(task.nut_joint, tab.to_world([0.23, 0.1 + 0.027, 0.044]), tab.R @ rot_x(np.pi / 2))
    env.sim.forward()
    p, _ = task.nut_table(env.sim)
    assert abs(p[1] - 0.1) < task.ON_PEG_XY and p[2] < task.ON_PEG_HEIGHT and not task.success(env.sim)


@needs_robosuite
def test_held_nut_is_no_success(env):
    """The expert's episode on the flat table: while the fingers hold the nut low on the peg there is no success
    (robosuite counts it: the expert holds the handle 6 cm from the nut centre); it comes after they open."""
    env.tilt_deg = 0.0
    env.reset(seed=2)
    expert = make_expert(env)
    held = []
    for _ in range(env.max_episode_steps):
        a = expert.act()
        _, _, terminated, truncated, info = env.step(a)
        if env.task.on_peg(env.sim) and a[0, 12] > 0:
            held.append((info["success"], info["robosuite_success"]))
        if terminated or truncated:
            break
    assert info["success"] and held
    assert not any(s for s, _ in held) and any(r for _, r in held)


@needs_robosuite
def test_expert_actions_replay_to_the_same_success(env):
    check_expert_replays(env, 3, ("nut_height", "peg_offset"))


@needs_robosuite
def test_collect_then_validate(tmp_path):
    collect_and_validate("rs-square", tmp_path / "rs_square.hdf5")
