import numpy as np
import pytest

from drive_il.envs import DriveILError, get_preset, make_env, obs_shape
from drive_il.features import (
    FEATURE_INDEX,
    N_FEATURES,
    OBS_DIM,
    REWARD_FEATURES,
    grid_features,
    observation_features,
    reward_features,
    ttc_grid,
    ttc_risk,
)
from drive_il.planners.ttc_vi import grid_transitions


@pytest.fixture(scope="module")
def env():
    e = make_env("tiny")
    e.reset(seed=3)
    yield e
    e.close()


def test_ttc_risk_map():
    np.testing.assert_allclose(ttc_risk([np.inf, 6.0, 3.0, 0.0, -1.0]), [0, 0, 0.5, 1, 1])


def test_reward_features_ranges_and_lane_onehot(env):
    u = env.unwrapped
    lane = u.vehicle.target_lane_index[2]
    phi = reward_features(u, action=1, prev_target_lane=lane)
    assert phi.shape == (N_FEATURES,)
    assert ((phi >= 0) & (phi <= 1)).all()
    assert phi[FEATURE_INDEX["collision"]] == 0 and phi[FEATURE_INDEX["on_road"]] == 1
    onehot = phi[[FEATURE_INDEX[n] for n in ("lane_leftmost", "lane_middle", "lane_rightmost")]]
    assert onehot.sum() == 1
    speed_bins = phi[[FEATURE_INDEX[n] for n in ("speed_low", "speed_mid", "speed_high")]]
    assert speed_bins.sum() == 1
    assert phi[FEATURE_INDEX["right_lane"]] == pytest.approx(lane / 2)


def test_lane_change_feature_only_when_lane_moves(env):
    u = env.unwrapped
    lane = u.vehicle.target_lane_index[2]
    assert reward_features(u, 0, prev_target_lane=lane)[FEATURE_INDEX["lane_change"]] == 0
    other = (lane + 1) % 3
    assert reward_features(u, 0, prev_target_lane=other)[FEATURE_INDEX["lane_change"]] == 1
    # IDLE never counts as a lane change.
    assert reward_features(u, 1, prev_target_lane=other)[FEATURE_INDEX["lane_change"]] == 0


def test_features_match_highway_env_reward_terms():
    e = make_env("tiny")
    e.reset(seed=5)
    u = e.unwrapped
    for a in (3, 2, 1, 0, 4):
        lane = u.vehicle.target_lane_index[2]
        _, _, _, _, info = e.step(a)
        phi = reward_features(u, a, lane)
        assert phi[FEATURE_INDEX["right_lane"]] == pytest.approx(
            info["rewards"]["right_lane_reward"]
        )
        assert phi[FEATURE_INDEX["speed"]] == pytest.approx(info["rewards"]["high_speed_reward"])
        assert phi[FEATURE_INDEX["collision"]] == info["rewards"]["collision_reward"]
    e.close()


def test_observation_features_shape_and_range(env):
    x = observation_features(env.unwrapped)
    assert x.shape == (OBS_DIM,) and x.dtype == np.float32
    assert np.isfinite(x).all() and (np.abs(x) <= 1).all()
    assert obs_shape("tiny", "features") == (OBS_DIM,)


def test_grid_features_consistent_with_grid(env):
    u = env.unwrapped
    grid = ttc_grid(u)
    nxt = grid_transitions(grid.shape)
    phi = grid_features(u, grid, nxt)
    assert phi.shape == grid.shape + (5, N_FEATURES)
    assert np.isfinite(phi).all() and (phi >= 0).all() and (phi <= 1).all()
    h, lane, t = np.unravel_index(nxt, grid.shape)
    np.testing.assert_array_equal(phi[..., 0], grid[h, lane, t])
    # LANE_LEFT from lane 1 lands in lane 0 and is a lane change; IDLE is not.
    assert phi[0, 1, 0, 0, FEATURE_INDEX["lane_leftmost"]] == 1
    assert phi[0, 1, 0, 0, FEATURE_INDEX["lane_change"]] == 1
    assert phi[0, 1, 0, 1, FEATURE_INDEX["lane_change"]] == 0


def test_feature_names_unique():
    assert len(set(REWARD_FEATURES)) == N_FEATURES


@pytest.mark.parametrize("obs_type,shape", [("kinematics", (5, 5)), ("ttc", (3, 3, 10))])
def test_native_observation_types(obs_type, shape):
    assert obs_shape("tiny", obs_type) == shape


def test_bad_preset_and_obs_type():
    with pytest.raises(DriveILError, match="unknown preset"):
        get_preset("huge")
    with pytest.raises(DriveILError, match="unknown observation type"):
        make_env("tiny", obs_type="pixels")
