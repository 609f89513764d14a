"""Guided cost learning's importance-sampled partition function, GAIL's and AIRL's discriminator
forms, the PPO generator's reward on scripted steps, the cached planner values, and the configs'
bad input (milliseconds)."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
import torch

from drive_il.algos.base import Demos
from drive_il.algos.registry import get
from drive_il.algos.reward import sampling as smp
from drive_il.algos.reward.adversarial import (
    AdversarialConfig,
    DiscSchedule,
    Transitions,
    check_demos,
    disc_logits,
)
from drive_il.algos.reward.adversarial import train as train_adversarial
from drive_il.algos.reward.gcl import GCLConfig
from drive_il.errors import DriveILError


def _tree(rng: np.random.Generator, horizon: int = 3, n_actions: int = 2):
    """Every action sequence of a tiny tree MDP, its return, and a per-step sampler."""
    r = rng.normal(size=(horizon, n_actions))
    probs = rng.dirichlet(np.full(n_actions, 5.0), size=horizon)
    paths = np.array(list(itertools.product(range(n_actions), repeat=horizon)))
    returns = r[np.arange(horizon), paths].sum(1)
    log_q = np.log(probs[np.arange(horizon), paths]).sum(1)
    return r, probs, paths, returns, log_q


def test_log_partition_is_exact_when_the_proposal_is_the_maxent_distribution(rng):
    _, _, _, returns, _ = _tree(rng)
    log_z = float(np.log(np.exp(returns).sum()))
    log_p = returns - log_z  # q = exp(R) / Z: every weight equals Z
    idx = rng.integers(len(returns), size=7)
    est = smp.log_partition(torch.tensor(returns[idx]), torch.tensor(log_p[idx]))
    assert float(est.log_z) == pytest.approx(log_z, abs=1e-12)
    assert est.ess == pytest.approx(7.0)
    np.testing.assert_allclose(est.weights, np.full(7, 1 / 7))


def test_log_partition_matches_the_exact_value_on_a_tiny_tree(rng):
    r, probs, _, returns, _ = _tree(rng)
    exact = float(np.log(np.exp(returns).sum()))
    m = 200_000
    acts = np.stack([rng.choice(2, size=m, p=probs[t]) for t in range(3)], axis=1)
    ret = r[np.arange(3), acts].sum(1)
    lq = np.log(probs[np.arange(3), acts]).sum(1)
    est = smp.log_partition(torch.tensor(ret), torch.tensor(lq))
    w = np.exp(ret - lq)
    se = w.std() / w.mean() / np.sqrt(m)  # delta-method standard error of log(mean w)
    assert float(est.log_z) == pytest.approx(exact, abs=4 * se)
    assert se < 0.01
    assert 0 < est.ess <= m
    # its gradient in the returns is the self-normalized weights (what GCL's update uses)
    rt = torch.tensor(ret[:50], requires_grad=True)
    e2 = smp.log_partition(rt, torch.tensor(lq[:50]))
    e2.log_z.backward()
    np.testing.assert_allclose(rt.grad.numpy(), e2.weights, rtol=1e-10)


def test_kish_ess_and_the_demonstration_mixture():
    assert smp.kish_ess(np.zeros(4)) == pytest.approx(4.0)
    assert smp.kish_ess(np.array([0.0, -1000.0])) == pytest.approx(1.0)
    assert smp.kish_ess(np.array([])) == 0.0
    # 2 samples, 1 demonstration: q = (2 q_theta + 1 q_D) / 3, q_D of a sample is 0
    out = smp.mixture_log_density([-3.0, -4.0], [-5.0], [0.0])
    np.testing.assert_allclose(out[:2], [np.log(2 / 3) - 3.0, np.log(2 / 3) - 4.0])
    assert out[2] == pytest.approx(np.log(2 / 3 * np.exp(-5.0) + 1 / 3))


def test_batched_value_iteration_matches_one_mdp_at_a_time(rng):
    from drive_il.planners.vi import value_iteration

    n, s, a, sweeps = 3, 12, 5, 6
    r = rng.normal(size=(n, s, a))
    nxt = rng.integers(s, size=(n, s, a))
    done = rng.random((n, s)) < 0.3
    for soft in (0.0, 0.7):
        q, v = value_iteration(r, nxt, done, 0.9, sweeps, soft)
        for i in range(n):
            qi, vi = value_iteration(r[i], nxt[i], done[i], 0.9, sweeps, soft=soft)
            np.testing.assert_array_equal(v[i], vi)
            np.testing.assert_array_equal(q[i], qi)
        # one sweep by hand: Q = R + gamma (1 - done[s']) V[s'] with V = max_a R (hard case)
        if soft == 0.0:
            q2, _ = value_iteration(r, nxt, done, 0.9, 2)
            v1 = r.max(axis=2)
            i, s_, a_ = 1, 4, 2
            j = nxt[i, s_, a_]
            assert q2[i, s_, a_] == pytest.approx(r[i, s_, a_] + 0.9 * (1 - done[i, j]) * v1[i, j])


def test_segment_sums_and_log_density():
    x = torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0])
    np.testing.assert_allclose(smp.segment_sums(x, [2, 0, 3]).numpy(), [3.0, 0.0, 12.0])
    p = np.array([[0.5, 0.5, 0, 0, 0], [0.0, 1.0, 0, 0, 0]])
    np.testing.assert_allclose(smp.log_density(p, np.array([0, 2])), [np.log(0.5), np.log(1e-12)])


def _nets():
    from drive_il.algos.reward.nets import reward_net

    torch.manual_seed(0)
    return reward_net((4,), 0.0), reward_net((3,), 0.0, n_features=6)


def _batch(rng: np.random.Generator, n: int = 7) -> Transitions:
    from drive_il.spaces import N_FEATURES

    def t(x):
        return torch.as_tensor(x, dtype=torch.float32)

    return Transitions(
        phi=t(rng.random((n, N_FEATURES))),
        obs=t(rng.normal(size=(n, 6))),
        next_obs=t(rng.normal(size=(n, 6))),
        done=t(rng.random(n) < 0.3),
        log_pi=t(np.log(rng.uniform(0.05, 1.0, size=n))),
    )


def test_airl_discriminator_is_exp_f_over_exp_f_plus_pi(rng):
    g, h = _nets()
    x = _batch(rng)
    gamma = 0.9
    with torch.no_grad():
        logit = disc_logits("airl", g, h, x, gamma)
        f = g(x.phi) + gamma * (1 - x.done) * h(x.next_obs) - h(x.obs)
        pi = torch.exp(x.log_pi)
        d = torch.exp(f) / (torch.exp(f) + pi)
    np.testing.assert_allclose(torch.sigmoid(logit).numpy(), d.numpy(), rtol=1e-5)
    # a terminal transition carries no potential of its successor
    x.done[:] = 1.0
    with torch.no_grad():
        np.testing.assert_allclose(
            disc_logits("airl", g, h, x, gamma).numpy(),
            (g(x.phi) - h(x.obs) - x.log_pi).numpy(),
            rtol=1e-6,
        )


def test_gail_reward_is_log_d_minus_log_one_minus_d(rng):
    d, _ = _nets()
    x = _batch(rng)
    with torch.no_grad():
        logit = disc_logits("gail", d, None, x, 0.9)
        p = torch.sigmoid(logit)
        np.testing.assert_allclose((torch.log(p) - torch.log1p(-p)).numpy(), d(x.phi).numpy(), 1e-4)


# -- bad input -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "changes, message",
    [
        ({"generator": "nosuch"}, "unknown generator 'nosuch'"),
        ({"env_step_budget": 0}, "env_step_budget must be >= 1"),
        ({"env_step_budget": -5}, "env_step_budget must be >= 1"),
        ({"generator": "ppo", "env_step_budget": 0}, "env_step_budget must be >= 1"),
        ({"generator": "ppo", "env_step_budget": 1023}, "cover one PPO rollout .* = 1024"),
        ({"ppo_n_envs": 0}, "ppo_n_envs must be >= 1"),
        ({"ppo_n_envs": 10_001}, "ppo_n_envs must be <= 10000"),
        ({"ppo_n_steps": 0}, "ppo_n_steps must be >= 1"),
        ({"ppo_epochs": 0}, "ppo_epochs must be >= 1"),
        ({"ppo_batch_size": 1}, "ppo_batch_size must lie in 2 .. "),
        ({"ppo_batch_size": 2048}, "ppo_batch_size must lie in 2 .. "),
        ({"ppo_lr": 0.0}, "ppo_lr must be > 0"),
        ({"ppo_ent_coef": -0.1}, "ppo_ent_coef must be >= 0"),
        ({"ppo_gamma": 0.0}, "ppo_gamma must lie in"),
        ({"ppo_gamma": 1.5}, "ppo_gamma must lie in"),
        ({"ppo_hidden_sizes": ()}, "ppo_hidden_sizes must be positive"),
        ({"ppo_activation": "gelu"}, "unknown ppo_activation 'gelu'"),
        ({"ppo_snapshot_every": -1}, "ppo_snapshot_every must be >= 0"),
        ({"variant": "wgail"}, "unknown variant"),
        ({"batch_size": 0}, "batch_size must be >= 1"),
        ({"ppo_disc_steps": 0}, "ppo_disc_steps must be >= 1"),
        ({"ppo_disc_batch_size": 0}, "ppo_disc_batch_size must be >= 1"),
        ({"ppo_disc_lr": 0.0}, "ppo_disc_lr must be > 0"),
        ({"sample_temperature": 0.0}, "sample_temperature must be > 0"),
        ({"hidden_sizes": (0,)}, "hidden_sizes must be positive"),
        ({"lr": float("nan")}, "lr must be finite"),
    ],
)
def test_adversarial_config_rejects(changes, message):
    cfg = dataclasses.replace(AdversarialConfig(), **changes)
    with pytest.raises(DriveILError, match=message):
        cfg.validate()


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"iterations": 0}, "iterations must be >= 1"),
        ({"samples": 0}, "samples must be >= 1"),
        ({"reward_steps": 0}, "reward_steps must be >= 1"),
        ({"reward_l2": -1.0}, "reward_l2 must be >= 0"),
        ({"sample_temperature": -1.0}, "sample_temperature must be > 0"),
    ],
)
def test_gcl_config_rejects(changes, message):
    cfg = dataclasses.replace(GCLConfig(), **changes)
    with pytest.raises(DriveILError, match=message):
        cfg.validate()


def test_defaults_validate():
    GCLConfig().validate()
    GCLConfig.fast().validate()
    AdversarialConfig().validate()
    AdversarialConfig.fast().validate()
    ppo = dataclasses.replace(AdversarialConfig(), generator="ppo")
    ppo.validate()
    assert ppo.rollout_steps() == 1024 and ppo.discount() == 0.99
    assert AdversarialConfig().discount() == AdversarialConfig().planner.gamma
    fast = dataclasses.replace(AdversarialConfig.fast(), generator="ppo", env_step_budget=64)
    fast.validate()
    assert fast.rollout_steps() == 32
    assert GCLConfig().sampler().temperature == GCLConfig().sample_temperature


@pytest.mark.parametrize("variant", ["gail", "airl"])
@pytest.mark.parametrize("generator", ["planner", "ppo"])
def test_a_demo_set_smaller_than_one_discriminator_batch_is_refused(
    variant, generator, make_trajectory
):
    """Refused before anything is simulated (the trajectories here could not be replayed), by
    the hook the command line runs before training and by ``train``."""
    trajs = (make_trajectory(np.zeros((6, 125))), make_trajectory(np.zeros((4, 125))))
    field = "ppo_disc_batch_size" if generator == "ppo" else "batch_size"
    cfg = dataclasses.replace(
        AdversarialConfig(), variant=variant, generator=generator, **{field: 16}
    )
    with pytest.raises(DriveILError, match=f"at least {field}=16 demonstrated transitions"):
        check_demos(cfg, Demos(trajs))
    with pytest.raises(DriveILError, match=f"at least {field}=16 demonstrated transitions"):
        train_adversarial(cfg, Demos(trajs), seed=0)
    with pytest.raises(DriveILError, match="needs at least 1 non-empty"):
        train_adversarial(cfg, Demos(), seed=0)
    check_demos(dataclasses.replace(cfg, **{field: 8}), Demos(trajs))  # 8 steps: one batch


def test_each_generator_reads_its_own_discriminator_schedule():
    cfg = dataclasses.replace(AdversarialConfig(), disc_steps=7, batch_size=9, lr=0.5)
    assert cfg.disc_schedule() == DiscSchedule(7, 9, 0.5)
    ppo = dataclasses.replace(cfg, generator="ppo")
    assert ppo.disc_schedule() == DiscSchedule(4, 256, 1e-3, "ppo_disc_batch_size")  # ppo_disc_*
    airl = get("airl").default_config()
    assert dataclasses.replace(airl, generator="ppo").disc_schedule() == DiscSchedule(
        50, 128, 3e-3, "ppo_disc_batch_size"
    )
    assert airl.ppo_ent_coef == 0.0 and get("gail").default_config().ppo_ent_coef == 0.01


def test_the_ppo_generator_needs_the_features_observation(make_trajectory):
    trajs = (make_trajectory(np.zeros((20, 3, 3, 10)), obs_type="ttc"),)
    cfg = dataclasses.replace(
        AdversarialConfig(), generator="ppo", batch_size=8, ppo_disc_batch_size=8
    )
    with pytest.raises(DriveILError, match="PPO generator acts on the 'features' observation"):
        check_demos(cfg, Demos(trajs, obs_type="ttc"))
    check_demos(dataclasses.replace(cfg, generator="planner"), Demos(trajs, obs_type="ttc"))


# -- the PPO generator's reward ------------------------------------------------------------------
class _ScriptedVecEnv:
    """Two environments whose steps are scripted: ``(obs, rewards, dones, infos)`` per step."""

    def __init__(self, first_obs, script):
        import gymnasium as gym
        from stable_baselines3.common.vec_env.base_vec_env import VecEnv

        class Scripted(VecEnv):
            def reset(self):
                return first_obs

            def step_async(self, actions):
                self.actions = actions

            def step_wait(self):
                return script.pop(0)

            def close(self): ...
            def get_attr(self, *a, **k):
                return [None] * self.num_envs

            def set_attr(self, *a, **k): ...
            def env_method(self, *a, **k): ...
            def env_is_wrapped(self, *a, **k):
                return [False] * self.num_envs

        box = gym.spaces.Box(-np.inf, np.inf, shape=(6,), dtype=np.float32)
        self.venv = Scripted(2, box, gym.spaces.Discrete(5))


def test_the_ppo_generators_reward_is_the_discriminators_logit_plus_the_level(rng):
    """AIRL's generator reward ``g + c + gamma (1 - done) h(s') - h(s) - log pi`` on scripted
    steps: a crash ends its episode (done, ``s'`` the terminal observation), a time limit does
    not (``s'`` still the terminal observation, its potential counted); the ended episodes'
    returns, lengths and crashes are recorded."""
    from drive_il.algos.peers.common import box, build_sb3_policy
    from drive_il.algos.reward.discriminator import Discriminator
    from drive_il.algos.reward.ppo_generator import DiscriminatorReward, log_probs
    from drive_il.spaces import N_FEATURES

    g, h = _nets()
    cfg = dataclasses.replace(AdversarialConfig(), variant="airl", generator="ppo")
    expert = _batch(rng, 9)
    disc = Discriminator(cfg, g, h, None, None, expert)
    torch.manual_seed(0)
    policy = build_sb3_policy(box(6), (8,), "relu")
    o0, o1, o2, term_obs = (rng.normal(size=(2, 6)).astype(np.float32) for _ in range(4))
    phi = [rng.random((2, N_FEATURES)) for _ in range(2)]
    phi[0][1, 0] = 1.0  # env 1 crashes in step 1 (phi's collision term)
    phi[1][0, 0] = 0.0  # env 0 reaches the time limit in step 2
    script = [
        (o1, np.array([0.5, 0.2]), np.array([False, True]),
         [{"phi": phi[0][0]}, {"phi": phi[0][1], "terminal_observation": term_obs[1],
                               "TimeLimit.truncated": False}]),
        (o2, np.array([0.7, 0.1]), np.array([True, False]),
         [{"phi": phi[1][0], "terminal_observation": term_obs[0], "TimeLimit.truncated": True},
          {"phi": phi[1][1]}]),
    ]  # fmt: skip
    venv = DiscriminatorReward(_ScriptedVecEnv(o0, script).venv)
    venv.start_round(disc, policy)
    assert venv.offset == pytest.approx(-float(g(expert.phi).min()), rel=1e-5)
    obs = venv.reset()
    acts = [np.array([3, 0]), np.array([1, 4])]
    nexts = [np.stack([o1[0], term_obs[1]]), np.stack([term_obs[0], o2[1]])]
    dones = [np.array([0.0, 1.0]), np.array([0.0, 0.0])]
    for t in range(2):
        venv.step_async(acts[t])
        new_obs, r, _, _ = venv.step_wait()
        x = venv.steps[t]
        np.testing.assert_array_equal(x.done.numpy(), dones[t])
        np.testing.assert_allclose(x.next_obs.numpy(), nexts[t])
        with torch.no_grad():
            f = g(x.phi) + 0.99 * (1 - x.done) * h(x.next_obs) - h(torch.as_tensor(obs))
            lp = log_probs(policy, obs, acts[t])
        np.testing.assert_allclose(x.log_pi.numpy(), lp.numpy())
        np.testing.assert_allclose(r, (f - lp).numpy() + venv.offset, rtol=1e-5, atol=1e-5)
        obs = new_obs
    # env 1 ended (crash) after its first step, env 0 (time limit) after its second
    assert venv.episodes == [(pytest.approx(0.2), 1, True), (pytest.approx(1.2), 2, False)]
    # GAIL: the reward is d(phi) + c, whatever the action's probability
    disc = Discriminator(dataclasses.replace(cfg, variant="gail"), g, None, None, None, expert)
    with torch.no_grad():
        np.testing.assert_allclose(disc.logits(venv.steps[0]).numpy(), g(venv.steps[0].phi).numpy())
