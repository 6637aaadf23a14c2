"""The success rule (sdp.envs.success): the task's check held for K steps with the objects not in free flight."""

import numpy as np
import pytest

from sdp.envs import make_env
from sdp.envs.success import DEFAULT_RULE, HOLD1_RULE, HoldCounter, SuccessRule
from sdp.experts import make_expert


def test_hold_counter_needs_k_consecutive_supported_checks():
    c = HoldCounter(SuccessRule(hold_steps=3))
    flags = [(True, True), (True, True), (False, True), (True, False), (True, True), (True, True), (True, True)]
    out = [c.update(t + 1, chk, sup) for t, (chk, sup) in enumerate(flags)]
    assert out == [False, False, False, False, False, False, True]
    assert c.facts() == {"success": True, "success_step": 7, "success_hold1": True, "first_check_step": 1,
                         "phases": []}
    assert c.update(8, False, False)  # sticky once reached
    c.reset()
    assert not c.success and c.first_check_step is None and c.run == 0


def test_hold1_rule_is_the_instantaneous_check():
    c = HoldCounter(HOLD1_RULE)
    assert not c.update(1, False, False) and c.update(2, True, False)  # support not asked
    assert HOLD1_RULE.name == "hold-1" and DEFAULT_RULE.name == "hold-10+supported"


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_rule_refuses_bad_hold(bad):
    with pytest.raises(ValueError, match="hold_steps"):
        SuccessRule(hold_steps=bad)


def test_rule_from_seconds():
    assert SuccessRule.from_seconds(0.5).hold_steps == 10 and SuccessRule.from_seconds(0).hold_steps == 1
    with pytest.raises(ValueError, match="hold_s"):
        SuccessRule.from_seconds(-1)


def test_expert_lift_counts_only_after_the_hold():
    env = make_env("lift", tilt_deg=15.0, n_points=64, point_cloud=False)
    try:
        env.reset(seed=3)
        expert, checks = make_expert(env), []
        for _ in range(env.max_episode_steps):
            _, reward, terminated, truncated, info = env.step(expert.act())
            checks.append(info["check"])
            if terminated or truncated:
                break
        assert terminated and info["success"] and reward == 1.0
        first = checks.index(True)
        assert info["first_check_step"] == first + 1 and info["success_step"] == len(checks)
        assert len(checks) - first == DEFAULT_RULE.hold_steps and all(checks[first:])
        assert info["success_hold1"] and info["phases"] == ["grasped", "lifted"]
    finally:
        env.close()


def test_a_thrown_block_is_no_success():
    """A block shot upwards passes the height check in free flight: the check holds, the rule does not count it."""
    env = make_env("lift", tilt_deg=0.0, n_points=64, point_cloud=False, terminate_on_success=False)
    try:
        obs, _ = env.reset(seed=1)
        sim, task = env.sim, env.task
        j = sim.model.joint("cube_free").id
        sim.data.qvel[sim.model.jnt_dofadr[j] + 2] = 3.0  # 3 m/s up: about 45 cm of flight
        hold = np.concatenate([obs["ee_pos"][0], obs["ee_rot"][0].T.reshape(9), [-1.0]])[None]
        infos = [env.step(hold)[4] for _ in range(12)]
        assert sum(i["check"] for i in infos) >= DEFAULT_RULE.hold_steps  # high up for long enough
        assert not any(i["success"] for i in infos) and infos[-1]["success_hold1"]
        assert not task.supported(sim) or not task.success(sim)
    finally:
        env.close()


@pytest.mark.parametrize("task, phases", [("lift", ["grasped", "lifted"]), ("stack", ["grasped", "on_top"]),
                                          ("push", ["touched", "past_edge"]), ("bi-lift", ["held", "lifted"])])
def test_expert_episodes_reach_every_phase(task, phases):
    """The runner's records name the task's stages an episode reached (failure analysis), in the order reached."""
    from sdp.experts.policy import ExpertPolicy
    from sdp.rollouts.runner import run_episodes

    res = run_episodes(ExpertPolicy(2 if task.startswith("bi") else 1), task, tilts=[15.0], episodes=2, seed=0,
                       progress=False, env_kwargs={"point_cloud": False})
    for ep in res["episodes"]:
        assert ep["success"] and ep["success_hold1"] and set(phases) <= set(ep["phases"]), ep
        assert ep["first_check_step"] <= ep["success_step"] - DEFAULT_RULE.hold_steps + 1
    assert res["results"][0]["successes_hold1"] == 2
