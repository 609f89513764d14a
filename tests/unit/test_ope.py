"""Off-policy estimators: hand-computed cases, exact identities, statistics on a tabular MDP."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

from drive_il.ope import (
    ESTIMATORS,
    OPEInputError,
    OPEResult,
    estimate,
    estimate_from_distributions,
    fit_fqe,
)
from drive_il.ope import tabular as tb

GAMMA = 0.9

# --------------------------------------------------------------------------- hand-computed case
# Two ragged episodes, gamma = 0.5.
#   episode 0: r = [1, 2], pi_b = [0.5, 0.5], pi_e = [0.25, 1.0] -> rho = [0.5, 2], w = [0.5, 1]
#   episode 1: r = [3],    pi_b = [0.8],      pi_e = [0.4]       -> rho = [0.5],    w = [0.5]
#              padded: r = [3, 0], w = [0.5, 0.5] (weight carried forward)
# Returns G = [1 + 0.5 * 2, 3] = [2, 3]; final weights [1, 0.5].
HAND = {
    "rewards": [np.array([1.0, 2.0]), np.array([3.0])],
    "behavior_probs": [np.array([0.5, 0.5]), np.array([0.8])],
    "target_probs": [np.array([0.25, 1.0]), np.array([0.4])],
}
HAND_Q = [np.array([1.0, 1.0]), np.array([2.0])]
HAND_V = [np.array([2.0, 0.5]), np.array([1.0])]
HAND_EXPECTED = {
    # (1 * 2 + 0.5 * 3) / 2
    "is": 1.75,
    # ep0: 0.5 * 1 + 0.5 * 1 * 2 = 1.5; ep1: 0.5 * 3 = 1.5
    "pdis": 1.5,
    # (1 * 2 + 0.5 * 3) / (1 + 0.5)
    "wis": 7.0 / 3.0,
    # t=0: shares [1/2, 1/2] . [1, 3] = 2; t=1: shares [2/3, 1/3] . [2, 0] = 4/3, times 0.5
    "wpdis": 2.0 + 2.0 / 3.0,
    # ep0: V_DR(1) = 0.5 + 2 (2 - 1) = 2.5; V_DR(0) = 2 + 0.5 (1 + 0.5 * 2.5 - 1) = 2.625
    # ep1: V_DR(0) = 1 + 0.5 (3 - 2) = 1.5
    "dr": (2.625 + 1.5) / 2.0,
    # t=0: [1/2, 1/2] . V_0 [2, 1] + [1/2, 1/2] . (r - Q) [0, 1] = 2
    # t=1: [1/2, 1/2] . V_1 [0.5, 0] + [2/3, 1/3] . (r - Q) [1, 0] = 1/4 + 2/3, times 0.5
    "wdr": 2.0 + 0.5 * (0.25 + 2.0 / 3.0),
}


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_hand_computed(estimator: str) -> None:
    res = estimate(**HAND, estimator=estimator, gamma=0.5, q_values=HAND_Q, v_values=HAND_V)
    assert isinstance(res, OPEResult)
    np.testing.assert_allclose(res.value, HAND_EXPECTED[estimator], rtol=1e-12)
    np.testing.assert_allclose(res.ess, 1.5**2 / (1.0**2 + 0.5**2), rtol=1e-12)  # 1.8
    np.testing.assert_allclose(res.max_weight, 1.0 / 1.5, rtol=1e-12)
    assert (res.n, res.estimator, res.uncovered_mass) == (2, estimator, 0.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.value = 0.0  # type: ignore[misc]


def _random_episodes(
    rng: np.random.Generator, n: int, max_len: int = 8
) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Ragged random (rewards, behavior_probs, target_probs)."""
    lengths = rng.integers(1, max_len + 1, size=n)
    rewards = [rng.normal(size=t) for t in lengths]
    pb = [rng.uniform(0.1, 1.0, size=t) for t in lengths]
    pe = [rng.uniform(0.0, 1.0, size=t) for t in lengths]
    return rewards, pb, pe


def _returns(rewards: list[np.ndarray], gamma: float) -> np.ndarray:
    return np.array([r @ gamma ** np.arange(len(r)) for r in rewards])


