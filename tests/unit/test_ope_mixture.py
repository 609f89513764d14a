"""Estimators for several loggers (drive_il.ope.mixture): hand-computed weights, exact identities
and Monte Carlo unbiasedness on the tabular MDP, and the bad-input contract."""

from __future__ import annotations

import numpy as np
import pytest

from drive_il.ope import tabular as tb
from drive_il.ope.estimators import (
    _SPECS,
    ESTIMATORS,
    OPEInputError,
    _statistics,
    estimate,
    log_weights,
    pad,
)
from drive_il.ope.mixture import estimate_loggers, logger_log_weights

# Two episodes, two loggers with shares 1/2 each. Episode 0 (driven by logger 0): step 0 the
# loggers give the logged action 0.5 and 0.25, the target 0.5; step 1 they give 0.5 and 1, the
# target 0.5. Episode 1 (logger 1), one step: 0.2 and 0.8, target 0.4.
LP = [np.array([[0.5, 0.25], [0.5, 1.0]]), np.array([[0.2, 0.8]])]
PE = [np.array([0.5, 0.5]), np.array([0.4])]
R = [np.array([1.0, 2.0]), np.array([3.0])]
SHARES = [0.5, 0.5]
LOGGER = np.array([0, 1])
# balance: episode 0 prefix 0: 0.5 / (0.5 * 0.5 + 0.5 * 0.25) = 4/3; prefix 1: 0.25 / (0.5 *
# 0.25 + 0.5 * 0.25) = 1. Episode 1: 0.4 / (0.5 * 0.2 + 0.5 * 0.8) = 0.8.
BALANCE = np.array([[4 / 3, 1.0], [0.8, 0.8]])
# own: episode 0 by logger 0: 1, 1; episode 1 by logger 1: 0.5.
OWN = np.array([[1.0, 1.0], [0.5, 0.5]])


def by_hand(w: np.ndarray) -> dict[str, float]:
    """Every estimator from the (n, H) prefix weights w of the arrays above (gamma = 1)."""
    r = np.array([[1.0, 2.0], [3.0, 0.0]])  # episode 1 continues absorbing: reward 0
    return {
        "is": float(np.mean(w[:, -1] * r.sum(axis=1))),
        "pdis": float(np.mean((w * r).sum(axis=1))),
        "wis": float(np.sum(w[:, -1] * r.sum(axis=1)) / np.sum(w[:, -1])),
        "wpdis": float(np.sum(np.sum(w * r, axis=0) / np.sum(w, axis=0))),
    }


@pytest.mark.parametrize("weighting,w", [("balance", BALANCE), ("own", OWN)])
def test_weights_and_estimates_by_hand(weighting, w):
    log_w = logger_log_weights(LP, PE, SHARES, logger=LOGGER, weighting=weighting)
    np.testing.assert_allclose(np.exp(log_w), w, rtol=1e-12)
    for name, want in by_hand(w).items():
        got = estimate_loggers(
            R, LP, PE, shares=SHARES, logger=LOGGER, weighting=weighting, estimator=name,
            n_bootstrap=0,
        ).value  # fmt: skip
        assert got == pytest.approx(want, rel=1e-12), name


def test_one_logger_gives_exactly_the_ordinary_estimates():
    mdp = tb.random_mdp(seed=3, n_states=4, n_actions=3, horizon=8, max_terminate=0.3)
    b = tb.random_policy(seed=1, n_states=4, n_actions=3)
    e = tb.random_policy(seed=2, n_states=4, n_actions=3)
    batch = tb.sample_loggers(mdp, [b], [1.0], e, 60, seed=5)
    q, v = tb.oracle_q_values(mdp, e, batch)
    np.testing.assert_array_equal(
        logger_log_weights(batch.logger_probs, batch.target_probs, [1.0]),
        log_weights(batch.behavior_probs, batch.target_probs),
    )
    for name in ESTIMATORS:
        kw = {"q_values": q, "v_values": v} if "dr" in name else {}
        one = estimate(**batch.estimate_inputs(), estimator=name, **kw)
        for weighting in ("balance", "own"):
            mix = estimate_loggers(
                **batch.logger_inputs(), estimator=name, weighting=weighting, **kw
            )
            assert (mix.value, mix.ci, mix.ess) == (one.value, one.ci, one.ess), (name, weighting)


def test_identical_loggers_weight_like_one_logger():
    lp = [np.stack([p, p, p], axis=1) for p in (np.array([0.5, 0.2]), np.array([0.3]))]
    pe = [np.array([0.25, 0.4]), np.array([0.6])]
    one = log_weights([e[:, 0] for e in lp], pe)
    for weighting in ("balance", "own"):
        got = logger_log_weights(
            lp, pe, [0.2, 0.3, 0.5], logger=np.array([2, 0]), weighting=weighting
        )
        np.testing.assert_allclose(got, one, rtol=1e-12)


