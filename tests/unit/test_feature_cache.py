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
