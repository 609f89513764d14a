"""Bayesian IRL's batched likelihood against the planner's value iteration, Bayesian REX's
Bradley-Terry likelihood and rankings by hand, and the posterior's values and bounds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drive_il.algos.reward import birl, brex, posterior
from drive_il.algos.reward.model import subset_scales
from drive_il.errors import DriveILError
from drive_il.planners.config import PlannerConfig


@pytest.mark.parametrize("q_source", ["grid", "lookahead"])
def test_batched_q_values_equal_the_planners_value_iteration(q_source, synthetic_grid):
    """One backward pass over the time layers = T sweeps of value iteration, per state and
    chain; the lookahead values as TTCPlanner.lookahead_q sums them."""
    from drive_il.planners.vi import value_iteration

    grid = synthetic_grid()
    planner = PlannerConfig(gamma=0.9, lookahead_steps=3)
    cols, sc = subset_scales(birl.STYLE_FEATURES, (("collision", 10.0),))
    data = birl.boltzmann_data(grid, cols, sc, planner, q_source)
    w = np.random.default_rng(1).standard_normal((2, len(cols)))
    q = birl.q_values(data, w)
    phi = grid.flat_phi().numpy().astype(float)[..., cols] * sc
    look = grid.lookahead
    for i in range(len(grid)):
        for c in range(2):
            qq, vv = value_iteration(
                phi[i] @ w[c], grid.next_state.numpy()[i], grid.done.numpy()[i], 0.9, 10
            )
            if q_source == "grid":
                want = qq[int(grid.root[i])]
            else:
                want = np.zeros(5)
                for a in range(5):
                    n_a = int(look.steps[i, a])
                    lin = sum(
                        0.9**j * float((look.phi.numpy()[i, a, j][cols] * sc) @ w[c])
                        for j in range(n_a)
                    )
                    tail = 0.0 if look.crashed[i, a] else 0.9**n_a * vv[int(look.end[i, a])]
                    want[a] = lin + tail
            np.testing.assert_allclose(q[c, i], want, rtol=1e-5, atol=1e-4)


def test_class_log_likelihood_by_hand():
    q = np.array([[[1.0, 0.0, 0.0]]])  # one chain, one state, three actions
    classes = np.array([[True, True, False]])
    ll, hit = birl.class_log_likelihood(q, classes, beta=2.0)
    z = np.exp(2.0) + 2.0
    assert ll[0] == pytest.approx(np.log((np.exp(2.0) + 1.0) / z))
    assert hit[0] == 1.0


def test_bradley_terry_by_hand_and_pairs():
    counts = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])
    ranked = brex.Ranked(counts, np.array([3.0, 1.0, 2.0]), ("a", "b", "c"))
    pairs = ranked.pairs()
    assert sorted(map(tuple, pairs)) == [(0, 1), (0, 2), (2, 1)]
    assert len(ranked.pairs(margin=1.0)) == 1  # only 3 vs 1 differ by more than 1
    ld = brex.bradley_terry_log_likelihood(counts, pairs, beta=2.0)
    w = np.array([[1.0, 0.0], [0.0, 1.0]])
    sig = lambda z: 1.0 / (1.0 + np.exp(-z))  # noqa: E731
    want0 = np.log(sig(2.0)) + np.log(sig(1.0)) + np.log(sig(1.0))
    want1 = np.log(sig(-2.0)) + np.log(sig(-1.0)) + np.log(sig(-1.0))
    np.testing.assert_allclose(ld(w), [want0, want1])
    with pytest.raises(DriveILError, match="no preferences"):
        brex.bradley_terry_log_likelihood(counts, np.zeros((0, 2), dtype=int), 1.0)


def test_ladder_scores_groups_by_rank():
    from drive_il.spaces import N_FEATURES
    from drive_il.types import Trajectory

    def tr(x: float) -> Trajectory:
        f = np.zeros((2, N_FEATURES))
        f[:, 2] = x  # speed
        return Trajectory(
            obs=np.zeros((3, 1), dtype=np.float32), acts=np.ones(2, dtype=np.int64),
            rews=np.zeros(2), features=f, behavior_probs=np.full((2, 5), 0.2),
            terminated=False, truncated=True, seed=0,
        )  # fmt: skip

    cols, sc = subset_scales(("collision", "speed"), ())
    r = brex.ladder([[tr(0.1)], [tr(0.5), tr(0.6)]], cols, sc, 1.0, labels=("worse", "better"))
    assert list(r.scores) == [0.0, 1.0, 1.0] and r.labels == ("worse", "better", "better")
    np.testing.assert_allclose(r.counts[:, 1], [0.2, 1.0, 1.2])
    assert len(r.pairs()) == 2
    with pytest.raises(DriveILError, match="at least two ranks"):
        brex.ladder([[tr(0.1)]], cols, sc, 1.0)


def _posterior(samples: np.ndarray) -> posterior.RewardPosterior:
    k = samples.shape[1]
    return posterior.RewardPosterior(
        features=("collision", "speed")[:k],
        scales=np.ones(k),
        samples=samples,
        log_post=-np.arange(len(samples), dtype=float),
        mu_demo=np.array([0.0, 2.0]),
        value_gamma=1.0,
        mu_random=np.array([-1.0, 0.0]),
    )


def test_posterior_values_bounds_and_evd_by_hand():
    ang = np.linspace(0.0, np.pi / 2, 100)
    post = _posterior(np.stack([-np.sin(ang), np.cos(ang)], axis=1))  # collision <= 0, speed >= 0
    mu = np.array([0.0, 1.0])
    out = post.evaluate(mu, alpha=0.05, delta=0.5)
    v = np.cos(ang)
    assert out["value_mean"] == pytest.approx(v.mean())
    # -VaR_0.95(-v): the 95th of 100 sorted -v, i.e. the 6th smallest v (as test_mcmc's 6.0)
    assert out["value_lower"] == pytest.approx(np.sort(v)[5])
    evd = v  # w . (mu_demo - mu) = cos
    assert out["evd_var"] == pytest.approx(np.sort(evd)[94])
    assert out["value_map"] == pytest.approx(1.0)  # the first sample has the highest log_post
    span = 2 * np.cos(ang) - np.sin(ang)  # w . (mu_demo - mu_random) = w . (1, 2)
    np.testing.assert_allclose(out["nevd_mean"], np.mean(evd / span))
    post.map_sample()
    state = post.state()
    again = posterior.posterior_from_state(state)
    np.testing.assert_array_equal(again.samples, post.samples)
    table = posterior.posterior_table(post)
    assert [r["feature"] for r in table] == ["collision", "speed"]
    assert table[1]["lo"] >= 0 and table[0]["hi"] <= 0


def test_posterior_state_refuses_non_unit_samples():
    post = _posterior(np.array([[0.6, 0.8], [0.0, 1.0]]))
    state = post.state()
    state["samples"] = state["samples"] * 2
    with pytest.raises(DriveILError, match="not unit"):
        posterior.posterior_from_state(state)


def test_best_of_k_starts():
    cfg = posterior.SamplerConfig(chains=2, init_candidates=50)
    x = posterior.initial_states(cfg, 3, np.random.default_rng(0), lambda w: w[:, 0])
    assert x.shape == (2, 3) and (x[:, 0] > 0.7).all()
    np.testing.assert_allclose(np.linalg.norm(x, axis=1), 1.0)


@pytest.mark.parametrize(
    ("cls", "changes", "needle"),
    [
        (birl.BIRLConfig, {"beta": 0.0}, "beta must be finite and > 0"),
        (birl.BIRLConfig, {"beta": float("nan")}, "beta"),
        (birl.BIRLConfig, {"q_source": "nope"}, "unknown q_source"),
        (birl.BIRLConfig, {"policy": "median"}, "unknown policy"),
        (birl.BIRLConfig, {"features": ("speed",)}, "collision"),
        (birl.BIRLConfig, {"random_episodes": -1}, "random_episodes"),
        (birl.BIRLConfig, {"sampler": posterior.SamplerConfig(step=2.0)}, "proposal step"),
        (birl.BIRLConfig, {"sampler": posterior.SamplerConfig(chains=0)}, "chains"),
        (birl.BIRLConfig, {"sampler": posterior.SamplerConfig(samples=10, burn_in=10)}, "burn_in"),
        (birl.BIRLConfig, {"sampler": posterior.SamplerConfig(target_accept=1.0)}, "target_accept"),
        (brex.BREXConfig, {"noise": ()}, "at least one epsilon"),
        (brex.BREXConfig, {"noise": (0.5, 0.5)}, "repeat"),
        (brex.BREXConfig, {"noise": (0.0,)}, "noise levels must lie in (0, 1]"),
        (brex.BREXConfig, {"rank_by": "age"}, "unknown rank_by"),
        (brex.BREXConfig, {"margin": -1.0}, "margin"),
        (brex.BREXConfig, {"feature_source": "trex"}, "feature_source trex needs trex_model"),
        (brex.BREXConfig, {"trex_model": "t.pt"}, "apply to feature_source trex"),
        (brex.BREXConfig, {"trex_level": "none"}, "apply to feature_source trex"),
        (
            brex.BREXConfig,
            {"feature_source": "trex", "trex_model": "t.pt", "features": ("collision",)},
            "features and feature_scales apply to feature_source hand",
        ),
        (
            brex.BREXConfig,
            {"feature_source": "trex", "trex_model": "t.pt", "trex_member": -2},
            "trex_member must be >= -1",
        ),
        (brex.BREXConfig, {"feature_source": "trex", "trex_model": "no/t.pt"}, "not found"),
        (brex.BREXConfig, {"noise_episodes": -1}, "noise_episodes"),
    ],
)
def test_bad_config_values(cls, changes, needle):
    cls().validate()
    cls.fast().validate()
    with pytest.raises(DriveILError, match=None) as e:
        dataclasses.replace(cls(), **changes).validate()
    assert needle in str(e.value) and "\n" not in str(e.value)
