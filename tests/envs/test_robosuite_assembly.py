"""The robosuite task ``rs-three-piece-assembly`` (built here, :mod:`sdp.envs.robosuite.scenes`): the pieces'
geometry and clearances, the base fixed in the table frame, the tilt protocol, the geometric success check, the replay
of an expert's actions, and collect -> validate -> train a few steps -> evaluate. tests/envs/test_tasks.py runs its
generic checks on it too when robosuite is installed."""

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
    yield from robosuite_env("rs-three-piece-assembly", 30.0, point_cloud=False)


def _assemble(env, d1=(0.0, 0.0, 0.0), yaw1=0.0, d2=(0.0, 0.0, 0.0), yaw2=0.0) -> bool:
    """Piece 1 in the hole and piece 2 on it, moved by ``d1``/``d2`` (table frame) and turned by ``yaw1``/``yaw2``
    from the seated poses; returns the success (geometry only: no physics step)."""
    from sdp.envs.robosuite import scenes

    task, tab, sim = env.task, env.table, env.sim
    z = scenes.ASSEMBLY
    sim.set_free_pose(task.joints[0], tab.to_world(np.asarray(d1)), tab.R @ rot_z(yaw1))
    p2 = rot_z(yaw1) @ np.array([0.0, 0.0, z.slab_height]) + np.asarray(d1) + np.asarray(d2)
    sim.set_free_pose(task.joints[1], tab.to_world(p2), tab.R @ rot_z(yaw1 + yaw2))
    sim.forward()
    return task.success(sim)


@needs_robosuite
def test_scene_geometry():
    """The clearances docs/benchmark.md states: the slab 6 mm on each side in the hole, the ridge 3 mm in the slot."""
    e = make_env("rs-three-piece-assembly", 0.0, n_points=256)
    try:
        obs, _ = e.reset(seed=0)
        m, task = e.sim.model, e.task
        size = {m.geom(g).name.split("_", 2)[-1]: m.geom_size[g].copy()
                for g in set().union(*task.piece_geoms)}
        hole_half = min(abs(m.geom_pos[g][k]) - m.geom_size[g][k] for g in range(m.ngeom)
                        if m.geom_bodyid[g] == task.base and m.geom_contype[g] for k in (0, 1)
                        if abs(m.geom_pos[g][k]) > 1e-6)
        assert hole_half - size["slab"][0] == pytest.approx(0.006, abs=1e-9)
        walls = [g for g in task.piece_geoms[1] if "wall" in m.geom(g).name]
        slot_half = min(abs(m.geom_pos[g][1]) - m.geom_size[g][1] for g in walls)
        assert slot_half - size["ridge"][1] == pytest.approx(0.003, abs=1e-9)
        for k, mass in ((0, 0.0590), (1, 0.1408)):
            assert m.body_mass[task.pieces[k]] == pytest.approx(mass, abs=5e-4)
        for body in task.pieces:  # both pieces seen
            assert (np.linalg.norm(obs["point_cloud"][:, :3] - e.sim.data.xpos[body], axis=1) < 0.08).sum() > 5
        _, reward, terminated, _, info = e.step(hold_action(obs))
        assert reward == 0.0 and not terminated and {"piece1_offset", "piece2_offset"} <= set(info)
    finally:
        e.close()


@needs_robosuite
def test_base_stands_on_the_tilted_table_and_pieces_do_not_overlap(env):
    for seed, tilt in enumerate(((0.0, 0.0), (30.0, 0.0), (30.0, 90.0), (20.0, -135.0))):
        _, info = env.reset(seed=seed, options={"tilt": tilt})
        tab, task = env.table, env.task
        p, R = env.sim.body_pose(task.base)
        np.testing.assert_allclose(tab.to_table(p), 0.0, atol=1e-9)
        np.testing.assert_allclose(tab.R.T @ R, np.eye(3), atol=1e-9)
        xy = [np.zeros(2), np.asarray(info["piece1_xy"]), np.asarray(info["piece2_xy"])]
        halves = (0.095, 0.051, 0.06)
        for i in range(3):
            for j in range(i + 1, 3):
                assert np.any(np.abs(xy[i] - xy[j]) > halves[i] + halves[j])


@needs_robosuite
def test_tilt_protocol(env):
    facts = {}
    for tilt in (0.0, 15.0, 30.0):
        env.tilt_deg = tilt
        _, facts[tilt] = env.reset(seed=8)
        for k in (1, 2):
            p = env.table.to_table(env.sim.data.xpos[env.task.pieces[k - 1]])
            np.testing.assert_allclose(p[:2], facts[tilt][f"piece{k}_xy"], atol=3e-3)
            assert abs(p[2]) < 3e-3  # resting on the top
    a = facts[0.0]
    assert -0.22 <= a["piece1_xy"][0] <= 0.14 and a["piece1_yaw"] == pytest.approx(np.pi / 2)
    for tilt in (15.0, 30.0):
        assert all(facts[tilt][k] == a[k] for k in ("piece1_xy", "piece2_xy", "piece1_yaw", "piece2_yaw"))


@needs_robosuite
def test_success_is_both_pieces_seated(env):
    env.reset(seed=1, options={"tilt": (30.0, 45.0)})
    assert _assemble(env)
    assert _assemble(env, yaw1=np.pi / 2, yaw2=np.pi)  # the square slab any way round, the slot either way
    assert _assemble(env, d1=(0.005, -0.005, 0.0), d2=(0.0, 0.006, 0.0))
    assert not _assemble(env, d1=(0.012, 0.0, 0.0))  # piece 1 off the hole's centre
    assert not _assemble(env, d1=(0.0, 0.0, 0.01))  # ... above the table
    assert not _assemble(env, yaw1=np.deg2rad(10.0))  # ... turned in the hole
    assert not _assemble(env, yaw2=np.pi / 2)  # the slot across the ridge
    assert not _assemble(env, d2=(0.0, 0.0, 0.01))  # piece 2 not down on the slab


@needs_robosuite
def test_expert_actions_replay_to_the_same_success(env):
    check_expert_replays(env, 1, ("piece1_offset", "piece2_offset"), steep=False)


@needs_robosuite
def test_collect_validate_train_evaluate(tmp_path):
    """Two demos at tilt 30 validate clean; a small policy trains two steps on them and is evaluated."""
    data = tmp_path / "asm.hdf5"
    collect_and_validate("rs-three-piece-assembly", data, tilt=30.0)
    train_and_evaluate("rs-three-piece-assembly", data, tmp_path / "run", tilts=(30.0,))
