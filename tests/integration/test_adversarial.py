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


# -- the PPO generator ---------------------------------------------------------------------------
def test_ppo_generator_steps_carry_the_rollouts_features(demos):
    """A PPO generator step's phi(s, a) is the one a rollout records for the same step."""
    from drive_il.algos.reward.ppo_generator import phi_info
    from drive_il.envs import make_env

    env = phi_info(make_env("tiny"))
    for tr in demos.trajectories:
        env.reset(seed=tr.seed)
        for t, a in enumerate(tr.acts):
            obs, _, terminated, truncated, info = env.step(int(a))
            np.testing.assert_allclose(obs, tr.obs[t + 1], atol=1e-6)
            np.testing.assert_array_equal(info["phi"], tr.features[t])
        assert terminated == tr.terminated and truncated == tr.truncated
    env.close()


def _ppo_config(variant: str, **changes):
    from drive_il.algos.reward.adversarial import AdversarialConfig

    return dataclasses.replace(
        AdversarialConfig.fast(), variant=variant, generator="ppo", env_step_budget=70, **changes
    )


@pytest.mark.parametrize("variant", ["gail", "airl"])
def test_ppo_generator_trains_saves_and_loads_as_a_policy(demos, variant, tmp_path):
    from drive_il.algos import registry
    from drive_il.algos.peers.common import ImitationPolicy, round_policy
    from drive_il.algos.reward import adversarial
    from drive_il.algos.reward.model import reward_from_state
    from drive_il.checkpoints import load_checkpoint

    cfg = _ppo_config(variant, ppo_snapshot_every=1)
    res = adversarial.train(cfg, demos, seed=0)
    # 70 // (2 x 16) = 2 rounds: the budget is never exceeded
    assert [r["env_steps"] for r in res.records] == [32, 64] and res.env_steps == 64
    assert res.stats["generator"] == "ppo" and res.stats["stop"] == "env_step_budget"
    for r in res.records:
        assert 0.0 <= r["disc_accuracy"] <= 1.0 and 0.0 <= r["disc_accuracy_after"] <= 1.0
        assert r["episodes"] >= 1 and 0.0 <= r["sample_crash_rate"] <= 1.0  # 8-step episodes
        assert 0.0 <= r["demo_agreement"] <= 1.0 and 0.0 < r["policy_entropy"] <= np.log(5)
    curves = adversarial.bench_curves(res)
    assert [c["x"] for c in curves] == [[32, 64], [32, 64]]
    # the policy is the actor on the observation alone, saved and loaded like any model
    assert isinstance(res.policy, ImitationPolicy)
    path = res.save(tmp_path / f"{variant}.pt")
    ckpt = load_checkpoint(path)
    assert ckpt["kind"] == variant and ckpt["model"]["generator"] == "ppo"
    policy = registry.load_model(path)
    obs = np.concatenate([tr.obs[:-1] for tr in demos.trajectories])
    np.testing.assert_allclose(policy.batch_probs(obs), res.policy.batch_probs(obs))
    p = policy.action_probs(obs[0], None)
    assert p.shape == (5,) and p.sum() == pytest.approx(1.0)
    # the last round's snapshot is the final policy; the first differs from it
    assert [s["env_steps"] for s in ckpt["model"]["round_policies"]] == [32, 64]
    last = round_policy(ckpt["model"], -1, "last")
    np.testing.assert_allclose(last.batch_probs(obs), policy.batch_probs(obs))
    assert not np.allclose(
        round_policy(ckpt["model"], 0, "r1").batch_probs(obs), last.batch_probs(obs)
    )
    # level demo-min: the saved discriminator reward is 0 at its smallest demonstrated step
    reward = reward_from_state(ckpt["model"]["disc_reward"])
    phi = np.concatenate([tr.features for tr in demos.trajectories])
    assert float(reward(phi).min()) == pytest.approx(0.0, abs=1e-6)


def test_ppo_generator_is_deterministic_in_its_seed(demos):
    import torch

    from drive_il.algos.reward import adversarial

    cfg = _ppo_config("airl")
    before = (torch.random.get_rng_state(), np.random.get_state()[1].copy())  # noqa: NPY002
    runs = [adversarial.train(cfg, demos, seed=s) for s in (0, 0, 1)]
    # the caller's global generators are untouched
    assert torch.equal(torch.random.get_rng_state(), before[0])
    np.testing.assert_array_equal(np.random.get_state()[1], before[1])  # noqa: NPY002

    def strip(res):
        return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in res.records]

    assert strip(runs[0]) == strip(runs[1]) and strip(runs[0]) != strip(runs[2])
    a, b = (r.model["state_dict"] for r in runs[:2])
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_ppo_generator_through_the_command_line(tmp_path):
    """``drive-il train gail --generator ppo`` writes a model that ``drive-il eval`` runs as a
    policy (the console script, on the tiny preset)."""
    import json
    import subprocess
    import sys

    def console(*args: str) -> dict:
        p = subprocess.run(
            [sys.executable, "-m", "drive_il", *args, "--json", "--quiet"],
            capture_output=True, text=True, timeout=300, cwd=tmp_path,
        )  # fmt: skip
        assert p.returncode == 0, p.stderr
        return json.loads(p.stdout)

    train = console(
        "train", "gail", "--generator", "ppo", "--preset", "tiny", "--expert", "fast",
        "--episodes", "2", "--env-step-budget", "32", "--ppo-n-envs", "2", "--ppo-n-steps", "16",
        "--ppo-batch-size", "16", "--ppo-hidden-sizes", "16", "--ppo-disc-batch-size", "8",
        "--ppo-disc-steps", "3", "--out", "m.pt",
    )  # fmt: skip
    assert train["generator"] == "ppo" and train["env_steps"] == 32 and train["rounds"] == 1
    ev = console("eval", "m.pt", "--preset", "tiny", "--episodes", "2")
    assert ev["episodes"] == 2 and ev["first_seed"] == 1_000_000 and np.isfinite(ev["return"])