def test_wis_on_one_episode_returns_its_discounted_return() -> None:
    r, pb, pe = _random_episodes(np.random.default_rng(0), 1, max_len=12)
    res = estimate(r, pb, pe, estimator="wis", gamma=GAMMA)
    np.testing.assert_allclose(res.value, _returns(r, GAMMA)[0], rtol=1e-12)
    is_value = estimate(r, pb, pe, estimator="is", gamma=GAMMA).value
    assert not np.isclose(is_value, res.value)  # the weight is not 1: WIS really normalizes


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_on_policy_every_estimator_is_the_average_return(estimator: str) -> None:
    rng = np.random.default_rng(1)
    r, pb, _ = _random_episodes(rng, 30)
    # action-independent Q with V = Q is consistent with any policy, so DR adds nothing
    q = [rng.normal(size=len(x)) for x in r]
    res = estimate(r, pb, pb, estimator=estimator, gamma=GAMMA, q_values=q, v_values=q)
    np.testing.assert_allclose(res.value, _returns(r, GAMMA).mean(), rtol=1e-12)
    np.testing.assert_allclose(res.ess, 30.0, rtol=1e-12)
    np.testing.assert_allclose(res.max_weight, 1.0 / 30.0, rtol=1e-12)


@pytest.mark.parametrize(("doubly_robust", "plain"), [("dr", "pdis"), ("wdr", "wpdis")])
def test_doubly_robust_with_zero_q_is_per_decision_is(doubly_robust: str, plain: str) -> None:
    r, pb, pe = _random_episodes(np.random.default_rng(2), 40)
    zeros = [np.zeros(len(x)) for x in r]
    dr = estimate(r, pb, pe, estimator=doubly_robust, gamma=GAMMA, q_values=zeros, v_values=zeros)
    base = estimate(r, pb, pe, estimator=plain, gamma=GAMMA)
    np.testing.assert_allclose(dr.value, base.value, rtol=1e-12)
    np.testing.assert_allclose(dr.ci, base.ci, rtol=1e-12)


def test_zero_target_probability_gives_zero_weight() -> None:
    r = [np.array([1.0, 1.0]), np.array([5.0])]
    pb = [np.array([0.5, 0.5]), np.array([0.5])]
    pe = [np.array([0.5, 0.5]), np.array([0.0])]
    np.testing.assert_allclose(estimate(r, pb, pe, estimator="is").value, 1.0)
    np.testing.assert_allclose(estimate(r, pb, pe, estimator="wis").value, 2.0)
    res = estimate(r, pb, pe, estimator="wpdis")
    np.testing.assert_allclose((res.value, res.ess, res.max_weight), (2.0, 1.0, 1.0))


def test_all_weights_zero_at_a_step_contributes_nothing() -> None:
    # a deterministic target disagrees with every logged action at step 1: shares there are 0/0
    r = [np.array([1.0, 1.0, 1.0]), np.array([2.0, 2.0])]
    pb = [np.array([0.5, 0.5, 0.5]), np.array([0.5, 0.5])]
    pe = [np.array([1.0, 0.0, 1.0]), np.array([1.0, 0.0])]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        wpdis = estimate(r, pb, pe, estimator="wpdis", n_bootstrap=50)
        wis = estimate(r, pb, pe, estimator="wis", n_bootstrap=50)
    np.testing.assert_allclose(wpdis.value, 1.5)  # step 0 only: shares [1/2, 1/2] . [1, 2]
    assert wis.value == 0.0 and wis.ess == 0.0 and np.isnan(wis.max_weight)
    assert np.isfinite(wpdis.ci).all() and wis.ci == (0.0, 0.0)


# --------------------------------------------------------------------------- long horizons


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_horizon_200_with_ratios_of_3_stays_finite(estimator: str) -> None:
    n, horizon = 5, 200
    r = [np.ones(horizon)] * n
    pb, pe = [np.full(horizon, 0.3)] * n, [np.full(horizon, 0.9)] * n
    zeros = [np.zeros(horizon)] * n
    res = estimate(r, pb, pe, estimator=estimator, q_values=zeros, v_values=zeros)
    assert np.isfinite([res.value, res.ess, res.max_weight, *res.ci]).all()
    expected = {
        "is": 200.0 * 3.0**200,
        "pdis": sum(3.0 ** (t + 1) for t in range(horizon)),
        "wis": 200.0,
        "wpdis": 200.0,
    }
    expected["dr"], expected["wdr"] = expected["pdis"], expected["wpdis"]
    np.testing.assert_allclose(res.value, expected[estimator], rtol=1e-9)
    np.testing.assert_allclose((res.ess, res.max_weight), (n, 1.0 / n), rtol=1e-9)


