"""High-confidence lower bounds (drive_il.ope.bounds): formulas by hand, the known slips of
other libraries (half-widths that grow with n, two-sided quantiles for a one-sided bound), and
coverage against the exact value of the tabular MDP over repeated logs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drive_il.ope import tabular as tb
from drive_il.ope.bounds import (
    bernstein_lower,
    bootstrap_lower,
    check_delta,
    clipped_bound,
    episode_terms,
    lower_bounds,
    maurer_pontil,
    t_lower,
    thomas_lower,
    weight_bound,
)
from drive_il.ope.estimators import _SPECS, OPEInputError, _statistics, pad
from drive_il.ope.mixture import logger_log_weights


def test_maurer_pontil_by_hand():
    x = np.array([0.0, 1.0, 2.0, 3.0])  # mean 1.5, unbiased variance 5/3
    lt = math.log(2 / 0.1)
    want = 1.5 - math.sqrt(2 * (5 / 3) * lt / 4) - 7 * 3.0 * lt / (3 * 3)
    assert maurer_pontil(x, 0.1, 3.0) == pytest.approx(want, rel=1e-12)


def test_clipped_bound_is_maurer_pontil_on_clipped_values():
    x = np.array([0.0, 0.5, 4.0, 10.0, 1.0])
    assert clipped_bound(x, 0.05, 2.0) == pytest.approx(
        maurer_pontil(np.minimum(x, 2.0), 0.05, 2.0), rel=1e-12
    )
    assert clipped_bound(x, 0.05, 2.0) < np.minimum(x, 2.0).mean()


def test_half_widths_shrink_with_n():
    """Operator-precedence slips elsewhere give half-widths that grow with n; here each bound's
    distance below the mean of the same values repeated k times falls as k grows."""
    base = np.array([0.1, 0.9, 0.4, 0.6, 0.2, 0.8])
    gaps = {name: [] for name in ("mp", "clipped", "t")}
    for k in (1, 4, 16, 64):
        x = np.tile(base, k)
        gaps["mp"].append(x.mean() - maurer_pontil(x, 0.05, 1.0))
        gaps["clipped"].append(x.mean() - clipped_bound(x, 0.05, 1.0))
        gaps["t"].append(x.mean() - t_lower(x, 0.05))
    for name, g in gaps.items():
        assert all(a > b for a, b in zip(g, g[1:])), (name, g)


def test_t_bound_is_one_sided():
    """At delta = 0.05 the t bound is m - t(0.95) s / sqrt(n) (about 1.645, not 1.96, for
    large n): a two-sided quantile would make it too low."""
    x = np.random.default_rng(0).standard_normal(100_000)
    gap = (x.mean() - t_lower(x, 0.05)) / (x.std(ddof=1) / math.sqrt(x.size))
    assert gap == pytest.approx(1.6449, abs=1e-3)


def test_thomas_chooses_a_threshold_and_bounds_below_the_mean():
    x = np.random.default_rng(1).lognormal(0.0, 1.5, 2000)  # heavy right tail, like IS weights
    lower, c = thomas_lower(x, 0.05, seed=3)
    assert 0 < c < np.inf and lower < x.mean()
    assert lower > maurer_pontil(x, 0.05, x.max())  # clipping beats the range of the data


def test_bernstein_needs_an_a_priori_bound():
    x = np.array([0.1, 0.5, 0.3])
    assert math.isnan(bernstein_lower(x, 0.05, None))
    with pytest.raises(OPEInputError, match="exceeds the a-priori bound"):
        bernstein_lower(x, 0.05, 0.4)


@pytest.mark.parametrize("delta", [0.0, 1.0, -0.1, 1.5, float("nan"), float("inf"), "0.1", True])
def test_delta_outside_the_open_unit_interval_is_refused(delta):
    with pytest.raises(OPEInputError, match="delta must"):
        check_delta(delta)


def test_concentration_bounds_refuse_negative_estimates():
    with pytest.raises(OPEInputError, match="episode 1: per-episode estimate -0.5 < 0"):
        thomas_lower(np.array([0.2, -0.5, 0.3, 0.1]), 0.05)


def test_weight_bound():
    assert weight_bound([0.25, 0.75], [1.0, 3.0], 10) == pytest.approx(4.0)
    assert weight_bound([0.5, 0.5], [2.0, 1.5], 2) == pytest.approx(2.25 / 0.5)


def test_bootstrap_of_a_mean_matches_the_percentile_for_symmetric_data():
    x = np.random.default_rng(2).standard_normal(400)
    num, den = x[:, None], np.ones((400, 1))
    lower = bootstrap_lower(num, den, 0.05, n_bootstrap=4000, seed=0)
    assert lower == pytest.approx(x.mean() - 1.645 * x.std() / 20, abs=0.02)


def coverage_setup() -> tuple[tb.TabularMDP, list[np.ndarray], np.ndarray, list[float]]:
    """A random MDP (H = 10), three loggers; the target is logger 0 softened toward logger 2."""
    mdp = tb.random_mdp(seed=3, n_states=4, n_actions=3, horizon=10, max_terminate=0.1)
    loggers = [tb.random_policy(seed=k, n_states=4, n_actions=3, min_prob=0.1) for k in (1, 2, 3)]
    return mdp, loggers, 0.7 * loggers[0] + 0.3 * loggers[2], [0.5, 0.25, 0.25]


def test_every_bound_covers_the_exact_value_over_repeated_logs():
    """200 independent logs of 100 episodes (disjoint blocks of one log of 20,000 i.i.d.
    episodes): thomas and bernstein lie below the exact value in >= 95 % of them at delta =
    0.05 (they are conservative: far more); t and the bootstrap are approximate."""
    mdp, loggers, target, shares = coverage_setup()
    truth = tb.exact_value(mdp, target)
    batch = tb.sample_loggers(mdp, loggers, shares, target, 20_000, seed=0)
    log_w = logger_log_weights(batch.logger_probs, batch.target_probs, shares)
    rho = [float(np.max(target / p)) for p in loggers]
    high = mdp.horizon * float(mdp.rewards.max()) * weight_bound(shares, rho, mdp.horizon)
    below = {name: [] for name in ("thomas", "bernstein", "t", "bootstrap")}
    for rep in range(200):
        idx = slice(100 * rep, 100 * (rep + 1))
        bounds = lower_bounds(
            batch.rewards[idx], log_w[idx], 0.05, high=high, n_bootstrap=400, seed=rep
        )
        for b in bounds:
            below[b.name].append(b.lower <= truth)
    cover = {k: float(np.mean(v)) for k, v in below.items()}
    assert cover["thomas"] >= 0.95 and cover["bernstein"] >= 0.95, cover
    assert cover["t"] >= 0.85 and cover["bootstrap"] >= 0.85, cover


def test_lower_bounds_of_the_per_episode_terms():
    mdp, loggers, target, shares = coverage_setup()
    batch = tb.sample_loggers(mdp, loggers, shares, target, 300, seed=1)
    log_w = logger_log_weights(batch.logger_probs, batch.target_probs, shares)
    x = episode_terms(batch.rewards, log_w, "pdis")
    num, _ = _statistics(pad(batch.rewards), log_w, None, None, _SPECS["pdis"], 1.0)
    np.testing.assert_allclose(x, num[:, 0])
    (t,) = lower_bounds(batch.rewards, log_w, 0.1, names=("t",))
    assert t.lower == pytest.approx(t_lower(x, 0.1)) and t.estimator == "pdis"
    with pytest.raises(OPEInputError, match="unknown bound 'hoeffding'"):
        lower_bounds(batch.rewards, log_w, 0.1, names=("hoeffding",))