def test_balance_weights_of_a_logger_are_at_most_one_over_its_share():
    mdp = tb.random_mdp(seed=4, n_states=5, n_actions=3, horizon=20)
    loggers = [tb.random_policy(seed=k, n_states=5, n_actions=3, min_prob=0.02) for k in range(3)]
    shares = [0.5, 0.3, 0.2]
    for k in range(3):
        batch = tb.sample_loggers(mdp, loggers, shares, loggers[k], 300, seed=k)
        w = np.exp(logger_log_weights(batch.logger_probs, batch.target_probs, shares))
        assert w.max() <= 1 / shares[k] * (1 + 1e-12)
        own = np.exp(logger_log_weights(batch.logger_probs, batch.target_probs, shares,
                                        logger=batch.logger, weighting="own"))  # fmt: skip
        assert own.max() > 1 / shares[k]  # per-logger weights of other loggers' episodes are not


def deterministic_mdp(seed: int) -> tb.TabularMDP:
    """Deterministic transitions (terminating from some (s, a)) and a fixed initial state."""
    rng = np.random.default_rng(seed)
    n_s, n_a = 4, 3
    nxt = rng.integers(0, n_s + 1, size=(n_s, n_a))
    return tb.TabularMDP(
        transitions=np.eye(n_s + 1)[nxt],
        rewards=rng.uniform(0, 1, size=(n_s, n_a)),
        initial=np.eye(n_s)[1],
        horizon=6,
    )


@pytest.mark.parametrize("weighting", ["balance", "own"])
def test_dr_and_wdr_with_the_exact_q_are_exact_on_a_deterministic_mdp(weighting):
    """With deterministic transitions r_t + V_{t+1}(s_{t+1}) = Q_t(s_t, a_t), so every
    correction term vanishes and DR = WDR = V_0(s_0) on every log, whatever the weights."""
    mdp = deterministic_mdp(0)
    loggers = [tb.random_policy(seed=k, n_states=4, n_actions=3) for k in (1, 2)]
    target = tb.random_policy(seed=9, n_states=4, n_actions=3)
    truth = tb.exact_value(mdp, target)
    batch = tb.sample_loggers(mdp, loggers, [0.6, 0.4], target, 25, seed=1)
    q, v = tb.oracle_q_values(mdp, target, batch)
    for name in ("dr", "wdr"):
        res = estimate_loggers(
            **batch.logger_inputs(), estimator=name, weighting=weighting, q_values=q,
            v_values=v, n_bootstrap=50,
        )  # fmt: skip
        assert res.value == pytest.approx(truth, rel=1e-12)
        assert res.ci == pytest.approx((truth, truth), rel=1e-12)


@pytest.mark.parametrize("weighting", ["balance", "own"])
def test_dr_with_zero_q_is_pdis_and_wdr_is_wpdis(weighting):
    mdp = tb.random_mdp(seed=5, n_states=3, n_actions=2, horizon=7)
    loggers = [tb.random_policy(seed=k, n_states=3, n_actions=2) for k in (1, 2, 3)]
    target = tb.random_policy(seed=4, n_states=3, n_actions=2)
    batch = tb.sample_loggers(mdp, loggers, [0.2, 0.5, 0.3], target, 40, seed=2)
    zeros = [np.zeros(len(r)) for r in batch.rewards]
    kw = dict(batch.logger_inputs(), weighting=weighting, n_bootstrap=0)
    for dr, pd in (("dr", "pdis"), ("wdr", "wpdis")):
        a = estimate_loggers(**kw, estimator=dr, q_values=zeros, v_values=zeros).value
        assert a == pytest.approx(estimate_loggers(**kw, estimator=pd).value, rel=1e-12)


def three_loggers() -> tuple[tb.TabularMDP, list[np.ndarray], np.ndarray]:
    """A random MDP (H = 10), three overlapping loggers and a target half-way to logger 0."""
    mdp = tb.random_mdp(seed=7, n_states=5, n_actions=3, horizon=10, max_terminate=0.1)
    loggers = [tb.random_policy(seed=k, n_states=5, n_actions=3, min_prob=0.1) for k in (1, 2, 3)]
    target = 0.5 * loggers[0] + 0.5 * tb.random_policy(seed=8, n_states=5, n_actions=3)
    return mdp, loggers, target


@pytest.fixture(scope="module")
def big_log() -> tb.LoggerBatch:
    mdp, loggers, target = three_loggers()
    return tb.sample_loggers(mdp, loggers, [0.5, 0.3, 0.2], target, 20_000, seed=11)


def per_episode_terms(batch: tb.LoggerBatch, name: str, weighting: str, **kw) -> np.ndarray:
    """The i.i.d. per-episode terms whose mean is the ordinary estimator ``name``."""
    log_w = logger_log_weights(batch.logger_probs, batch.target_probs, batch.shares,
                               logger=batch.logger, weighting=weighting)  # fmt: skip
    q, v = (pad(kw["q_values"]), pad(kw["v_values"])) if kw else (None, None)
    return _statistics(pad(batch.rewards), log_w, q, v, _SPECS[name], 1.0)[0][:, 0]