@pytest.mark.parametrize("estimator", ["wis", "wpdis", "wdr"])
def test_weighted_estimators_survive_weights_beyond_float_range(estimator: str) -> None:
    # ratio 1000 for 200 steps: w = 1e600 overflows a float; only the shares matter
    horizon = 200
    pb = [np.full(horizon, 1e-3), np.r_[1.0, np.full(horizon - 1, 1e-3)]]
    pe = [np.ones(horizon), np.ones(horizon)]
    r = [np.ones(horizon), np.full(horizon, 0.5)]
    zeros = [np.zeros(horizon)] * 2
    res = estimate(r, pb, pe, estimator=estimator, q_values=zeros, v_values=zeros, n_bootstrap=20)
    share = 1000.0 / 1001.0  # episode 0 carries 1000 times episode 1's weight at every step
    np.testing.assert_allclose(res.value, horizon * (share + 0.5 * (1 - share)), rtol=1e-9)
    np.testing.assert_allclose(res.ess, 1001.0**2 / (1000.0**2 + 1.0), rtol=1e-9)
    np.testing.assert_allclose(res.max_weight, share, rtol=1e-9)
    assert np.isfinite(res.ci).all()


# --------------------------------------------------------------------------- tabular MDP


@pytest.fixture(scope="module")
def mdp_data() -> dict:
    mdp = tb.random_mdp(seed=1, n_states=3, n_actions=2, horizon=6, max_terminate=0.5)
    behavior = tb.random_policy(seed=2, n_states=3, n_actions=2, min_prob=0.2)
    target = tb.random_policy(seed=3, n_states=3, n_actions=2, min_prob=0.2)
    batch = tb.sample_episodes(mdp, behavior, target, 20_000, seed=4)
    q_values, v_values = tb.oracle_q_values(mdp, target, batch, GAMMA)
    return {
        "q_values": q_values,
        "v_values": v_values,
        "mdp": mdp,
        "behavior": behavior,
        "target": target,
        "batch": batch,
        "truth": tb.exact_value(mdp, target, GAMMA),
        "behavior_value": tb.exact_value(mdp, behavior, GAMMA),
    }


def test_tabular_sampler_matches_dynamic_programming(mdp_data: dict) -> None:
    batch = mdp_data["batch"]
    lengths = np.array([len(r) for r in batch.rewards])
    assert 0.3 < np.mean(lengths < 6) < 0.9  # plenty of early terminations
    assert all(d[-1] == (s[-1] == 3) for d, s in zip(batch.dones, batch.states))
    returns = batch.returns(GAMMA)  # on-policy returns of the behavior
    se = returns.std(ddof=1) / math.sqrt(len(returns))
    assert abs(returns.mean() - mdp_data["behavior_value"]) < 3 * se


@pytest.mark.parametrize("estimator", ["is", "pdis"])
def test_is_and_pdis_are_unbiased_with_early_termination(mdp_data: dict, estimator: str) -> None:
    batch, truth = mdp_data["batch"], mdp_data["truth"]
    size = 100
    values = np.array(
        [
            estimate(
                batch.rewards[k : k + size],
                batch.behavior_probs[k : k + size],
                batch.target_probs[k : k + size],
                estimator=estimator,
                gamma=GAMMA,
                n_bootstrap=0,
            ).value
            for k in range(0, len(batch), size)
        ]
    )
    se = values.std(ddof=1) / math.sqrt(len(values))
    assert abs(values.mean() - truth) < 3 * se
    assert abs(mdp_data["behavior_value"] - truth) > 10 * se  # the test can tell them apart


@pytest.mark.parametrize("estimator", ["wis", "wpdis", "dr", "wdr"])
def test_weighted_and_doubly_robust_are_consistent_with_ragged_episodes(
    mdp_data: dict, estimator: str
) -> None:
    batch, q, v = mdp_data["batch"], mdp_data["q_values"], mdp_data["v_values"]
    res = estimate(
        **batch.estimate_inputs(), estimator=estimator, gamma=GAMMA, q_values=q, v_values=v
    )
    # standard error here is about 0.006; normalizing only over running episodes is off by ~1
    assert abs(res.value - mdp_data["truth"]) < 0.03
    assert res.ci[0] < res.value < res.ci[1]


