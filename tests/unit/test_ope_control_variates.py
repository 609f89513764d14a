"""The balance heuristic with control variates (drive_il.ope.control_variates): the density
ratios by hand, the regression against numpy's least squares, exact reductions, consistency on
the tabular MDP, and Owen & Zhou's guarantee (never worse than a logger's own episodes) by Monte
Carlo."""

from __future__ import annotations

import numpy as np
import pytest

from drive_il.ope import tabular as tb
from drive_il.ope.control_variates import _standardized, intercepts
from drive_il.ope.estimators import OPEInputError, estimate
from drive_il.ope.mixture import density_ratios, estimate_loggers

# The two episodes of test_ope_mixture: shares 1/2 each. Episode 0: the loggers give 0.5, 0.25
# then 0.5, 1; episode 1, one step: 0.2, 0.8.
LP = [np.array([[0.5, 0.25], [0.5, 1.0]]), np.array([[0.2, 0.8]])]
SHARES = np.array([0.5, 0.5])
# Episode 0, prefix 0: p = (0.5, 0.25), mixture 0.375; prefix 1: p = (0.25, 0.25), mixture 0.25.
# Episode 1: p = (0.2, 0.8), mixture 0.5, carried forward past its end.
RATIOS = np.array([[[4 / 3, 2 / 3], [1.0, 1.0]], [[0.4, 1.6], [0.4, 1.6]]])


def test_density_ratios_by_hand():
    np.testing.assert_allclose(density_ratios(LP, SHARES), RATIOS, rtol=1e-12)


def test_density_ratios_average_to_one_under_the_shares():
    rng = np.random.default_rng(0)
    lp = [rng.uniform(0.01, 1.0, size=(int(t), 4)) for t in rng.integers(1, 9, size=30)]
    s = np.array([0.1, 0.2, 0.3, 0.4])
    np.testing.assert_allclose(density_ratios(lp, s) @ s, 1.0, rtol=1e-12)


def test_intercepts_are_least_squares_intercepts():
    """One fit per row of counts: the intercept of numpy's least squares of y on (1, x) with
    each episode repeated as often as its count, summed over terms."""
    rng = np.random.default_rng(1)
    n, k, p = 40, 3, 4
    x = np.concatenate([np.ones((n, k, 1)), rng.normal(size=(n, k, p))], axis=2)
    y = rng.normal(size=(n, k)) + x[:, :, 1] * 2.0
    counts = np.vstack([np.ones(n), rng.integers(0, 3, size=n).astype(float)])
    xs = _standardized(x)
    got = intercepts(y, xs, counts)
    for b, c in enumerate(counts):
        rows = np.repeat(np.arange(n), c.astype(int))
        want = sum(np.linalg.lstsq(x[rows, j], y[rows, j], rcond=None)[0][0] for j in range(k))
        assert got[b] == pytest.approx(want, rel=1e-9)


def test_a_constant_control_is_dropped_not_confounded_with_the_intercept():
    n = 10
    x = np.ones((n, 1, 2)) * np.array([1.0, 5.0])  # the control is 5 on every episode
    y = np.arange(n, dtype=float)[:, None]
    assert intercepts(y, _standardized(x), np.ones((1, n)))[0] == pytest.approx(y.mean())


@pytest.mark.parametrize("name", ["is", "pdis", "dr"])
def test_one_logger_gives_exactly_the_ordinary_estimate(name):
    """With one logger every ratio is 1: no control varies, and the ordinary estimate is left."""
    mdp = tb.random_mdp(seed=3, n_states=4, n_actions=3, horizon=8, max_terminate=0.3)
    behavior = tb.random_policy(seed=1, n_states=4, n_actions=3)
    target = tb.random_policy(seed=2, n_states=4, n_actions=3)
    batch = tb.sample_loggers(mdp, [behavior], [1.0], target, 50, seed=4)
    kw = {}
    if name == "dr":
        q, v = tb.oracle_q_values(mdp, target, batch)
        kw = {"q_values": q, "v_values": v}
    cv = estimate_loggers(**batch.logger_inputs(), estimator=name, weighting="balance-cv",
                          n_bootstrap=0, **kw)  # fmt: skip
    plain = estimate(batch.rewards, [p[:, 0] for p in batch.logger_probs], batch.target_probs,
                     estimator=name, n_bootstrap=0, **kw)  # fmt: skip
    assert cv.value == pytest.approx(plain.value, rel=1e-9)


