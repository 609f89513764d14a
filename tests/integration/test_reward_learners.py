"""Every reward learner through the registry on the tiny preset, and their configs' bad input
through the console script (one line, exit 2, before any demonstration is collected)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from drive_il.algos import registry
from drive_il.algos.base import SUMMARY_KEYS, Demos

REWARD_LEARNERS = [n for n, e in registry.LEARNERS.items() if e.family == "reward"]
PLANNER_LEARNERS = [n for n, e in registry.LEARNERS.items() if e.planner_based]
"""The reward family and the planner-based peers (imitation's reward driving our planner)."""


def test_the_reward_family_is_registered_as_planner_based():
    from drive_il.bench.sweeps import build_sweep, is_planner_based

    assert REWARD_LEARNERS == [
        "apprenticeship",
        "maxent",
        "maxent-linear",
        "birl",
        "brex",
        "birl-active",
        "birl-sufficient",
        "trex",
        "drex",
        "preferences",
        "mwal",
        "gcl",
        "gail",
        "airl",
    ]
    assert all(registry.get(n).planner_based for n in REWARD_LEARNERS)
    assert registry.get("maxent-linear").default_config().model == "linear"
    assert is_planner_based("maxent") and not is_planner_based("bc")
    assert not is_planner_based("no-such-learner")
    # planner-based learners run at the sweep's largest budget only
    specs = build_sweep("quick", {"learners": ["bc", "maxent"], "budgets": [2, 5]})
    assert sorted(s.budget for s in specs if s.algo == "maxent") == [5]
    assert sorted(s.budget for s in specs if s.algo == "bc") == [2, 2, 2, 5, 5, 5]


@pytest.fixture(scope="module")
def demos(tiny_expert_episodes):
    trajs = tuple(e.trajectory for e in tiny_expert_episodes[:2])
    return Demos(trajs, expert="fast", preset="tiny", source={"test": "tiny"})


@pytest.mark.parametrize("name", PLANNER_LEARNERS)
def test_train_save_load_act_through_the_registry(name, demos, tmp_path):
    from drive_il.envs import make_env

    entry = registry.get(name)
    cfg = dataclasses.replace(entry.config_class().fast(), **dict(entry.defaults))
    cfg.validate()
    module = entry.load()
    res = module.train(cfg, demos, seed=0)
    assert res.algo == name
    summary = res.summary()
    assert list(summary)[: len(SUMMARY_KEYS)] == list(SUMMARY_KEYS)
    if entry.min_demos == 0 and not entry.queries_expert:  # learns without demonstrations
        assert summary["demos"] == 0 and summary["expert_labels"] == 0
    else:
        # demonstrated steps plus the expert's answers to queries (active learners)
        queries = summary.get("expert_queries", 0)
        assert summary["demos"] == 2 and summary["expert_labels"] == demos.steps + queries
    # the bench's row keeps its own keys (the saved model's path, the evaluation)
    assert not set(summary) & {"model", "policy", "episodes", "return", "crash_rate", "curves"}
    assert res.records and all(isinstance(r, dict) for r in res.records)
    for c in getattr(module, "bench_curves", lambda _: [])(res):  # optional hooks
        assert {"plot", "label", "x", "y", "xlabel", "ylabel"} <= set(c)
        assert len(c["x"]) == len(c["y"]) == len(res.records)
    assert isinstance(getattr(module, "bench_tables", lambda _: {})(res), dict)
    path = res.save(tmp_path / f"{name}.pt")
    policy = registry.load_model(path)
    assert policy.name == name
    env = make_env("tiny")
    obs, _ = env.reset(seed=1_000_000)
    p = policy.action_probs(obs, env)
    np.testing.assert_allclose(p, res.policy.action_probs(obs, env))
    assert p.shape == (5,) and p.sum() == pytest.approx(1.0) and (p >= 0).all()
    a = policy.act(obs, env, np.random.default_rng(0))
    assert p[a] > 0
    env.close()


def _console(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "drive_il", *args], capture_output=True, text=True, timeout=300
    )