def test_doubly_robust_with_true_q_is_exact_on_deterministic_mdp() -> None:
    # deterministic dynamics: r_t + gamma V_{t+1}(s_{t+1}) = Q_t(s_t, a_t), so every term cancels
    to = np.eye(3)  # rows: next state 0, 1, terminal (2)
    mdp = tb.TabularMDP(
        transitions=np.stack([np.stack([to[1], to[0]]), np.stack([to[2], to[0]])]),
        rewards=np.array([[0.3, 1.0], [2.0, -0.5]]),
        initial=np.array([1.0, 0.0]),
        horizon=5,
    )
    behavior = tb.random_policy(seed=5, n_states=2, n_actions=2, min_prob=0.2)
    target = tb.random_policy(seed=6, n_states=2, n_actions=2, min_prob=0.2)
    batch = tb.sample_episodes(mdp, behavior, target, 50, seed=7)
    assert len({len(r) for r in batch.rewards}) > 1  # ragged
    q, v = tb.oracle_q_values(mdp, target, batch, GAMMA)
    truth = tb.exact_value(mdp, target, GAMMA)
    for estimator in ("dr", "wdr"):
        res = estimate(
            **batch.estimate_inputs(), estimator=estimator, gamma=GAMMA, q_values=q, v_values=v
        )
        np.testing.assert_allclose(res.value, truth, rtol=1e-10)
    pdis = estimate(**batch.estimate_inputs(), estimator="pdis", gamma=GAMMA).value
    assert abs(pdis - truth) > 1e-3


# --------------------------------------------------------------------------- FQE


def test_fqe_backs_up_the_target_expectation_not_the_max() -> None:
    # s0 = [1, 0], s1 = [0, 1]; pi_e(. | s1) = (0.1, 0.9); Q(s1, 0) = 3, Q(s1, 1) = 1
    # Q(s0, 0) = 0 + 0.9 (0.1 * 3 + 0.9 * 1) = 1.08 (the greedy backup would give 2.7)
    s0, s1, end = [1.0, 0.0], [0.0, 1.0], [0.0, 0.0]
    fq = fit_fqe(
        states=[np.array([s0, s1, end]), np.array([s1])],  # (T+1, d) and (T, d)
        actions=[np.array([0, 1]), np.array([0])],
        rewards=[np.array([0.0, 1.0]), np.array([3.0])],
        dones=[np.array([False, True]), np.array([False])],
        target_dists=[np.array([[0.5, 0.5], [0.1, 0.9], [0.5, 0.5]]), np.array([[0.1, 0.9]])],
        gamma=0.9,
        ridge=0.0,
        fit_intercept=False,
    )
    np.testing.assert_allclose(np.concatenate(fq.q_values), [1.08, 1.0, 3.0], atol=1e-10)
    # V(s0) = 0.5 * 1.08 + 0.5 * Q(s0, 1) with Q(s0, 1) = 0 (never logged); V(s1) = 1.2
    np.testing.assert_allclose(np.concatenate(fq.v_values), [0.54, 1.2, 1.2], atol=1e-10)
    np.testing.assert_allclose(fq.q(np.array([s0, s1])), [[1.08, 0.0], [3.0, 1.0]], atol=1e-10)


def test_fqe_recovers_tabular_q_and_feeds_doubly_robust(mdp_data: dict) -> None:
    batch, n_states, horizon = mdp_data["batch"], 3, 6
    one_hot = np.eye(horizon * n_states)  # features: one-hot of (t, s_t)
    sub = slice(0, 5000)
    states = [
        one_hot[np.arange(len(a)) * n_states + s[:-1]]
        for s, a in zip(batch.states[sub], batch.actions[sub])
    ]
    fq = fit_fqe(
        states,
        batch.actions[sub],
        batch.rewards[sub],
        batch.dones[sub],
        batch.target_dists[sub],
        gamma=GAMMA,
        n_iterations=horizon,
        ridge=1e-6,
        fit_intercept=False,
    )
    q_true, v_true = mdp_data["q_values"], mdp_data["v_values"]
    np.testing.assert_allclose(np.concatenate(fq.q_values), np.concatenate(q_true[sub]), atol=0.08)
    np.testing.assert_allclose(np.concatenate(fq.v_values), np.concatenate(v_true[sub]), atol=0.05)
    res = estimate(
        batch.rewards[sub],
        batch.behavior_probs[sub],
        batch.target_probs[sub],
        estimator="dr",
        gamma=GAMMA,
        q_values=fq.q_values,
        v_values=fq.v_values,
        n_bootstrap=0,
    )
    assert abs(res.value - mdp_data["truth"]) < 0.05


