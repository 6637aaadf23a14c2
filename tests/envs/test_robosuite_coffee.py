"""The robosuite task ``rs-coffee`` (Coffee built here, :mod:`sdp.envs.robosuite.scenes`): the scene's geometry, the
machine fixed in the table frame, the lid held open on a tilted table, the tilt protocol, the geometric success check
(pod in the holder and lid closed), the replay of an expert's actions, and collect -> validate -> train a few steps ->
evaluate one episode. tests/envs/test_tasks.py runs its generic checks on it too when robosuite is installed."""

import numpy as np
import pytest
from _robosuite_cases import (
    check_expert_replays,
    collect_and_validate,
    hold_action,
    robosuite_env,
    train_and_evaluate,
)

from sdp.envs import make_env
from sdp.envs.robosuite import INSTALL_HINT, available
from sdp.geometry.rotations import rot_x, rot_z

needs_robosuite = pytest.mark.skipif(not available(), reason=f"robosuite not installed ({INSTALL_HINT})")


@pytest.fixture(scope="module")
def env():
    yield from robosuite_env("rs-coffee", 30.0, point_cloud=False)


def _machine_pose(env) -> tuple[np.ndarray, np.ndarray]:
    """The machine's origin (3,) and rotation (3, 3) in the table frame."""
    p, R = env.sim.body_pose(env.task.machine)
    return env.table.to_table(p), env.table.R.T @ R


def _put_pod(env, dx: float = 0.0, height: float = 0.0, tilt: float = 0.0, lid: float = 0.0) -> bool:
    """The pod (free, velocities zero) on the holder's axis, moved ``dx`` along the machine's ``x``, its bottom
    ``height`` above the holder's floor, its axis tilted ``tilt`` radians about the machine's ``x``; the lid at
    ``lid`` radians; returns the success."""
    from sdp.envs.robosuite import scenes

    task, tab, c = env.task, env.table, scenes.COFFEE
    R = task.machine_R() @ rot_x(tilt)
    bottom = task.to_table(c.cup_centre + np.array([dx, 0.0, height]))
    env.sim.set_free_pose(task.pod_joint, tab.to_world(bottom + R[:, 2] * c.pod_height / 2), tab.R @ R)
    env.sim.data.qpos[task.hinge_qadr] = lid
    env.sim.forward()
    return task.success(env.sim)


@needs_robosuite
def test_scene_geometry():
    """The dimensions docs/benchmark.md states: a 17.3 x 20.1 x 22.1 cm body; a holder of 2.5 cm inner and 2.95 cm
    outer radius (16 wall boxes), 5.6 cm tall, its top under the closed lid; a 5.9 x 8.8 x 1.9 cm lid on a hinge along
    the machine's x, 0 to 120 degrees; a 4.62 cm pod with a 2.3 cm lip (2 mm of clearance each side), 6 g."""
    from sdp.envs.robosuite import scenes

    c = scenes.COFFEE
    e = make_env("rs-coffee", 0.0, n_points=256)
    try:
        obs, _ = e.reset(seed=0)
        m, task, sim = e.sim.model, e.task, e.sim
        names = {m.geom(g).name.split("machine_")[-1]: g for g in task.machine_geoms}
        np.testing.assert_allclose(m.geom_size[names["frame_body"]], [0.0865, 0.1005, 0.1105])
        np.testing.assert_allclose(m.geom_size[names["lid_plate"]], [0.0295, 0.044, 0.0095])
        walls = [g for n, g in names.items() if n.startswith("frame_cup_") and n != "frame_cup_floor"]
        assert len(walls) == 16
        p0, R0 = sim.data.xpos[task.machine], sim.data.xmat[task.machine].reshape(3, 3)
        axis = c.cup_centre[:2]
        for g in walls:  # each wall box's inner face 2.5 cm from the holder's axis, its outer 2.95 cm
            q = R0.T @ (sim.data.geom_xpos[g] - p0)
            r = float(np.hypot(*(q[:2] - axis)))
            thick = m.geom_size[g][0]
            assert r - thick == pytest.approx(0.025, abs=1e-9) and r + thick == pytest.approx(0.0295, abs=1e-9)
            assert q[2] + m.geom_size[g][2] == pytest.approx(c.lid_bottom, abs=1e-9)  # the rim under the lid
        assert 2 * m.geom_size[walls[0]][2] == pytest.approx(0.056)
        assert c.lip_radius + 0.002 == pytest.approx(c.cup_inner)
        pod = {m.geom(g).name.split("pod_")[-1]: m.geom_size[g].copy() for g in task.pod_geoms}
        np.testing.assert_allclose(pod["lip"][:2], [0.023, 0.004])
        assert 2 * pod["body"][1] + 2 * pod["lip"][1] == pytest.approx(0.0462)
        assert m.body_mass[task.pod] == pytest.approx(100.0 * np.pi * (0.02 ** 2 * 0.0382 + 0.023 ** 2 * 0.008),
                                                      rel=1e-6)
        jid = m.joint(e.sim.env.objects["machine"].joints[0]).id
        np.testing.assert_allclose(m.jnt_range[jid], [0.0, 2 * np.pi / 3])
        np.testing.assert_allclose(R0.T @ sim.data.xaxis[jid], [1.0, 0.0, 0.0], atol=1e-12)
        assert task.lid_angle(sim) == pytest.approx(2 * np.pi / 3, abs=0.01)  # open, on its (soft) limit
        pod_seen = np.linalg.norm(obs["point_cloud"][:, :3] - sim.data.xpos[task.pod], axis=1) < 0.04
        lid_seen = np.linalg.norm(obs["point_cloud"][:, :3] - sim.data.xpos[task.lid], axis=1) < 0.06
        assert pod_seen.sum() > 2 and lid_seen.sum() > 2  # the pod and the open lid are seen
        _, reward, terminated, _, info = e.step(hold_action(obs))
        assert reward == 0.0 and not terminated and {"pod_offset", "lid_angle_deg"} <= set(info)
    finally:
        e.close()


