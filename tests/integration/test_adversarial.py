"""The sample-based reward learners' pieces against the simulator on the tiny preset: the cached
planner probabilities at demonstrated states equal the planner's own, and the learners' records
carry their diagnostics."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drive_il.algos.base import Demos


@pytest.fixture(scope="module")
def demos(tiny_expert_episodes) -> Demos:
    trajs = tuple(e.trajectory for e in tiny_expert_episodes[:2])
    return Demos(trajs, expert="fast", preset="tiny", obs_type="features")


@pytest.mark.parametrize("soft", [0.0, 0.5])
def test_cached_probabilities_are_the_planners(demos, soft):
    from drive_il.algos.reward import sampling as smp
    from drive_il.algos.reward.planner_policy import planner_policy
    from drive_il.data.rollout import replay
    from drive_il.envs import make_env
    from drive_il.planners.config import LinearReward, PlannerConfig

    cfg = PlannerConfig(gamma=0.9, lookahead_steps=2, lookahead_radius=50.0, temperature=0.5,
                        soft_vi=soft)  # fmt: skip
    reward = LinearReward.from_dict(
        {"collision": -2.0, "speed": 0.4, "right_lane": 0.3, "ttc_risk": -0.5, "lane_change": -0.1}
    )
    grid = smp.demo_grid(demos.trajectories, "tiny", cfg)
    cached = smp.cached_probs(reward, grid, cfg)
    policy = planner_policy(reward, cfg, "check")
    env = make_env("tiny")
    live = [
        policy.action_probs(obs, env) for tr in demos.trajectories for _, obs in replay(env, tr)
    ]
    env.close()
    np.testing.assert_allclose(cached, np.array(live), atol=1e-6)


def test_gcl_records_the_effective_sample_size(demos):
    from drive_il.algos.reward import gcl

    res = gcl.train(gcl.GCLConfig.fast(), demos, seed=0)
    assert [r["iteration"] for r in res.records] == [1, 2]
    for r in res.records:
        assert 1.0 <= r["ess"] <= r["set_size"] == 2 + len(demos)
        assert 0.0 <= r["demo_weight_share"] <= 1.0 and np.isfinite(r["log_z"])
    assert (
        res.env_steps == demos.steps + sum(r["env_steps"] for r in res.records[-1:]) - demos.steps
    )
    assert res.summary()["final_ess"] == res.records[-1]["ess"]


@pytest.mark.parametrize("variant", ["gail", "airl"])
def test_adversarial_records_the_discriminator_accuracy(demos, variant):
    from drive_il.algos.reward import adversarial

    cfg = dataclasses.replace(adversarial.AdversarialConfig.fast(), variant=variant)
    res = adversarial.train(cfg, demos, seed=0)
    assert len(res.records) == 2 and res.algo == variant
    for r in res.records:
        assert 0.0 <= r["disc_accuracy"] <= 1.0 and 0.0 <= r["disc_accuracy_after"] <= 1.0
    # level demo-min: the reward driving the planner is 0 at its smallest demonstrated step
    from drive_il.algos.reward.model import reward_from_state

    reward = reward_from_state(res.model["reward"])
    phi = np.concatenate([tr.features for tr in demos.trajectories])
    assert float(reward(phi).min()) == pytest.approx(0.0, abs=1e-6)  # features stored float32
    # the env-step budget stops training after the round that reaches it
    cfg = dataclasses.replace(cfg, env_step_budget=1)
    res = adversarial.train(cfg, demos, seed=0)
    assert len(res.records) == 1 and res.stats["stop"] == "env_step_budget"