# --------------------------------------------------------------------------- coverage


DISTS = {
    "rewards": [np.array([1.0, 2.0]), np.array([3.0])],
    "behavior_dists": [np.array([[0.5, 0.5, 0.0], [0.2, 0.8, 0.0]]), np.array([[0.5, 0.5, 0.0]])],
    "target_dists": [np.array([[0.5, 0.5, 0.0], [0.4, 0.4, 0.2]]), np.array([[1.0, 0.0, 0.0]])],
    "actions": [np.array([0, 1]), np.array([0])],
}


def test_coverage_violation_raises_naming_episode_step_and_action() -> None:
    with pytest.raises(OPEInputError, match=r"episode 0, step 1: .*action 2"):
        estimate_from_distributions(**DISTS, estimator="wis")


def test_coverage_report_gives_uncovered_target_mass() -> None:
    res = estimate_from_distributions(**DISTS, estimator="wis", on_uncovered="report")
    np.testing.assert_allclose(res.uncovered_mass, 0.2 / 3)  # 0.2 at one of three steps
    direct = estimate(
        DISTS["rewards"],
        [np.array([0.5, 0.8]), np.array([0.5])],
        [np.array([0.5, 0.4]), np.array([1.0])],
        estimator="wis",
    )
    assert dataclasses.replace(res, uncovered_mass=0.0) == direct


def test_covered_distributions_report_zero_uncovered_mass() -> None:
    covered = dict(DISTS, target_dists=[DISTS["behavior_dists"][0], np.array([[0.9, 0.1, 0.0]])])
    res = estimate_from_distributions(**covered, estimator="is")
    assert res.uncovered_mass == 0.0
    np.testing.assert_allclose(res.value, (3.0 + 3.0 * 1.8) / 2)  # ep0 on-policy, ep1 rho 1.8


# --------------------------------------------------------------------------- validation


def _mutated(**changes: object) -> dict:
    base = {
        "rewards": [np.array([1.0, 2.0]), np.array([0.0, 1.0, 2.0])],
        "behavior_probs": [np.array([0.5, 0.5]), np.array([0.5, 0.5, 0.5])],
        "target_probs": [np.array([0.5, 0.5]), np.array([0.5, 0.5, 0.5])],
    }
    return {**base, **changes}


EP1 = [np.array([0.5, 0.5])]  # a valid episode 0 for the probability sequences


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (_mutated(rewards=None), r"rewards is missing"),
        (_mutated(rewards=[], behavior_probs=[], target_probs=[]), r"rewards is empty"),
        (_mutated(rewards=[np.ones(2), np.array([])]), r"rewards: episode 1 is empty"),
        (_mutated(behavior_probs=EP1), r"behavior_probs has 1 episodes but rewards has 2"),
        (
            _mutated(target_probs=[*EP1, np.array([0.5, 0.5])]),
            r"episode 1: rewards has 3 steps but target_probs has 2 \(step 2",
        ),
        (
            _mutated(behavior_probs=[*EP1, np.array([0.5, 0.5, 1.5])]),
            r"behavior_probs: episode 1, step 2: probability outside \[0, 1\]",
        ),
        (
            _mutated(target_probs=[np.array([0.5, -0.1]), np.array([0.5, 0.5, 0.5])]),
            r"target_probs: episode 0, step 1: probability outside \[0, 1\]",
        ),
        (
            _mutated(rewards=[np.ones(2), np.array([0.0, np.nan, 1.0])]),
            r"rewards: episode 1, step 1: value is NaN or infinite",
        ),
        (
            _mutated(target_probs=[*EP1, np.array([0.5, 0.5, np.inf])]),
            r"target_probs: episode 1, step 2: value is NaN or infinite",
        ),
        (
            _mutated(behavior_probs=[*EP1, np.array([0.5, 0.0, 0.5])]),
            r"behavior_probs: episode 1, step 1: the logged action has behavior probability 0",
        ),
        (_mutated(rewards=[np.ones((2, 2)), np.ones(3)]), r"rewards: episode 0: expected a 1-D"),
        (_mutated(rewards=1.0), r"rewards must be a sequence of per-episode arrays"),
    ],
)
def test_invalid_inputs_raise_naming_episode_and_step(kwargs: dict, message: str) -> None:
    with pytest.raises(OPEInputError, match=message):
        estimate(**kwargs, estimator="pdis")


