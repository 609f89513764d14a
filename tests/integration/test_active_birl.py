"""Active Bayesian IRL on the tiny preset: the query budget is spent exactly, counted in the
shared ``expert_labels``, the same for uncertainty and random selection, and every answer is
one expert query at a state of the learner's own rollouts."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drive_il.algos.base import Demos
from drive_il.algos.reward import active_birl


@pytest.fixture(scope="module")
def demos(tiny_expert_episodes):
    return Demos((tiny_expert_episodes[0].trajectory,), expert="fast", preset="tiny")


@pytest.fixture(scope="module")
def runs(demos):
    """Both selections at a budget of 5 queries, 2 a round (3 rounds, the last asks 1)."""
    cfg = dataclasses.replace(active_birl.ActiveBIRLConfig.fast(), queries=5, queries_per_round=2)
    return {
        sel: active_birl.train(dataclasses.replace(cfg, selection=sel), demos, seed=3)
        for sel in active_birl.SELECTIONS
    }


@pytest.mark.parametrize("selection", active_birl.SELECTIONS)
def test_the_query_budget_is_spent_and_counted(runs, demos, selection):
    res = runs[selection]
    s = res.summary()
    assert s["algo"] == "birl-active" and s["selection"] == selection
    assert s["expert_queries"] == 5 and s["expert_labels"] == demos.steps + 5
    assert s["demo_steps"] == demos.steps and s["n_states"] == demos.steps + 5
    assert [r["queries"] for r in res.records] == [2, 2, 1]
    assert [r["queries_cumulative"] for r in res.records] == [2, 4, 5]
    assert [r["expert_labels"] for r in res.records] == [demos.steps + q for q in (2, 4, 5)]
    block = range(30_000, 40_000)  # training seed 3's episode seeds, past the demonstration's
    firsts = [r["pool_first_seed"] for r in res.records]
    assert all(f in block for f in firsts) and firsts == sorted(set(firsts))
    assert demos.trajectories[0].seed not in firsts
    for r in res.records:
        assert r["queries"] <= r["pool_states"]
        assert 0.0 <= r["uncertainty_chosen"] <= np.log(5) + 1e-9
        assert len(r["weights"]) == len(res.model["initial_weights"])
    assert len(active_birl.bench_curves(res)[0]["x"]) == 3


def test_uncertainty_chooses_the_pool_states_the_posterior_is_least_sure_of(runs):
    """Top-k of the pool by entropy: the chosen states' mean is at least the pool's mean and
    (for k = 1) the pool's maximum."""
    for r in runs["uncertainty"].records:
        assert r["uncertainty_chosen"] >= r["uncertainty_pool"] - 1e-12
        if r["queries"] == 1:
            assert r["uncertainty_chosen"] == pytest.approx(r["uncertainty_pool_max"])


def test_random_and_uncertainty_share_budget_seeds_and_initial_posterior(runs):
    u, r = runs["uncertainty"], runs["random"]
    assert u.expert_labels == r.expert_labels and u.stats["rounds"] == r.stats["rounds"]
    assert u.records[0]["pool_first_seed"] == r.records[0]["pool_first_seed"]
    # the first pool is rolled out by the same demonstrations-only posterior
    np.testing.assert_array_equal(u.model["initial_weights"], r.model["initial_weights"])
    assert u.records[0]["pool_states"] == r.records[0]["pool_states"]


def test_demo_prefix_cuts_the_demonstrations_before_the_first_posterior(demos):
    """``demo_prefix`` keeps the first K demonstrated steps: the labels count K plus the queries,
    and the cut demonstration re-simulates (its grid MDPs build) although it does not end."""
    cfg = dataclasses.replace(
        active_birl.ActiveBIRLConfig.fast(), queries=1, queries_per_round=1, demo_prefix=2
    )
    assert demos.steps > 2
    s = active_birl.train(cfg, demos, seed=3).summary()
    assert s["demo_steps"] == 2 and s["expert_labels"] == 3 and s["n_states"] == 3
