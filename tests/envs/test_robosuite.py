"""The optional robosuite tasks (``rs-lift``): shapes, the tilt protocol, the tilt-aware success check, the frames of
observations and actions, the replay of an expert's actions, collection -> validation, and the task listing with and
without robosuite. tests/envs/test_tasks.py runs its generic checks on ``rs-lift`` too when robosuite is installed."""

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest
from _robosuite_cases import check_expert_replays, collect_and_validate, hold_action

from sdp.envs import TASKS, make_env
from sdp.envs.robosuite import INSTALL_HINT, available
from sdp.experts import make_expert

needs_robosuite = pytest.mark.skipif(not available(), reason=f"robosuite not installed ({INSTALL_HINT})")


@pytest.fixture(scope="module")
def env():
    if not available():
        pytest.skip(f"robosuite not installed ({INSTALL_HINT})")
    e = make_env("rs-lift", 30.0, n_points=256)
    yield e
    e.close()


@needs_robosuite
def test_reset_and_step_shapes(env):
    obs, info = env.reset(seed=0)
    assert set(obs) == {"point_cloud", "ee_pos", "ee_rot", "gripper"}
    assert obs["point_cloud"].shape == (256, 6) and obs["ee_pos"].shape == (1, 3)
    assert obs["ee_rot"].shape == (1, 3, 3) and obs["gripper"].shape == (1, 1)
    assert all(v.dtype == np.float32 for v in obs.values()) and env.observation_space.contains(obs)
    np.testing.assert_allclose(obs["ee_rot"][0], np.diag([1.0, -1.0, -1.0]), atol=2e-3)  # upright, as embedded
    assert obs["gripper"][0, 0] == pytest.approx(0.08, abs=2e-3)
    rgb = obs["point_cloud"][:, 3:]
    assert rgb.min() >= 0.0 and rgb.max() <= 1.0
    # the cloud: above the tilted table top (table removed), inside the crop box around it
    height = (obs["point_cloud"][:, :3] - env.table.origin) @ env.table.normal
    assert height.min() > 0.0 and np.abs(obs["point_cloud"][:, :2]).max() <= 0.35 + 1e-6
    near = np.linalg.norm(obs["point_cloud"][:, :3] - env.sim.data.xpos[env.task.cube], axis=1) < 0.035
    assert near.sum() > 20 and np.all(rgb[near, 0] > 1.8 * rgb[near, 1])  # the cube is seen, red
    obs2, reward, terminated, truncated, info = env.step(hold_action(obs))
    assert obs2["ee_pos"].shape == (1, 3) and reward == 0.0 and not terminated and not truncated
    assert info["step"] == 1 and "tilt_deg" in info and "lift_height" in info


@needs_robosuite
def test_tilt_protocol(env):
    """Seed s: the same placement in the table frame at every tilt level; the table body really is rotated about the
    centre of its top."""
    poses = {}
    for tilt in (0.0, 30.0):
        env.tilt_deg = tilt
        _, info = env.reset(seed=8)
        tab = env.table
        p, R = env.sim.body_pose(env.task.cube)
        poses[tilt] = (info, tab.to_table(p), tab.R.T @ R)
        b = env.sim.table_body
        np.testing.assert_allclose(env.sim.data.xmat[b].reshape(3, 3)[:, 2], tab.normal, atol=1e-9)
        top = env.sim.data.xpos[b] + tab.normal * env.sim.table_half_thickness
        np.testing.assert_allclose(top, tab.origin, atol=1e-9)
    (a, pa, Ra), (b, pb, Rb) = poses[0.0], poses[30.0]
    assert a["tilt_deg"] == 0.0 and abs(b["tilt_deg"]) > 1.0
    np.testing.assert_allclose(a["object_xy"], b["object_xy"])
    assert a["object_yaw"] == b["object_yaw"]
    np.testing.assert_allclose(pa, pb, atol=3e-3)  # after settling, on its face, at the same table-frame spot
    np.testing.assert_allclose(pa[2], env.task.half, atol=2e-3)
    assert np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1))) < 2.0


@needs_robosuite
def test_uphill_cube_is_no_success(env):
    """robosuite's own check (world height) calls a cube resting uphill on a 30 degree table lifted; ours does not."""
    env.tilt_deg = 30.0
    obs, info = env.reset(seed=1, options={"tilt": (30.0, 0.0), "placement": {"object_xy": (0.0, 0.1)}})
    assert info["robosuite_success"] and not info["success"]  # 5 cm uphill: centre 7 cm above the flat top height
    for _ in range(5):
        obs, reward, terminated, _, info = env.step(hold_action(obs))
        assert not info["success"] and reward == 0.0 and not terminated
    assert info["lift_height"] == pytest.approx(0.0, abs=3e-3)