def test_unknown_estimator_lists_the_valid_ones() -> None:
    with pytest.raises(OPEInputError, match="unknown estimator 'dm'; choose from is, pdis, wis"):
        estimate(**_mutated(), estimator="dm")
    assert issubclass(OPEInputError, ValueError)


def test_doubly_robust_inputs_are_checked() -> None:
    with pytest.raises(OPEInputError, match=r"'wdr' needs q_values"):
        estimate(**_mutated(), estimator="wdr")
    q = [np.zeros(2), np.zeros(3)]
    with pytest.raises(OPEInputError, match=r"episode 1: rewards has 3 steps but v_values has 2"):
        estimate(**_mutated(), estimator="dr", q_values=q, v_values=[np.zeros(2), np.zeros(2)])
    bad_q = [np.zeros(2), np.array([0.0, 0.0, np.nan])]
    with pytest.raises(OPEInputError, match=r"q_values: episode 1, step 2"):
        estimate(**_mutated(), estimator="dr", q_values=bad_q, v_values=q)


@pytest.mark.parametrize("gamma", [-0.1, 1.5, float("nan")])
def test_gamma_outside_unit_interval_raises(gamma: float) -> None:
    with pytest.raises(OPEInputError, match="gamma"):
        estimate(**_mutated(), estimator="is", gamma=gamma)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (
            {"behavior_dists": [DISTS["behavior_dists"][0], np.array([[0.5, 0.4, 0.0]])]},
            r"behavior_dists: episode 1, step 0: action probabilities do not sum to 1",
        ),
        (
            {"target_dists": [DISTS["target_dists"][0], np.array([[0.5, 0.5 + 1e-5, 0.0]])]},
            r"target_dists: episode 1, step 0: action probabilities do not sum to 1",
        ),
        ({"actions": [np.array([0, 3]), np.array([0])]}, r"actions: episode 0, step 1: not in"),
        ({"actions": [np.array([0.0, 1.0]), np.array([0])]}, r"actions: episode 0: .*integers"),
        ({"on_uncovered": "ignore"}, r"on_uncovered must be 'raise' or 'report'"),
        (
            {"behavior_dists": [DISTS["behavior_dists"][0], np.ones((1, 2)) / 2]},
            r"behavior_dists: episode 1: 2 actions",
        ),
    ],
)
def test_invalid_distributions_raise(changes: dict, message: str) -> None:
    kwargs = {**DISTS, "on_uncovered": "report", **changes}
    with pytest.raises(OPEInputError, match=message):
        estimate_from_distributions(**kwargs, estimator="is")


def test_zero_behavior_probability_of_logged_action_raises_from_distributions() -> None:
    kwargs = dict(DISTS, actions=[np.array([0, 2]), np.array([0])])
    with pytest.raises(OPEInputError, match=r"episode 0, step 1: the logged action has behavior"):
        estimate_from_distributions(**kwargs, estimator="is", on_uncovered="report")


# --------------------------------------------------------------------------- bootstrap


def test_bootstrap_interval_is_deterministic_two_sided_and_contains_the_estimate() -> None:
    rng = np.random.default_rng(8)
    r, pb, pe = _random_episodes(rng, 400)
    runs = [estimate(r, pb, pe, estimator="wpdis", gamma=GAMMA, seed=s) for s in (3, 3, 4)]
    assert runs[0].ci == runs[1].ci
    assert runs[0].ci != runs[2].ci
    assert runs[0].ci[0] < runs[0].value < runs[0].ci[1]
    assert estimate(r, pb, pe, estimator="wpdis", n_bootstrap=0).ci != runs[0].ci
    assert np.isnan(estimate(r, pb, pe, estimator="wpdis", n_bootstrap=0).ci).all()
    # on-policy IS is a sample mean: its 95% interval is about mean +- 1.96 standard errors
    res = estimate(r, pb, pb, estimator="is", gamma=GAMMA, n_bootstrap=2000)
    returns = _returns(r, GAMMA)
    half = 1.96 * returns.std(ddof=1) / math.sqrt(len(returns))
    low, high = res.ci
    np.testing.assert_allclose((high - low) / 2, half, rtol=0.08)  # a one-sided 90% is 16% off
    assert abs((high + low) / 2 - returns.mean()) < 0.1 * half


