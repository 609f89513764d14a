import numpy as np
import pytest

from drive_il.envs import get_preset, make_env, obs_shape
from drive_il.errors import DriveILError
from drive_il.features import (
    FEATURE_INDEX,
    N_ACTIONS,
    N_FEATURES,
    N_GRID_TIMES,
    OBS_DIM,
    OBS_GRID_START,
    OBS_LANE_FIELDS,
    OBS_STATE_DIM,
    REWARD_FEATURES,
    action_features,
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


def test_action_features_read_the_lane_and_speed_each_action_leads_into():
    obs = np.zeros((1, OBS_DIM))
    obs[0, 2] = 1.0  # speed index 1 of 3
    obs[0, 8:11] = [0.3, 0.6, 0.9]  # TTC risk of the current, left and right lane
    for col in range(3):  # lane blocks: current, left, right
        start = OBS_STATE_DIM + OBS_LANE_FIELDS * col
        obs[0, start : start + OBS_LANE_FIELDS] = [1.0] + [10 * col + k for k in range(1, 7)]
    grid = np.arange(3 * 3 * N_GRID_TIMES, dtype=float).reshape(3, 3, N_GRID_TIMES) / 100
    obs[0, OBS_GRID_START : OBS_GRID_START + grid.size] = grid.reshape(-1)
    psi = action_features(obs)[0]
    assert psi.shape == (N_ACTIONS, 26)
    # action -> (lane column, speed index): LEFT, IDLE, RIGHT, FASTER, SLOWER
    for a, (col, speed) in enumerate([(1, 1), (0, 1), (2, 1), (0, 2), (0, 0)]):
        np.testing.assert_allclose(psi[a, 0:2], [1.0, [0.3, 0.6, 0.9][col]])
        np.testing.assert_allclose(psi[a, 2:8], [10 * col + k for k in range(1, 7)])
        np.testing.assert_allclose(psi[a, 8:18], grid[speed, col])
        assert psi[a, 18] == grid[speed, col].max() and psi[a, 19] == grid[speed, col, :3].max()
        assert psi[a, 20] == speed / 2
        np.testing.assert_array_equal(psi[a, 21:], np.eye(N_ACTIONS)[a])
    obs[0, OBS_STATE_DIM + OBS_LANE_FIELDS] = 0.0  # no left lane: no risk is read from it
    assert action_features(obs)[0, 0, :2].tolist() == [0.0, 0.0]


def test_action_features_on_a_live_observation_and_a_wrong_shape(env):
    obs = observation_features(env.unwrapped)[None]
    psi = action_features(obs)
    assert psi.shape == (1, N_ACTIONS, 26) and np.isfinite(psi).all()
    assert psi[0, 1, 0] == 1.0  # the current lane exists
    with pytest.raises(ValueError, match="expected"):
        action_features(np.zeros((2, OBS_DIM - 1)))
