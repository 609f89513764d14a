"""Active Bayesian IRL's pieces by hand: the greedy-action entropy over posterior samples, the
choice of the states to query, the joined likelihood data, and the config's bad values."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drive_il.algos.reward import active_birl, birl, posterior
from drive_il.algos.reward.model import subset_scales
from drive_il.errors import DriveILError
from drive_il.planners.config import PlannerConfig


def _q_with_greedy(greedy: np.ndarray, a: int = 5) -> np.ndarray:
    """Action values (M, N, A) whose argmax is ``greedy`` (M, N)."""
    m, n = greedy.shape
    q = np.random.default_rng(0).random((m, n, a))
    q[np.arange(m)[:, None], np.arange(n)[None], greedy] = 2.0
    return q


def test_greedy_entropy_by_hand():
    greedy = np.array(
        [
            [1, 0, 0, 3],
            [1, 2, 1, 3],
            [1, 0, 2, 3],
            [1, 2, 3, 3],
        ]
    )  # 4 samples x 4 states: certain, two-way split, four-way split, certain
    h = active_birl.greedy_entropy(_q_with_greedy(greedy))
    np.testing.assert_allclose(h, [0.0, np.log(2), np.log(4), 0.0], atol=1e-12)


def test_uncertainty_selection_picks_the_states_of_highest_entropy():
    """A constructed pool: the samples agree at states 0, 3, 5, split two ways at 1, four ways
    at 2 and three ways at 4: by entropy 2 (1.33 nats), 4 (log 3), 1 (log 2), then the rest."""
    greedy = np.array(
        [
            [1, 0, 0, 3, 0, 4],
            [1, 0, 1, 3, 1, 4],
            [1, 2, 2, 3, 2, 4],
            [1, 2, 3, 3, 0, 4],
            [1, 0, 0, 3, 1, 4],
            [1, 2, 1, 3, 2, 4],
        ]
    )
    h = active_birl.greedy_entropy(_q_with_greedy(greedy))
    rng = np.random.default_rng(0)
    assert sorted(active_birl.select_states(h, 2, "uncertainty", rng)) == [2, 4]
    assert list(active_birl.select_states(h, 3, "uncertainty", rng)) == [2, 4, 1]
    # ties (the certain states) come in random order, never before an uncertain one
    picks = {tuple(active_birl.select_states(h, 4, "uncertainty", np.random.default_rng(s)))
             for s in range(20)}  # fmt: skip
    assert all(set(p[:3]) == {1, 2, 4} and p[3] in (0, 3, 5) for p in picks) and len(picks) > 1


def test_random_selection_draws_distinct_states_reproducibly():
    h = np.arange(10.0)
    a = active_birl.select_states(h, 4, "random", np.random.default_rng(3))
    b = active_birl.select_states(h, 4, "random", np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    assert len(set(a.tolist())) == 4 and set(a.tolist()) != {6, 7, 8, 9}
    with pytest.raises(ValueError, match="cannot choose"):
        active_birl.select_states(h, 11, "random", np.random.default_rng(0))
    with pytest.raises(ValueError, match="unknown selection"):
        active_birl.select_states(h, 1, "nope", np.random.default_rng(0))


@pytest.fixture
def data(synthetic_grid):
    """``data(q_source, n, seed)``: the likelihood's arrays of synthetic grid MDPs."""

    def make(q_source: str, n: int = 4, seed: int = 0) -> birl.BoltzmannData:
        cols, sc = subset_scales(birl.STYLE_FEATURES, (("collision", 10.0),))
        planner = PlannerConfig(gamma=0.9, lookahead_steps=3)
        return birl.boltzmann_data(synthetic_grid(n, seed), cols, sc, planner, q_source)

    return make


@pytest.mark.parametrize("q_source", ["grid", "lookahead"])
def test_joined_data_are_the_states_of_both(q_source, data):
    a, b = data(q_source, 3, 0), data(q_source, 2, 1)
    ab = a.concat(b)
    assert ab.n_states == 5
    w = np.random.default_rng(2).standard_normal((3, len(birl.STYLE_FEATURES)))
    q = birl.q_values(ab, w)
    np.testing.assert_allclose(q, np.concatenate([birl.q_values(a, w), birl.q_values(b, w)], 1))
    ll = birl.boltzmann_log_likelihood(ab, 2.0)(w)
    want = birl.boltzmann_log_likelihood(a, 2.0)(w) + birl.boltzmann_log_likelihood(b, 2.0)(w)
    np.testing.assert_allclose(ll, want, rtol=1e-6)
    with pytest.raises(DriveILError, match="cannot join"):
        a.concat(data("grid" if q_source == "lookahead" else "lookahead"))


def test_score_pool_uses_every_posterior_sample_spread(data):
    pool = data("lookahead", 5)
    k = len(birl.STYLE_FEATURES)
    one = np.tile(np.eye(k)[:1], (50, 1))  # every sample the same reward: no uncertainty
    np.testing.assert_allclose(active_birl.score_pool(pool, one, 10), 0.0)
    many = np.random.default_rng(0).standard_normal((80, k))
    h = active_birl.score_pool(pool, many, 80)
    want = active_birl.greedy_entropy(birl.q_values(pool, many))
    np.testing.assert_allclose(h, want, atol=1e-12)
    assert (h > 0).any()


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"queries": 0}, "queries must be >= 1"),
        ({"queries": -3}, "queries must be >= 1"),
        ({"queries_per_round": 0}, "queries_per_round must be >= 1"),
        ({"queries": 5, "queries_per_round": 6}, "must not exceed queries"),
        ({"selection": "nope"}, "unknown selection 'nope'"),
        ({"pool_episodes": 0}, "pool_episodes must be >= 1"),
        ({"pool_episodes": 51}, "pool_episodes must be <= 50"),
        ({"score_samples": 1}, "score_samples must be >= 2"),
        ({"demo_prefix": -1}, "demo_prefix must be >= 0"),
        ({"queries": 100_000, "queries_per_round": 1}, "episode seeds of a training seed"),
        ({"birl": birl.BIRLConfig(beta=0.0)}, "beta must be finite and > 0"),
        ({"birl": birl.BIRLConfig(beta=float("nan"))}, "beta"),
        (
            {"birl": birl.BIRLConfig(sampler=posterior.SamplerConfig(samples=10, burn_in=10))},
            "burn_in",
        ),
    ],
)
def test_bad_config_values(changes, needle):
    cfg = active_birl.ActiveBIRLConfig()
    cfg.validate()
    active_birl.ActiveBIRLConfig.fast().validate()
    assert cfg.rounds == 4 and dataclasses.replace(cfg, queries=41).rounds == 5
    with pytest.raises(DriveILError) as e:
        dataclasses.replace(cfg, **changes).validate()
    assert needle in str(e.value) and "\n" not in str(e.value)