def test_shared_fqe_on_one_hot_state_action_features_equals_per_action_fqe(mdp_data: dict) -> None:
    # psi(s, a) = one-hot of (t, s, a) spans exactly what one-hot (t, s) with a weight vector per
    # action spans, and its ridge problem is block-diagonal: the two models are the same.
    batch, n_states, n_actions, horizon = mdp_data["batch"], 3, 2, 6
    sub = slice(0, 2000)
    idx = [
        np.arange(len(a)) * n_states + s[:-1] for s, a in zip(batch.states[sub], batch.actions[sub])
    ]
    state = [np.eye(horizon * n_states)[i] for i in idx]
    state_action = [
        np.eye(horizon * n_states * n_actions)[i[:, None] * n_actions + np.arange(n_actions)]
        for i in idx
    ]
    common = dict(
        actions=batch.actions[sub],
        rewards=batch.rewards[sub],
        dones=batch.dones[sub],
        target_dists=batch.target_dists[sub],
        gamma=GAMMA,
        n_iterations=horizon,
        ridge=1e-3,
        fit_intercept=False,
    )
    per_action = fit_fqe(state, **common)
    shared = fit_fqe(state_action, **common)
    assert shared.weights.shape == (horizon * n_states * n_actions,)
    np.testing.assert_allclose(
        np.concatenate(shared.q_values), np.concatenate(per_action.q_values), atol=1e-9
    )
    np.testing.assert_allclose(
        np.concatenate(shared.v_values), np.concatenate(per_action.v_values), atol=1e-9
    )
    np.testing.assert_allclose(shared.q(state_action[0]), per_action.q(state[0]), atol=1e-9)


def test_shared_fqe_values_an_action_never_logged_through_its_features() -> None:
    # One-step episodes, psi(s, a) = [risk of a at s], reward -2 * risk of the logged action;
    # only action 0 is ever logged, yet the shared w = -2 values action 1 too.
    risk = np.array([[0.1, 0.9], [0.5, 0.2], [0.8, 0.4]])  # (episodes, actions)
    fq = fit_fqe(
        states=[r.reshape(1, 2, 1) for r in risk],
        actions=[np.array([0])] * 3,
        rewards=[np.array([-2.0 * r[0]]) for r in risk],
        dones=[np.array([True])] * 3,
        target_dists=[np.array([[0.25, 0.75]])] * 3,
        ridge=0.0,
        fit_intercept=False,
    )
    np.testing.assert_allclose(fq.weights, [-2.0], atol=1e-10)
    np.testing.assert_allclose(fq.q(risk[:, :, None]), -2.0 * risk, atol=1e-10)
    np.testing.assert_allclose(np.concatenate(fq.v_values), -2.0 * risk @ [0.25, 0.75], atol=1e-10)


def test_shared_fqe_rejects_state_action_rows_of_the_wrong_action_count() -> None:
    with pytest.raises(OPEInputError, match=r"episode 0: states \(2, 3, 1\) must be \(T, 2, d\)"):
        fit_fqe(
            states=[np.zeros((2, 3, 1))],
            actions=[np.array([0, 1])],
            rewards=[np.zeros(2)],
            dones=[np.zeros(2, dtype=bool)],
            target_dists=[np.full((2, 2), 0.5)],
        )


def test_fqe_feature_maps_by_name_and_their_input_checks(make_trajectory) -> None:
    from drive_il.errors import DriveILError
    from drive_il.ope.fqe_features import FQE_FEATURES, action_fqe_features, fqe_feature_map
    from drive_il.spaces import N_ACTIONS, OBS_DIM

    def traj(obs_dim: int, t: int = 4):
        return make_trajectory(np.random.default_rng(0).uniform(-1, 1, (t + 1, obs_dim)))

    assert fqe_feature_map(None) is FQE_FEATURES["state"]
    assert fqe_feature_map("action") is action_fqe_features
    with pytest.raises(DriveILError, match="unknown FQE features 'greedy'; choose from state"):
        fqe_feature_map("greedy")
    (x,) = action_fqe_features([traj(OBS_DIM)])
    # [psi (26), state part (11)], then u and u * those: time to go 1 at t = 0, 1/4 at t = 3
    assert x.shape == (4, N_ACTIONS, 2 * 37 + 1)
    np.testing.assert_allclose(x[:, 0, 37], [1.0, 0.75, 0.5, 0.25])
    np.testing.assert_allclose(x[3, :, 38:], 0.25 * x[3, :, :37])
    with pytest.raises(OPEInputError, match="episode 0: action FQE features need"):
        action_fqe_features([traj(OBS_DIM - 3)])


