"""The nearest-neighbour model-based estimate: exact on deterministic logs, by hand on a small
branching log, and on a tabular MDP close to the exact value where the log covers the target."""

from __future__ import annotations

import numpy as np
import pytest

from drive_il.ope import tabular as tb
from drive_il.ope.estimators import OPEInputError
from drive_il.ope.model_based import knn_model_value
from drive_il.spaces import N_ACTIONS


def _onehot(a: list[int]) -> np.ndarray:
    return np.eye(N_ACTIONS)[a]


def test_a_target_that_repeats_a_logged_episode_gets_its_return():
    obs = [np.array([[0.0], [1.0], [2.0]]), np.array([[0.0], [5.0], [9.0]])]
    acts = [np.array([1, 1, 1]), np.array([3, 3, 3])]
    rews = [np.array([1.0, 1.0, 1.0]), np.array([0.0, 0.0, 2.0])]
    v = knn_model_value(obs, acts, rews, [_onehot([1, 1, 1])] * 2, k=1)
    assert v == pytest.approx(3.0)  # both start at obs 0: IDLE's only data is episode 0
    v = knn_model_value(obs, acts, rews, [_onehot([3, 3, 3])] * 2, k=1)
    assert v == pytest.approx(2.0)


def test_by_hand_with_two_neighbours_and_a_mixed_target():
    # two episodes from the same start, actions 1 and 3; the target takes each with 1/2
    obs = [np.array([[0.0], [1.0]]), np.array([[0.0], [1.0]])]
    acts = [np.array([1, 1]), np.array([3, 3])]
    rews = [np.array([1.0, 1.0]), np.array([2.0, 2.0])]
    half = np.zeros((2, N_ACTIONS))
    half[:, [1, 3]] = 0.5
    v = knn_model_value(obs, acts, rews, [half, half], k=1)
    # t = 1: Q(., 1) = 1, Q(., 3) = 2 -> V = 1.5; t = 0: Q(., 1) = 1 + 1.5, Q(., 3) = 2 + 1.5
    assert v == pytest.approx(0.5 * 2.5 + 0.5 * 3.5)


def test_equivalent_actions_share_their_data():
    obs = [np.array([[0.0]])]
    acts, rews = [np.array([0])], [np.array([4.0])]
    classes = [np.array([[1, 1, 2, 3, 4]])]  # LANE_LEFT is IDLE here
    v = knn_model_value(obs, acts, rews, [_onehot([1])], classes=classes, k=1)
    assert v == pytest.approx(4.0)
    assert np.isnan(knn_model_value(obs, acts, rews, [_onehot([1])], k=1))  # no IDLE data


def test_close_to_the_exact_value_on_a_covered_tabular_target():
    mdp = tb.random_mdp(seed=3, n_states=4, n_actions=3, horizon=8, max_terminate=0.1)
    behavior = tb.random_policy(seed=1, n_states=4, n_actions=3, min_prob=0.2)
    target = tb.random_policy(seed=2, n_states=4, n_actions=3, min_prob=0.2)
    b = tb.sample_episodes(mdp, behavior, target, 1000, seed=0)
    obs = [np.eye(4)[s[:-1]] for s in b.states]  # one-hot state: neighbours = the same state
    pad = [np.pad(d, ((0, 0), (0, N_ACTIONS - 3))) for d in b.target_dists]
    v = knn_model_value(obs, b.actions, b.rewards, pad, k=15)  # k below every (t, s, a) count
    assert v == pytest.approx(tb.exact_value(mdp, target), rel=0.05)


@pytest.mark.parametrize("k", [0, -1, 1.5, True])
def test_bad_k(k):
    with pytest.raises(OPEInputError, match="k must be"):
        knn_model_value([np.zeros((1, 1))], [np.array([1])], [np.ones(1)], [_onehot([1])], k=k)


def _crash_log() -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    # two episodes from obs 0 under FASTER: one drives on (rewards 1, 1), one crashes (reward 0)
    obs = [np.array([[0.0], [1.0]]), np.array([[0.0]])]
    return obs, [np.array([3, 3]), np.array([3])], [np.array([1.0, 1.0]), np.array([0.0])]


def test_the_termination_model_by_hand():
    obs, acts, rews = _crash_log()
    dists = [_onehot([3, 3]), _onehot([3])]
    plain = knn_model_value(obs, acts, rews, dists, k=2)
    assert plain == pytest.approx((2.0 + 0.0) / 2)
    for h in (0.0, 0.25, 1.0):
        hazard = [np.full((2, N_ACTIONS), h), np.full((1, N_ACTIONS), h)]
        v = knn_model_value(obs, acts, rews, dists, k=2, hazard=hazard, crashed=[False, True])
        # the crash leaves the neighbours; at both steps Q = h * r_crash + (1 - h) * (r + V)
        assert v == pytest.approx((1.0 - h) * (1.0 + (1.0 - h) * 1.0))
    # the log's own crash frequency per time step (1 of 2 at t = 0, none at t = 1) is the
    # plain model again
    empirical = [np.array([[0.5] * N_ACTIONS, [0.0] * N_ACTIONS]), np.full((1, N_ACTIONS), 0.5)]
    v = knn_model_value(obs, acts, rews, dists, k=2, hazard=empirical, crashed=[False, True])
    assert v == pytest.approx(plain)


@pytest.mark.parametrize(
    ("hazard", "crashed", "match"),
    [
        (None, [True, False], "only used with a hazard"),
        ([np.zeros((2, N_ACTIONS))], [False, True], "one crashed flag per episode"),
        ([np.zeros((2, N_ACTIONS)), np.zeros((1, N_ACTIONS))], None, "one crashed flag"),
        ([np.full((2, N_ACTIONS), 1.5), np.zeros((1, N_ACTIONS))], [False, True], r"in \[0, 1\]"),
        ([np.zeros((2, 3)), np.zeros((1, 3))], [False, True], r"\(T, N_ACTIONS\)"),
        ([np.zeros((2, N_ACTIONS)), np.zeros((1, N_ACTIONS))], [False, False], "one logged crash"),
    ],
)
def test_bad_termination_model(hazard, crashed, match):
    obs, acts, rews = _crash_log()
    with pytest.raises(OPEInputError, match=match):
        dists = [_onehot([3, 3]), _onehot([3])]
        knn_model_value(obs, acts, rews, dists, hazard=hazard, crashed=crashed)
