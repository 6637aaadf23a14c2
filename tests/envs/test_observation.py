"""Point-cloud geometry of the rendered observations: points lie on the known shapes, no table survives, the cloud
follows the table, and the pipeline is deterministic."""

import mujoco
import numpy as np
import pytest

from sdp.envs import make_env

TOL = 0.003  # metres


def surface_distance(sim, points, geoms):
    """Distance (m) of each point to the nearest surface among ``geoms`` (boxes and cylinders)."""
    m, d = sim.model, sim.data
    best = np.full(len(points), np.inf)
    for g in geoms:
        R, c, size = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g], m.geom_size[g]
        q = (points - c) @ R  # geom frame
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            e = np.abs(q) - size
            outside = np.linalg.norm(np.maximum(e, 0), axis=1)
            dist = outside + np.minimum(e.max(axis=1), 0) * -1 * (outside == 0)
        elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER:
            r, h = size[0], size[1]
            dr, dz = np.linalg.norm(q[:, :2], axis=1) - r, np.abs(q[:, 2]) - h
            outside = np.hypot(np.maximum(dr, 0), np.maximum(dz, 0))
            dist = np.where(outside > 0, outside, -np.maximum(dr, dz))
        else:
            continue
        best = np.minimum(best, np.abs(dist))
    return best


@pytest.fixture(scope="module")
def lift_env():
    env = make_env("lift", 30.0, n_points=1024)
    yield env
    env.close()


@pytest.mark.parametrize("tilt", [(0.0, 0.0), (25.0, 70.0)])
def test_points_lie_on_object_and_gripper_surfaces(lift_env, tilt):
    obs, _ = lift_env.reset(seed=2, options={"tilt": tilt})
    sim = lift_env.sim
    pc = obs["point_cloud"].astype(np.float64)
    geoms = sim.gripper_geoms[0] | lift_env.task.cube_geoms
    dist = surface_distance(sim, pc[:, :3], geoms)
    assert np.percentile(dist, 99) < TOL and dist.max() < 2 * TOL, f"max {dist.max():.4f} m off the shapes"
    on_cube = surface_distance(sim, pc[:, :3], lift_env.task.cube_geoms) < TOL
    assert on_cube.sum() > 50
    red = pc[on_cube, 3:]
    assert np.all((red[:, 0] > 2 * red[:, 1]) & (red[:, 0] > 2 * red[:, 2])
                  & (red[:, 0] > 0.2)), "cube points should be red"
    assert np.all((pc[:, 3:] >= 0) & (pc[:, 3:] <= 1))


def test_no_table_points_and_cloud_follows_table(lift_env):
    centroids = []
    for tilt in [(0.0, 0.0), (28.0, -120.0), (20.0, 45.0)]:
        obs, _ = lift_env.reset(seed=6, options={"tilt": tilt})
        tab = lift_env.table
        pc = obs["point_cloud"].astype(np.float64)
        local = tab.to_table(pc[:, :3])
        assert local[:, 2].min() > lift_env.observer.plane_threshold - 1e-6, "a table point survived"
        cube = surface_distance(lift_env.sim, pc[:, :3], lift_env.task.cube_geoms) < TOL
        centroids.append(local[cube].mean(axis=0))
        # the cube's points sit on top of the tilted table, in the table frame: 0 < z < 5 cm
        assert 0.0 < local[cube, 2].min() and local[cube, 2].max() < 0.051
    c = np.array(centroids)
    assert np.abs(c - c[0]).max() < 0.012, f"cube centroid in the table frame moved: {c}"
    # and in the world frame it did move with the table
    assert np.abs(lift_env.table.to_world(c[2]) - c[2]).max() > 0.005


def test_pipeline_is_deterministic_and_timed(lift_env):
    o1, _ = lift_env.reset(seed=1)
    o2, _ = lift_env.reset(seed=1)
    np.testing.assert_array_equal(o1["point_cloud"], o2["point_cloud"])
    t = lift_env.observer.timings
    assert set(t) >= {"render", "points", "fps", "total"} and t["total"] > 0
    assert lift_env.observer.n_raw > 1024


def test_two_arm_cloud_has_both_grippers():
    env = make_env("bi-lift", 15.0, n_points=512)
    try:
        obs, _ = env.reset(seed=0)
        pc = obs["point_cloud"][:, :3].astype(np.float64)
        assert pc.shape == (512, 3)
        for i in range(2):
            near = surface_distance(env.sim, pc, env.sim.gripper_geoms[i]) < TOL
            assert near.sum() > 30
        box = surface_distance(env.sim, pc, env.task.box_geoms) < TOL
        assert box.sum() > 100
    finally:
        env.close()


def test_renders_headless_even_if_mujoco_was_imported_first(tmp_path):
    """MuJoCo picks its GL backend at import; the renderer follows MUJOCO_GL (egl) even when MuJoCo came first."""
    import os
    import subprocess
    import sys

    code = ("import mujoco\nimport sdp\nfrom sdp.envs import make_env\n"
            "env = make_env('lift', 0.0, n_points=64)\nobs, _ = env.reset(seed=0)\n"
            "print(obs['point_cloud'].shape, float(abs(obs['point_cloud']).sum()) > 0)\nenv.close()\n")
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().endswith("(64, 6) True")