@needs_robosuite
def test_action_frame_is_the_observation_frame(env):
    """An absolute target (3 cm up, turned 30 degrees about the approach axis) is reached in the observed frame."""
    from sdp.geometry.rotations import rot_z

    env.tilt_deg = 0.0
    obs, _ = env.reset(seed=2)
    p = obs["ee_pos"][0] + np.array([0.0, 0.02, 0.03])
    R = obs["ee_rot"][0].astype(np.float64) @ rot_z(np.radians(30.0))  # about the gripper's own z (approach)
    a = np.concatenate([p, R.T.reshape(9), [-1.0]])[None]
    for _ in range(25):
        obs, *_ = env.step(a)
    np.testing.assert_allclose(obs["ee_pos"][0], p, atol=4e-3)
    err = np.degrees(np.arccos(np.clip((np.trace(R.T @ obs["ee_rot"][0]) - 1) / 2, -1, 1)))
    assert err < 2.0


@needs_robosuite
def test_expert_actions_replay_to_the_same_success(env):
    check_expert_replays(env, 3, ("lift_height",))


@needs_robosuite
def test_collect_then_validate(tmp_path):
    from sdp.data.demos import actions_to_env, read_demo

    out = tmp_path / "rs_lift.hdf5"
    collect_and_validate("rs-lift", out)
    with h5py.File(out, "r") as f:
        assert "agentview" in json.loads(f["data"].attrs["cameras"])
        assert {"robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos"} <= set(f["data/demo_0/obs"])
    d = read_demo(out, "demo_1")  # the file's actions (position, axis-angle, gripper) replay to success
    env = make_env("rs-lift", 15.0, point_cloud=False)
    try:
        obs, _ = env.reset(seed=int(d["attrs"]["seed"]))
        for t, a in enumerate(actions_to_env(d["actions"], 1)):
            np.testing.assert_allclose(obs["ee_pos"][0], d["obs"]["robot0_eef_pos"][t], atol=1e-3)
            obs, _, _, _, info = env.step(a)
        assert info["success"]
    finally:
        env.close()


@needs_robosuite
def test_validator_names_the_hand_body_offset_of_robosuite_keys(env, tmp_path):
    """A file written with robosuite's own keys (``robot0_eef_quat``: the hand body; ``robot0_eef_quat_site``: the grip
    site; absolute actions as site targets, robosuite's OSC input): the validator calls the hand-body offset constant
    (a quarter turn about the approach axis) and names the site key, which agrees with the actions."""
    from sdp.data.validate import validate_file
    from sdp.geometry.rotations import matrix_to_axis_angle, matrix_to_quat

    env.tilt_deg = 15.0
    obs, _ = env.reset(seed=4)
    expert, sim = make_expert(env), env.sim
    hand = sim.model.body(sim.arms[0].robot.robot_model.eef_name["right"]).id
    rows = {k: [] for k in ("robot0_eef_pos", "robot0_eef_quat", "robot0_eef_quat_site", "robot0_gripper_qpos",
                            "point_cloud", "actions")}
    for _ in range(60):
        a = expert.act()
        site = sim.data.site_xmat[sim.arms[0].site].reshape(3, 3)
        rows["robot0_eef_pos"].append(sim.data.site_xpos[sim.arms[0].site].copy())
        rows["robot0_eef_quat"].append(matrix_to_quat(sim.data.xmat[hand].reshape(3, 3)))
        rows["robot0_eef_quat_site"].append(matrix_to_quat(site))
        rows["robot0_gripper_qpos"].append(sim.finger_qpos(0))
        rows["point_cloud"].append(obs["point_cloud"])
        p, R = sim.tcp_to_site(0, a[0, :3], np.stack([a[0, 3:6], a[0, 6:9], a[0, 9:12]], axis=1))
        rows["actions"].append(np.concatenate([p, matrix_to_axis_angle(R), a[0, 12:]]))
        obs, *_ = env.step(a)
    path = tmp_path / "robosuite_keys.hdf5"
    with h5py.File(path, "w") as f:
        g = f.create_group("data/demo_0")
        for k, v in rows.items():
            g.create_dataset(k if k == "actions" else f"obs/{k}", data=np.asarray(v))
        f["data"].attrs["env_args"] = json.dumps({"env_name": "Lift"})
    report = validate_file(path)
    off = report.summary["orientation_offset"]
    assert report.ok and not report.warnings, (report.problems, report.warnings)
    assert off["constant"] and off["deg"] == pytest.approx(90.0, abs=3.0) and "z axis" in off["about"]
    assert off["other_keys"] == ["robot0_eef_quat_site"]
    site = validate_file(path, orientation_key="eef_quat_site").summary["orientation_offset"]
    assert site["deg"] < 3.0


@needs_robosuite
def test_gym_make():
    import gymnasium as gym

    from sdp.envs import GYM_IDS

    env = gym.make(GYM_IDS["rs-lift"], tilt_deg=15.0, point_cloud=False)
    try:
        obs, info = env.reset(seed=0)
        assert GYM_IDS["rs-lift"] == "SDP/RsLift-v0" and env.spec.max_episode_steps == 200
        assert obs["ee_pos"].shape == (1, 3) and "robosuite_success" in info
    finally:
        env.close()