@pytest.mark.parametrize(
    ("learner", "flags", "needle"),
    [
        ("maxent", ("--epochs", "0"), "epochs must be >= 1"),
        ("maxent", ("--hidden-sizes", "abc"), "--hidden-sizes"),
        ("maxent-linear", ("--soft-temperature", "0"), "temperature must be > 0"),
        ("maxent", ("--planner-gamma", "1.5"), "gamma must lie in (0, 1)"),
        ("apprenticeship", ("--variant", "nope"), "invalid choice: 'nope'"),
        ("apprenticeship", ("--feature-scales", "collision=nan"), "--feature-scales"),
        ("apprenticeship", ("--feature-scales", "collision=-2"), "positive"),
        ("apprenticeship", ("--mu-episodes", "0"), "episodes must be >= 1"),
        ("apprenticeship", ("--features", "speed,lane_change"), "must include 'collision'"),
        ("birl", ("--beta", "0"), "beta must be finite and > 0"),
        ("birl", ("--beta", "inf"), "--beta"),
        ("birl", ("--mcmc-step", "1.5"), "proposal step must lie in (0, 1]"),
        ("birl", ("--mcmc-step", "0"), "proposal step must lie in (0, 1]"),
        ("birl", ("--mcmc-chains", "0"), "chains must be an integer >= 1"),
        ("birl", ("--mcmc-samples", "0"), "samples must be an integer >= 1"),
        ("birl", ("--mcmc-burn-in", "6000"), "must be less than the number of samples"),
        ("birl", ("--mcmc-init-candidates", "2"), "init_candidates must be 0 or >= chains"),
        ("birl", ("--planner-lookahead-steps", "0"), "q_source lookahead needs"),
        ("birl-active", ("--queries", "0"), "queries must be >= 1"),
        ("birl-active", ("--queries-per-round", "0"), "queries_per_round must be >= 1"),
        ("birl-active", ("--queries", "4", "--queries-per-round", "5"), "must not exceed"),
        ("birl-active", ("--selection", "nope"), "invalid choice: 'nope'"),
        ("birl-active", ("--pool-episodes", "0"), "pool_episodes must be >= 1"),
        ("birl-active", ("--score-samples", "1"), "score_samples must be >= 2"),
        ("birl-active", ("--beta", "0"), "beta must be finite and > 0"),
        ("birl-active", ("--mcmc-burn-in", "3000"), "must be less than the number of samples"),
        ("birl-sufficient", ("--threshold", "0"), "threshold must lie in (0, 1)"),
        ("birl-sufficient", ("--threshold", "1"), "threshold must lie in (0, 1)"),
        ("birl-sufficient", ("--alpha", "1.5"), "alpha must lie in (0, 1)"),
        ("birl-sufficient", ("--max-demos", "0"), "max_demos must be >= 1"),
        ("birl-sufficient", ("--rollouts", "0"), "rollouts must be >= 1"),
        ("birl-sufficient", ("--initial-demos", "30"), "initial_demos must lie in 1 .. max_demos"),
        ("birl-sufficient", ("--warm-burn-in", "2000"), "warm_burn_in must lie in 0 .."),
        ("birl-sufficient", ("--random-episodes", "0"), "random_episodes must be >= 1"),
        ("birl-sufficient", ("--beta", "0"), "beta must be finite and > 0"),
        ("birl-sufficient", ("--mcmc-burn-in", "6000"), "must be less than the number of samples"),
        ("brex", ("--beta", "-1"), "beta must be finite and > 0"),
        ("brex", ("--noise", "0.5", "1.5"), "noise levels must lie in (0, 1]"),
        ("brex", ("--feature-source", "trex"), "feature_source trex needs trex_model"),
        ("brex", ("--feature-source", "trex", "--trex-model", "no/t.pt"), "not found"),
        ("brex", ("--trex-model", "t.pt"), "apply to feature_source trex"),
        ("brex", ("--mcmc-burn-in", "25000"), "must be less than the number of samples"),
        ("gail", ("--generator", "nosuch"), "unknown generator 'nosuch'"),
        ("airl", ("--generator", "nosuch"), "unknown generator 'nosuch'"),
        ("gail", ("--env-step-budget", "0"), "env_step_budget must be >= 1"),
        ("airl", ("--env-step-budget", "-3"), "env_step_budget must be >= 1"),
        ("gail", ("--sample-temperature", "0"), "sample_temperature must be > 0"),
        ("gail", ("--generator", "ppo", "--env-step-budget", "100"), "one PPO rollout"),
        ("airl", ("--generator", "ppo", "--ppo-batch-size", "1"), "ppo_batch_size must lie in"),
        ("airl", ("--ppo-gamma", "0"), "ppo_gamma must lie in (0, 1]"),
        ("gail", ("--ppo-activation", "gelu"), "invalid choice: 'gelu'"),
        ("gcl", ("--iterations", "0"), "iterations must be >= 1"),
        ("gcl", ("--samples", "0"), "samples must be >= 1"),
    ],
)
def test_bad_config_is_one_line_before_any_demonstration(tmp_path, learner, flags, needle):
    out = tmp_path / "model.pt"
    p = _console(
        "train", learner, "--expert", "fast", "--episodes", "1", "--preset", "tiny",
        "--out", str(out), *flags,
    )  # fmt: skip
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("drive-il: error:"), p.stderr
    assert needle in lines[0] and "Traceback" not in p.stderr
    assert "collect" not in p.stderr  # no demonstration was collected (its progress bar)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_brex_on_a_trained_trex_embedding_saves_loads_and_values_policies(
    tiny_expert_episodes, tmp_path
):
    """T-REX with a hidden layer, saved; Bayesian REX over its member 0's embedding; the model
    acts after loading exactly as trained, and values policies under the posterior by their
    rollouts' mean embedding counts."""
    from drive_il.algos.reward import brex, trex
    from drive_il.algos.reward.model import embedding
    from drive_il.algos.reward.posterior import policy_under_posterior, posterior_of_model
    from drive_il.data.rollout import collect
    from drive_il.envs import make_env
    from drive_il.policies import load_policy

    ranked = Demos(tuple(e.trajectory for e in tiny_expert_episodes), expert="fast", preset="tiny")
    t = trex.train(trex.TREXConfig.fast(), ranked, seed=0)
    trex_path = t.save(tmp_path / "trex.pt")
    cfg = dataclasses.replace(
        brex.BREXConfig.fast(), feature_source="trex", trex_model=str(trex_path)
    )
    demos = ranked.first(2)
    res = brex.train(cfg, demos, seed=0)
    assert res.stats["embedding_dim"] == trex.TREXConfig.fast().hidden_sizes[0]
    path = res.save(tmp_path / "brex.pt")
    policy = registry.load_model(path)
    env = make_env("tiny")
    obs, _ = env.reset(seed=1_000_000)
    np.testing.assert_allclose(policy.action_probs(obs, env), res.policy.action_probs(obs, env))
    env.close()
    post, kind = posterior_of_model(str(path))
    assert kind == "brex" and post.embedding is not None
    net = post.embedding
    eps = collect(load_policy("random"), "tiny", [1_000_000, 1_000_001])
    out = policy_under_posterior(post, eps, 0.05, 0.5)
    mu = np.mean([embedding(net, e.trajectory.features).sum(0) for e in eps], axis=0)
    assert out["value_mean"] == pytest.approx(float((post.samples @ mu).mean()))
    assert out["episodes"] == 2 and np.isfinite(out["nevd_var"])
