"""``sdp tasks`` and ``sdp collect`` through the CLI entry point."""

import json

import h5py

from sdp.cli import main
from sdp.envs import EMBEDDED_TASKS, GYM_IDS, TASKS


def test_sdp_tasks_lists_every_task(capsys):
    assert main(["tasks"]) == 0
    out = capsys.readouterr().out
    for t in TASKS:
        assert t in out
    assert main(["tasks", "--json"]) == 0
    infos = json.loads(capsys.readouterr().out.split("\n\n")[0])
    assert [i["name"] for i in infos] == list(TASKS) and len(EMBEDDED_TASKS) == 6 and TASKS[:6] == EMBEDDED_TASKS
    assert {i["n_arms"] for i in infos} == {1, 2} and all(i["max_episode_steps"] >= 200 for i in infos)
    assert set(GYM_IDS.values()) == {i["gym_id"] for i in infos}


def test_sdp_collect(tmp_path, capsys):
    out = tmp_path / "push.hdf5"
    code = main(["collect", "--task", "push", "--episodes", "1", "--tilt", "30", "--out", str(out), "--seed", "5",
                 "--n-points", "64", "--no-progress"])
    assert code == 0
    assert "1 demos" in capsys.readouterr().out
    with h5py.File(out, "r") as f:
        assert json.loads(f["data"].attrs["env_args"])["tilt_deg"] == 30.0
        assert f["data/demo_0/obs/point_cloud"].shape[1:] == (64, 6)
    assert main(["collect", "--task", "push", "--episodes", "1", "--out", str(out)]) == 2  # exists: refused
    assert main(["collect", "--task", "nope", "--episodes", "1", "--out", str(tmp_path / "x.hdf5")]) == 2


def test_gym_make():
    import gymnasium as gym

    env = gym.make(GYM_IDS["lever"], tilt_deg=15.0, point_cloud=False)
    try:
        obs, info = env.reset(seed=0)
        assert obs["ee_pos"].shape == (1, 3) and "success" in info
        assert env.spec.max_episode_steps == 250
    finally:
        env.close()