def test_listing_with_robosuite(capsys):
    from sdp.cli import main

    assert main(["tasks"]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("rs-lift"))
    if available():
        assert "rs-lift" in TASKS and "unavailable" not in line
    else:
        assert "rs-lift" not in TASKS and INSTALL_HINT in line


def test_without_robosuite_nothing_else_changes(tmp_path):
    """robosuite hidden (``sys.modules["robosuite"] = None``): the robosuite names are listed as unavailable with the
    install line, refused with it by make_env and sdp collect, and the embedded tasks are the same."""
    code = f"""
import sys
sys.modules["robosuite"] = None
from sdp.cli import main
from sdp.envs import EMBEDDED_TASKS, GYM_IDS, TASKS, make_env
assert TASKS == EMBEDDED_TASKS and len(TASKS) == 6 and "rs-lift" not in GYM_IDS, TASKS
try:
    make_env("rs-lift")
except ValueError as e:
    assert "pip install" in str(e), e
else:
    raise AssertionError("make_env('rs-lift') worked without robosuite")
assert main(["tasks"]) == 0
assert main(["collect", "--task", "rs-lift", "--episodes", "1", "--out", {str(tmp_path / "x.hdf5")!r}]) == 2
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    rs = [ln for ln in out.stdout.splitlines() if "rs-lift" in ln]
    assert any("unavailable" in ln and INSTALL_HINT in ln for ln in rs), out.stdout
    assert any(ln.startswith("task 'rs-lift' needs robosuite") for ln in rs), out.stdout
    assert not (tmp_path / "x.hdf5").exists()


def test_listing_does_not_import_robosuite():
    code = "import sys, sdp.envs, sdp.cli; sdp.cli.main(['tasks']); print('robosuite' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "False"


@needs_robosuite
def test_an_episode_does_not_depend_on_the_episodes_before(env):
    """Episode seed s starts the arm at the same joints whichever episodes ran before (the start pose is solved from
    robosuite's nominal joints, not from the last episode's start)."""
    env.tilt_deg = 30.0
    env.reset(seed=5)
    first = env.sim.data.qpos.copy()
    for s in (1, 2, 3):
        env.reset(seed=s)
    env.reset(seed=5)
    np.testing.assert_allclose(env.sim.data.qpos, first, rtol=0, atol=1e-12)  # solved from the last start: 3 mrad off


@needs_robosuite
def test_the_scene_variant_is_rs_lift_seen_and_shown_differently():
    """``rs-lift-alt``: rs-lift's world and success, seen by three 128 x 128 cameras through a tighter crop, coloured
    by the collision geometry, demonstrated by rs-lift's expert 1.5x slower (issue 30, "a recipe that is not tied to
    one scene"). The same episode seed gives the same placement in both."""
    import gymnasium as gym

    from sdp.envs import GYM_IDS
    from sdp.envs.robosuite.specs import ALT_CAMERAS, ALT_WORKSPACE

    base, alt = make_env("rs-lift", 15.0, n_points=512), make_env("rs-lift-alt", 15.0, n_points=512)
    try:
        assert list(alt.observer.intrinsics()) == list(ALT_CAMERAS) and alt.observer.renderer.width == 128
        assert list(base.observer.intrinsics()) == ["agentview", "sideview"]
        steps, clouds, start = {}, {}, {}
        for name, env in (("base", base), ("alt", alt)):
            obs, _ = env.reset(seed=21)
            clouds[name], start[name] = obs["point_cloud"], env.sim.body_pose(env.task.cube)[0].copy()
            expert = make_expert(env)
            steps[name] = sum(ph.steps for ph in expert.phases)
            for _ in range(env.max_episode_steps):
                _, _, terminated, truncated, info = env.step(expert.act())
                if terminated or truncated:
                    break
            assert info["success"], name
        np.testing.assert_allclose(start["base"], start["alt"], atol=1e-9)  # the same placement
        assert 1.4 < steps["alt"] / steps["base"] < 1.6, steps
        lo, hi = np.array(ALT_WORKSPACE) + alt.sim.table_top  # the tighter crop: the arm's upper links are cut off
        assert np.all(clouds["alt"][:, :3] >= lo - 1e-6) and np.all(clouds["alt"][:, :3] <= hi + 1e-6)
        assert clouds["base"][:, 2].max() > hi[2] + 0.05
        # colours: the cube's collision geom is robosuite's flat dark red, its visual one a lighter texture
        m = alt.sim.model
        cube = [g for g in range(m.ngeom) if m.geom_bodyid[g] == alt.task.cube]
        assert {int(m.geom_group[g]) for g in cube if m.geom_contype[g]} == {1}  # collision geoms observed
        assert abs(clouds["alt"][:, 3:].mean() - clouds["base"][:, 3:].mean()) > 0.1
    finally:
        base.close()
        alt.close()
    env = gym.make(GYM_IDS["rs-lift-alt"], tilt_deg=0.0, n_points=64)
    try:
        assert list(env.unwrapped.observer.intrinsics()) == list(ALT_CAMERAS)  # the variant through gymnasium too
    finally:
        env.close()
