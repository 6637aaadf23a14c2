"""The robosuite task ``rs-threading`` (Threading built here, :mod:`sdp.envs.robosuite.scenes`): the scene's geometry,
the ring fixed in the table frame, the tilt protocol, the geometric success check, the replay of an expert's actions,
and collect -> validate -> train a few steps -> evaluate one episode. tests/envs/test_tasks.py runs its generic checks
on it too when robosuite is installed."""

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
from sdp.geometry.rotations import rot_z

needs_robosuite = pytest.mark.skipif(not available(), reason=f"robosuite not installed ({INSTALL_HINT})")


@pytest.fixture(scope="module")
def env():
    yield from robosuite_env("rs-threading", 30.0, point_cloud=False)


def _put_needle(env, tip_past: float, lateral: float = 0.0, height: float = 0.0):
    """The needle (free, velocities zero) on the hole's axis with its tip ``tip_past`` beyond the ring's mid-plane,
    shifted ``lateral`` across the axis in the table plane and ``height`` along the normal; returns the success."""
    task, tab = env.task, env.table
    c, a = task.ring_frame()
    side = np.cross([0.0, 0.0, 1.0], a)
    R = np.stack([-a, np.cross([0.0, 0.0, 1.0], -a), [0.0, 0.0, 1.0]], axis=1)
    from sdp.envs.robosuite import scenes

    tip = c + a * tip_past + side * lateral + np.array([0.0, 0.0, height])
    env.sim.set_free_pose(task.needle_joint, tab.to_world(tip - R[:, 0] * scenes.NEEDLE.tip), tab.R @ R)
    env.sim.forward()
    return task.success(env.sim)


@needs_robosuite
def test_scene_geometry():
    """The dimensions docs/benchmark.md states: a 1 x 1 x 12 cm shaft on a 4 cm handle, 7.6 g; a 1.6 cm square hole
    in a 2.4 cm ring, 1 cm deep, its centre 18.8 cm above the top."""
    from sdp.envs.robosuite import scenes

    e = make_env("rs-threading", 0.0, n_points=256)
    try:
        obs, _ = e.reset(seed=0)
        m, task = e.sim.model, e.task
        size = {m.geom(g).name.split("needle_")[-1]: m.geom_size[g].copy() for g in task.needle_geoms}
        np.testing.assert_allclose(sorted(map(tuple, size.values())), [(0.02, 0.02, 0.02), (0.06, 0.005, 0.005)])
        assert m.body_mass[task.needle] == pytest.approx(100.0 * (0.04 ** 3 + 0.01 * 0.01 * 0.12), rel=1e-6)
        ring = [g for g in task.tripod_geoms if "ring" in m.geom(g).name]
        assert len(ring) == 4
        c, _ = task.ring_frame()
        assert c[2] == pytest.approx(0.188) and scenes.RING.hole_half == 0.008
        tab = e.table
        for g in ring:  # each bar's inner face lies 8 mm from the axis, its outer 12 mm
            p = tab.to_table(e.sim.data.geom_xpos[g]) - c
            half = m.geom_size[g]
            across = max(abs(p[0]), abs(p[2]))  # the hole's axis is the table's y: bars off it along x or z
            thick = half[2] if abs(p[2]) > abs(p[0]) else half[1]
            assert across - thick == pytest.approx(0.008, abs=1e-9) and across + thick == pytest.approx(0.012)
        near = np.linalg.norm(obs["point_cloud"][:, :3] - e.sim.data.xpos[task.needle], axis=1) < 0.06
        ring_seen = np.linalg.norm(obs["point_cloud"][:, :3] - tab.to_world(c), axis=1) < 0.03
        assert near.sum() > 5 and ring_seen.sum() > 2  # the needle and the ring are seen
        _, reward, terminated, _, info = e.step(hold_action(obs))
        assert reward == 0.0 and not terminated and {"tip_past_ring", "ring_offset"} <= set(info)
    finally:
        e.close()


@needs_robosuite
def test_ring_stands_on_the_tilted_table(env):
    for tilt in ((0.0, 0.0), (30.0, 0.0), (30.0, 90.0), (20.0, -135.0)):
        env.reset(seed=4, options={"tilt": tilt})
        tab, task = env.table, env.task
        p, R = env.sim.body_pose(task.tripod)
        np.testing.assert_allclose(tab.to_table(p), [0.0, -0.15, 0.0], atol=1e-9)
        np.testing.assert_allclose(tab.R.T @ R, rot_z(np.pi / 2), atol=1e-9)


@needs_robosuite
def test_tilt_protocol(env):
    """Seed s: the same needle placement in the table frame at every tilt level, inside MimicGen's D0 ranges; the
    needle rests on the top."""
    facts = {}
    for tilt in (0.0, 15.0, 30.0):
        env.tilt_deg = tilt
        _, info = env.reset(seed=8)
        facts[tilt] = info
        p = env.table.to_table(env.sim.data.xpos[env.task.needle])
        np.testing.assert_allclose(p[:2], info["object_xy"], atol=3e-3)
    a = facts[0.0]
    assert -0.2 <= a["object_xy"][0] <= -0.05 and 0.15 <= a["object_xy"][1] <= 0.25
    assert 5 * np.pi / 6 <= a["object_yaw"] <= 7 * np.pi / 6
    for tilt in (15.0, 30.0):
        assert facts[tilt]["object_xy"] == a["object_xy"] and facts[tilt]["object_yaw"] == a["object_yaw"]


@needs_robosuite
def test_success_is_the_shaft_through_the_hole(env):
    env.reset(seed=1, options={"tilt": (30.0, 60.0)})
    assert _put_needle(env, 0.03)
    assert _put_needle(env, 0.03, lateral=0.006) and _put_needle(env, 0.03, height=-0.006)
    assert not _put_needle(env, 0.015)  # the tip short of TIP_PAST
    assert not _put_needle(env, -0.01)  # before the ring
    assert not _put_needle(env, 0.03, lateral=0.02)  # beside the ring
    assert not _put_needle(env, 0.03, height=0.015)  # over it
    assert not _put_needle(env, 0.16)  # all of it beyond: the handle went through, not the shaft


@needs_robosuite
def test_expert_actions_replay_to_the_same_success(env):
    check_expert_replays(env, 3, ("tip_past_ring", "ring_offset"))


@needs_robosuite
def test_collect_validate_train_evaluate(tmp_path):
    """The whole pipeline on the task at tilt 30: two demos validate clean; a small policy trains two steps on them
    and its evaluation runs one episode per level through the runner."""
    data = tmp_path / "thr.hdf5"
    collect_and_validate("rs-threading", data, tilt=30.0)
    train_and_evaluate("rs-threading", data, tmp_path / "run")
