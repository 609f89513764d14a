"""Per-step caches of the features: the same values as computing afresh, computed once a step."""

from __future__ import annotations

import numpy as np
import pytest
from highway_env.envs.common.observation import TimeToCollisionObservation

from drive_il import features
from drive_il.envs import make_env
from drive_il.experts import load_expert
from drive_il.features import (
    SharedTTCObservation,
    _leader_gap_speed,
    leader_gaps,
    observation_features,
    ttc_grid,
)


def _visited(preset: str, seed: int, steps: int):
    """Yield the unwrapped env in the states of a random-action episode."""
    env = make_env(preset)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        yield env.unwrapped
        _, _, term, trunc, _ = env.step(int(rng.integers(5)))
        if term or trunc:
            break


@pytest.mark.parametrize("preset,seed", [("tiny", 1), ("tiny", 2), ("fast", 3)])
def test_leader_gaps_are_the_lane_by_lane_search(preset, seed):
    for u in _visited(preset, seed, 12):
        expected = [_leader_gap_speed(u, u.vehicle, lane) for lane in range(len(leader_gaps(u)))]
        np.testing.assert_array_equal(leader_gaps(u), expected)


def test_leader_gaps_follow_vehicles_moved_in_place():
    env = make_env("tiny")
    env.reset(seed=4)
    u = env.unwrapped
    before = leader_gaps(u).copy()
    u.vehicle.position[0] += 7.0  # no step: the same sim time, another state
    lanes = range(len(before))
    np.testing.assert_array_equal(
        leader_gaps(u), [_leader_gap_speed(u, u.vehicle, i) for i in lanes]
    )
    assert not np.array_equal(leader_gaps(u), before)


def test_native_ttc_observation_shares_the_feature_grid():
    env = make_env("tiny")
    env.reset(seed=5)
    u = env.unwrapped
    assert type(u.observation_type) is SharedTTCObservation
    for _ in range(5):
        native = TimeToCollisionObservation(u, horizon=u.observation_type.horizon).observe()
        np.testing.assert_array_equal(u.observation_type.observe(), native)
        env.step(3)
    env.reset(seed=6)  # highway-env re-creates the observation type at reset
    assert type(env.unwrapped.observation_type) is SharedTTCObservation


def test_one_ttc_grid_and_one_leader_search_per_step(monkeypatch):
    calls = {"grid": 0, "gaps": 0}
    grid, gaps = features.compute_ttc_grid, features._straight_leader_gaps

    def count_grid(*a, **k):
        calls["grid"] += 1
        return grid(*a, **k)

    def count_gaps(*a, **k):
        calls["gaps"] += 1
        return gaps(*a, **k)

    monkeypatch.setattr(features, "compute_ttc_grid", count_grid)
    monkeypatch.setattr(features, "_straight_leader_gaps", count_gaps)
    env = make_env("tiny")
    env.reset(seed=7)
    u = env.unwrapped
    expert = load_expert("fast")
    for _ in range(3):
        calls.update(grid=0, gaps=0)
        prev = int(u.vehicle.target_lane_index[2])
        a = expert.act(None, env, np.random.default_rng(0))  # grid values and lookahead
        obs, *_ = env.step(a)  # native observation and observation_features
        features.reward_features(u, a, prev)  # as the rollout does after each step
        np.testing.assert_array_equal(obs, observation_features(u))
        # Once a state: the decision's state was computed for the previous observation.
        assert calls == {"grid": 1, "gaps": 1}
        np.testing.assert_array_equal(ttc_grid(u), grid(u, time_quantization=1.0, horizon=10.0))


def _grid_features_367b62a(env, grid, next_state):
    """grid_features as of 367b62a, verbatim: the oracle for the cached template."""
    from highway_env import utils

    from drive_il.features import GRID_DT, N_ACTIONS, N_FEATURES, _relative, lane_ttc, ttc_risk

    n_v, n_l, n_t = grid.shape
    h2, l2, t2 = np.unravel_index(next_state, grid.shape)
    l0 = np.arange(n_l)[None, :, None, None]
    speeds = env.vehicle.target_speeds
    speed_frac = np.clip(utils.lmap(speeds, env.config["reward_speed_range"], [0, 1]), 0, 1)
    ttc0 = lane_ttc(env, speeds)
    ttc_t = ttc0[:, :, None] - GRID_DT * np.arange(n_t)[None, None, :]
    risk = ttc_risk(np.where(ttc0[:, :, None] < 0, -1.0, ttc_t))
    phi = np.zeros((n_v, n_l, n_t, N_ACTIONS, N_FEATURES))
    phi[..., 0] = grid[h2, l2, t2]
    phi[..., 1] = 1.0
    phi[..., 2] = speed_frac[h2]
    for b in range(3):
        phi[..., 3 + b] = h2 == min(b, n_v - 1) if n_v >= 3 else 0.0
    phi[..., 6] = l2 / max(n_l - 1, 1)
    phi[..., 7] = l2 == 0
    phi[..., 9] = l2 == n_l - 1
    phi[..., 8] = (l2 != 0) & (l2 != n_l - 1)
    phi[..., 10] = l2 != l0
    risk_rel = np.zeros((n_v, n_l, n_t, 3))
    for lane in range(n_l):
        risk_rel[:, lane, :, :] = _relative(risk.transpose(0, 2, 1), lane)
    phi[..., 11:14] = risk_rel[h2, l2, t2]
    return phi


@pytest.mark.parametrize("preset,seed", [("tiny", 8), ("fast", 9)])
def test_grid_features_template_gives_the_same_features(preset, seed):
    from drive_il.features import grid_features
    from drive_il.planners.ttc_vi import grid_transitions

    for u in _visited(preset, seed, 8):
        grid = ttc_grid(u)
        nxt = grid_transitions(grid.shape)
        new = grid_features(u, grid, nxt)
        np.testing.assert_array_equal(new, _grid_features_367b62a(u, grid, nxt))
        new[..., 0] = -1.0  # the caller's copy; the template is untouched
        np.testing.assert_array_equal(grid_features(u, grid, nxt)[..., 1], 1.0)