@needs_robosuite
def test_machine_stands_on_the_tilted_table_and_the_lid_stays_open(env):
    """The machine at its table-frame spot at every tilt; the open lid stays open under gravity for 2 s on a 30 degree
    top turned four ways (its hinge's dry friction), and nothing but the arm moves it."""
    for tilt in ((0.0, 0.0), (30.0, 0.0), (30.0, 90.0), (30.0, 180.0), (20.0, -135.0)):
        obs, _ = env.reset(seed=4, options={"tilt": tilt})
        p, R = _machine_pose(env)
        np.testing.assert_allclose(p, [0.0, -0.10, 0.0], atol=1e-9)
        np.testing.assert_allclose(R, rot_z(-np.pi / 6), atol=1e-9)
        a = hold_action(obs)
        for _ in range(40):
            _, _, _, _, info = env.step(a)
        assert info["lid_angle_deg"] == pytest.approx(120.0, abs=1.0), tilt


@needs_robosuite
def test_tilt_protocol(env):
    """Seed s: the same pod placement in the table frame at every tilt level, inside MimicGen's D0 ranges; the pod
    stands on the top."""
    facts = {}
    for tilt in (0.0, 15.0, 30.0):
        env.tilt_deg = tilt
        _, info = env.reset(seed=8)
        facts[tilt] = info
        p = env.table.to_table(env.sim.data.xpos[env.task.pod])
        np.testing.assert_allclose(p[:2], info["object_xy"], atol=3e-3)
        assert p[2] == pytest.approx(0.0462 / 2, abs=2e-3)
    a = facts[0.0]
    assert -0.13 <= a["object_xy"][0] <= -0.07 and 0.17 <= a["object_xy"][1] <= 0.23
    for tilt in (15.0, 30.0):
        assert facts[tilt]["object_xy"] == a["object_xy"]


@needs_robosuite
def test_success_is_the_pod_seated_under_the_closed_lid(env):
    env.reset(seed=1, options={"tilt": (30.0, 60.0)})
    assert _put_pod(env)
    assert _put_pod(env, dx=0.002) and _put_pod(env, height=0.015) and _put_pod(env, lid=np.deg2rad(14.0))
    assert not _put_pod(env, lid=np.deg2rad(16.0))  # the lid not closed
    assert not _put_pod(env, lid=2 * np.pi / 3)
    assert not _put_pod(env, height=0.025)  # not down in the holder
    assert not _put_pod(env, dx=0.01)  # beside the holder's axis
    assert not _put_pod(env, tilt=np.deg2rad(25.0))  # lying askew
    phases = env.task.phases(env.sim)
    assert set(phases) == {"grasped", "inserted", "closed"} and not phases["grasped"]


@needs_robosuite
def test_expert_actions_replay_to_the_same_success(env):
    check_expert_replays(env, 3, ("pod_offset", "pod_height", "lid_angle_deg"))


@needs_robosuite
def test_collect_validate_train_evaluate(tmp_path):
    """The whole pipeline on the task at tilt 30: two demos validate clean; a small policy trains two steps on them
    and its evaluation runs one episode per level through the runner."""
    data = tmp_path / "coffee.hdf5"
    collect_and_validate("rs-coffee", data, tilt=30.0)
    train_and_evaluate("rs-coffee", data, tmp_path / "run")