def three_loggers() -> tuple[tb.TabularMDP, list[np.ndarray]]:
    mdp = tb.random_mdp(seed=7, n_states=5, n_actions=3, horizon=10, max_terminate=0.1)
    loggers = [tb.random_policy(seed=k, n_states=5, n_actions=3, min_prob=0.1) for k in (1, 2, 3)]
    return mdp, loggers


@pytest.mark.parametrize("name", ["is", "wis", "pdis", "wpdis", "dr", "wdr"])
def test_consistent_on_a_large_log(name):
    """Over 20,000 episodes of three loggers, within 4 bootstrap standard errors of the exact
    value (the bootstrap interval's width / 3.92), and that is tight (under 5 % of the value);
    DR with a wrong Q (another policy's, its V taken under the target)."""
    mdp, loggers = three_loggers()
    target = 0.5 * loggers[0] + 0.5 * tb.random_policy(seed=8, n_states=5, n_actions=3)
    batch = tb.sample_loggers(mdp, loggers, [0.5, 0.3, 0.2], target, 20_000, seed=11)
    kw = {}
    if name in ("dr", "wdr"):
        q, v = tb.oracle_q_values(mdp, target, batch, q_policy=loggers[1])
        kw = {"q_values": q, "v_values": v}
    res = estimate_loggers(**batch.logger_inputs(), estimator=name, weighting="balance-cv",
                           n_bootstrap=50, **kw)  # fmt: skip
    truth = tb.exact_value(mdp, target)
    se = (res.ci[1] - res.ci[0]) / 3.92
    assert abs(res.value - truth) < 4 * se, (res.value, truth, se)
    assert 4 * se < 0.05 * truth


def test_for_a_logger_never_worse_than_its_own_episodes():
    """Owen & Zhou's bound by Monte Carlo: the target is logger 2 (share 0.2); over 150
    independent logs of 200 episodes, the control-variate PDIS has a smaller error than the
    self-normalized per-logger PDIS (nearly the mean of logger 2's own episodes) and than the
    plain balance heuristic's PDIS."""
    mdp, loggers = three_loggers()
    target = loggers[2]
    truth = tb.exact_value(mdp, target)
    err: dict[str, list[float]] = {"cv": [], "own": [], "balance": []}
    for rep in range(150):
        batch = tb.sample_loggers(mdp, loggers, [0.5, 0.3, 0.2], target, 200, seed=100 + rep)
        inputs = batch.logger_inputs()
        for key, weighting, name in (("cv", "balance-cv", "pdis"), ("own", "own", "wpdis"),
                                     ("balance", "balance", "pdis")):  # fmt: skip
            value = estimate_loggers(**inputs, estimator=name, weighting=weighting,
                                     n_bootstrap=0).value  # fmt: skip
            err[key].append(value - truth)
    rmse = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in err.items()}
    assert rmse["cv"] < 0.8 * rmse["own"], rmse
    assert rmse["cv"] < 0.8 * rmse["balance"], rmse


def test_bootstrap_interval_is_seeded_and_brackets_the_estimate():
    mdp, loggers = three_loggers()
    batch = tb.sample_loggers(mdp, loggers, [0.5, 0.3, 0.2], loggers[0], 100, seed=5)
    kw = dict(batch.logger_inputs(), estimator="wpdis", weighting="balance-cv", n_bootstrap=100)
    a, b = estimate_loggers(**kw, seed=1), estimate_loggers(**kw, seed=1)
    assert a.ci == b.ci
    assert a.ci[0] < a.value < a.ci[1]
    assert estimate_loggers(**kw, seed=2).ci != a.ci


def test_bad_input_is_checked_as_for_the_other_weightings():
    with pytest.raises(OPEInputError, match="must sum to 1"):
        estimate_loggers([np.ones(2), np.ones(1)], LP, [np.ones(2) * 0.5, np.ones(1) * 0.4],
                         shares=[0.5, 0.6], estimator="pdis", weighting="balance-cv")  # fmt: skip