@pytest.mark.parametrize("weighting", ["balance", "own"])
@pytest.mark.parametrize("name", ["is", "pdis", "dr"])
def test_unbiased_by_monte_carlo(big_log, weighting, name):
    """The ordinary estimators are unbiased under either weighting: over 20,000 episodes of three
    overlapping loggers, within 4 standard errors of the exact value (the per-episode terms are
    i.i.d., so their SE is std / sqrt(n)); DR with a wrong Q (another policy's) too."""
    mdp, loggers, target = three_loggers()
    kw = {}
    if name == "dr":
        q, v = tb.oracle_q_values(mdp, target, big_log, q_policy=loggers[1])
        kw = {"q_values": q, "v_values": v}
    res = estimate_loggers(**big_log.logger_inputs(), estimator=name, weighting=weighting,
                           n_bootstrap=0, **kw)  # fmt: skip
    terms = per_episode_terms(big_log, name, weighting, **kw)
    assert res.value == pytest.approx(terms.mean(), rel=1e-12)
    se = float(np.std(terms, ddof=1) / np.sqrt(len(terms)))
    truth = tb.exact_value(mdp, target)
    assert abs(res.value - truth) < 4 * se, (res.value, truth, se)
    assert 4 * se < 0.1 * truth  # the check has teeth: a 10 % bias fails it


@pytest.mark.parametrize("weighting", ["balance", "own"])
@pytest.mark.parametrize("name", ["wis", "wpdis", "wdr"])
def test_weighted_estimators_are_consistent(big_log, weighting, name):
    mdp, _, target = three_loggers()
    q, v = tb.oracle_q_values(mdp, target, big_log)
    kw = {"q_values": q, "v_values": v} if name == "wdr" else {}
    res = estimate_loggers(**big_log.logger_inputs(), estimator=name, weighting=weighting,
                           n_bootstrap=0, **kw)  # fmt: skip
    assert res.value == pytest.approx(tb.exact_value(mdp, target), rel=0.01)


def test_balance_has_less_variance_than_own_where_loggers_overlap():
    """The target is close to logger 0 and far from logger 1: per-logger weighting gives some of
    logger 1's episodes large weights, the balance heuristic does not. Both unbiased, so the
    variance of the per-episode terms is n times each estimator's MSE."""
    mdp = tb.random_mdp(seed=2, n_states=4, n_actions=3, horizon=10, max_terminate=0.1)
    near = tb.random_policy(seed=1, n_states=4, n_actions=3, min_prob=0.1)
    far = tb.random_policy(seed=5, n_states=4, n_actions=3, min_prob=0.05)
    target = 0.8 * near + 0.2 * tb.random_policy(seed=6, n_states=4, n_actions=3)
    batch = tb.sample_loggers(mdp, [near, far], [0.5, 0.5], target, 20_000, seed=3)
    var = {w: float(np.var(per_episode_terms(batch, "pdis", w))) for w in ("balance", "own")}
    assert var["balance"] < 0.5 * var["own"], var


# ---------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "change,needle",
    [
        ({"shares": [0.5, 0.6]}, "must sum to 1"),
        ({"shares": [1.5, -0.5]}, "logger 1's share is -0.5"),
        ({"shares": [0.5, float("nan")]}, "finite"),
        ({"shares": [1.0]}, "1 logger shares for 2 loggers"),
        (
            {"logger_probs": [np.array([[0.5, np.nan], [0.5, 1.0]]), LP[1]]},
            "episode 0, step 0: logger 1's probability of the logged action is missing",
        ),
        (
            {"logger_probs": [np.array([[0.5, 0.25], [0.0, 0.0]]), LP[1]]},
            "episode 0, step 1: no logger could take the logged action",
        ),
        (
            {"logger_probs": [np.array([[0.5, 0.25], [0.0, 1.0]]), LP[1]]},
            "episode 0, step 1: the logged action has probability 0 under logger 0",
        ),
        ({"logger_probs": [np.array([[0.5, 1.25], [0.5, 1.0]]), LP[1]]}, "outside [0, 1]"),
        ({"logger_probs": [LP[0]]}, "logger_probs has 1 episodes"),
        ({"logger": np.array([0, 2])}, "episode 1: index 2 not in [0, 2)"),
        ({"logger": None, "weighting": "own"}, "needs logger"),
        ({"weighting": "mine"}, "unknown weighting 'mine'"),
    ],
)
def test_bad_input_names_episode_and_step(change, needle):
    kw = {"shares": SHARES, "logger": LOGGER, "weighting": "balance", "logger_probs": LP}
    kw.update(change)
    with pytest.raises(OPEInputError) as info:
        estimate_loggers(R, kw.pop("logger_probs"), PE, estimator="is", **kw)
    assert needle in str(info.value)


def test_without_the_driving_logger_some_logger_must_explain_the_whole_episode():
    lp = [np.array([[0.5, 0.0], [0.0, 1.0]])]  # each step possible, the episode under neither
    with pytest.raises(OPEInputError, match="no single logger could have taken all its actions"):
        estimate_loggers([np.ones(2)], lp, [np.ones(2) * 0.5], shares=SHARES, estimator="is")
