"""Demonstration sufficiency on the tiny preset: one more demonstration per check, the VaR
curve in the records, the stop when the VaR falls below the threshold (a threshold placed
inside a run's own VaR curve), and the stopped model through the registry and
``drive-il posterior``'s reader."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drive_il.algos import registry
from drive_il.algos.base import Demos
from drive_il.algos.reward import sufficiency

SEED = 1
"""A training seed whose tiny run does not stop at its first check (VaR above 0.001)."""


@pytest.fixture(scope="module")
def demos(tiny_expert_episodes):
    trajs = tuple(e.trajectory for e in tiny_expert_episodes[:3])
    return Demos(trajs, expert="fast", preset="tiny", source={"test": "tiny"})


def _cfg(threshold: float) -> sufficiency.SufficiencyConfig:
    return dataclasses.replace(
        sufficiency.SufficiencyConfig.fast(),
        initial_demos=1,
        max_demos=3,
        threshold=threshold,
        alpha=0.999,
        delta=0.001,
    )


@pytest.fixture(scope="module")
def full_run(demos):
    return sufficiency.train(_cfg(0.001), demos, seed=SEED)


def test_one_demonstration_per_check_until_max_demos(full_run, demos):
    res = full_run
    ns = [r["demos"] for r in res.records]
    assert ns == [1, 2, 3]  # monotone: one more demonstration per check
    steps = [r["demo_steps"] for r in res.records]
    assert steps == [sum(len(t) for t in demos.trajectories[:n]) for n in ns]
    assert [r["rollouts"] for r in res.records] == ns  # paired: one rollout per demonstrated start
    assert all(r["nevd_var"] >= 0.001 and not r["sufficient"] for r in res.records)
    assert res.stats["stop_reason"] == "max_demos" and res.stats["demos_used"] == 3
    assert res.demos == 3 and res.expert_labels == demos.steps
    assert np.all(np.diff([r["elapsed_s"] for r in res.records]) > 0)
    for r in res.records:  # the VaR bounds the mean from above (alpha 0.999)
        assert r["nevd_var"] >= r["nevd_mean"]
    (curve,) = sufficiency.bench_curves(res)
    assert curve["x"] == ns and curve["y"] == [r["nevd_var"] for r in res.records]
    lines = sufficiency.describe(res)
    assert any("stopped after 3 demonstrations (max_demos reached)" in ln for ln in lines)


def test_the_loop_stops_once_the_var_falls_below_the_threshold(full_run, demos):
    """A threshold between a check's VaR and every earlier one's: the same run (same seed,
    same numbers) stops at that check, with the records of the full run up to it."""
    var = [r["nevd_var"] for r in full_run.records]
    j = next(i for i in range(1, len(var)) if var[i] < min(var[:i]))
    threshold = (var[j] + min(var[:j])) / 2
    res = sufficiency.train(_cfg(threshold), demos, seed=SEED)
    assert res.stats["stop_reason"] == "threshold"
    assert res.stats["demos_used"] == j + 1 == res.demos
    assert res.demo_steps == sum(len(t) for t in demos.trajectories[: j + 1])
    assert [r["sufficient"] for r in res.records] == [False] * j + [True]
    for got, want in zip(res.records, full_run.records):
        assert got["nevd_var"] == want["nevd_var"] and got["demos"] == want["demos"]
    # fewer demonstrations given than max_demos: the loop ends when they run out
    fresh = dataclasses.replace(_cfg(0.001), paired=False, rollouts=2)
    short = sufficiency.train(fresh, demos.first(2), seed=SEED)
    assert short.stats["stop_reason"] == "demonstrations" and short.demos == 2
    assert [r["rollouts"] for r in short.records] == [2, 2]


def test_the_stopped_model_loads_drives_and_holds_its_posterior(full_run, tmp_path):
    from drive_il.algos.reward.posterior import posterior_of_model
    from drive_il.envs import make_env

    path = full_run.save(tmp_path / "suff.pt")
    policy = registry.load_model(path)
    env = make_env("tiny")
    obs, _ = env.reset(seed=1_000_000)
    want = full_run.policy.action_probs(obs, env)
    np.testing.assert_allclose(policy.action_probs(obs, env), want)
    env.close()
    post, kind = posterior_of_model(str(path))
    assert kind == "birl-sufficient" and len(post.samples) == full_run.stats["n_samples"]
    from drive_il.checkpoints import load_checkpoint

    cfg = registry.saved_config(load_checkpoint(path))
    assert cfg == full_run.config and cfg.birl.policy == "map"


def test_the_optimal_reference_rolls_out_each_samples_planner(demos, full_run):
    """reference="optimal": every check rolls out ``reference_samples`` planners on the check's
    starts beside the policy's, and its VaR is over their normalized EVDs."""
    cfg = dataclasses.replace(_cfg(0.001), max_demos=1, reference="optimal", reference_samples=2)
    res = sufficiency.train(cfg, demos, seed=SEED)
    rec = res.records[0]
    assert rec["reference"] == "optimal" and full_run.records[0]["reference"] == "demos"
    assert np.isfinite(rec["nevd_var"]) and rec["nevd_var"] >= rec["nevd_mean"] - 1e-12
    one = dataclasses.replace(cfg, reference="demos")
    steps_demos = sufficiency.train(one, demos, seed=SEED).env_steps
    assert res.env_steps >= steps_demos + 2 * len(demos.trajectories[0]) - 2