# --------------------------------------------------------------------------- bad input, located
@pytest.mark.parametrize(
    "rewards",
    [[[1.0, [2.0, 3.0]]], [np.array([1.0, 2.0]), [[1.0, 2.0], [3.0]]]],
    ids=["inner-ragged", "second-episode-ragged"],
)
def test_ragged_inner_lists_are_a_one_line_error(rewards) -> None:
    from drive_il.errors import DriveILError

    n = len(rewards)
    with pytest.raises(DriveILError, match=rf"rewards: episode {n - 1}: not an array") as info:
        estimate(rewards, [np.ones(2)] * n, [np.ones(2)] * n, estimator="is")
    assert isinstance(info.value, OPEInputError) and "\n" not in str(info.value)


def test_coverage_error_says_where_and_keeps_the_python_remedy_apart() -> None:
    from drive_il.ope import CoverageError

    with pytest.raises(CoverageError) as info:
        estimate_from_distributions(
            [np.ones(2)],
            [np.array([[1.0, 0.0], [0.5, 0.5]])],
            [np.array([[0.5, 0.5], [0.5, 0.5]])],
            [np.array([0, 1])],
            estimator="is",
        )
    err = info.value
    assert err.problem.startswith("coverage: episode 0, step 0: the target gives action 1")
    assert str(err) == f"{err.problem}; pass on_uncovered='report' to estimate anyway and " + (
        "report the uncovered target mass"
    )


def test_cross_fitted_fqe_names_the_episode_as_given_not_its_place_in_a_fold() -> None:
    """Episode 3 of 4 is the second episode of fold 0's training set; the error names 3."""
    from drive_il.ope import fqe_values

    rewards = [np.ones(2) for _ in range(4)]
    rewards[3] = np.array([1.0, np.nan])
    with pytest.raises(OPEInputError, match=r"rewards: episode 3, step 1: value is NaN"):
        fqe_values(
            [np.ones((2, 1))] * 4,
            [np.zeros(2, dtype=np.int64)] * 4,
            rewards,
            [np.zeros(2, dtype=bool)] * 4,
            [np.full((2, 2), 0.5)] * 4,
            n_iterations=2,
            ridge=1.0,
            folds=2,
        )


def test_doubly_robust_errors_name_the_logged_episode(make_trajectory) -> None:
    from drive_il.ope.offline import evaluate_offline
    from drive_il.spaces import N_ACTIONS

    trajs = [make_trajectory(np.zeros((3, 2)), seed=s) for s in range(4)]
    trajs[3] = make_trajectory(np.zeros((3, 2)), rews=np.array([1.0, np.nan]), seed=3)
    dists = [np.full((2, N_ACTIONS), 1.0 / N_ACTIONS)] * 4
    for est in ("dr", "wdr"):
        with pytest.raises(OPEInputError, match=r"rewards: episode 3, step 1: value is NaN"):
            evaluate_offline(trajs, dists, estimators=(est,), n_bootstrap=0)


def test_fqe_values_in_sample_is_fit_fqe() -> None:
    from drive_il.ope import fqe_values

    rng = np.random.default_rng(0)
    args = (
        [rng.normal(size=(3, 2)) for _ in range(3)],
        [rng.integers(0, 2, 3) for _ in range(3)],
        [rng.normal(size=3) for _ in range(3)],
        [np.zeros(3, dtype=bool)] * 3,
        [np.full((3, 2), 0.5)] * 3,
    )
    q, v = fqe_values(*args, n_iterations=3, ridge=0.1, folds=1)
    res = fit_fqe(*args, n_iterations=3, ridge=0.1)
    for a, b in zip(q + v, res.q_values + res.v_values):
        np.testing.assert_array_equal(a, b)
