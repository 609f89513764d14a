"""Re-simulating logged episodes for target probabilities (drive_il.ope.targets) on a stand-in
environment: the replay's checks, and errors that name the logged episode and the step."""

from __future__ import annotations

import numpy as np
import pytest

from drive_il.data.rollout import ReplayError
from drive_il.errors import DriveILError
from drive_il.ope.targets import plan_policies, resimulate
from drive_il.spaces import N_ACTIONS
from drive_il.types import ProbsPolicy

SEED = 11
INDEX = 3
WHERE = rf"re-simulating logged episode {INDEX} \(seed {SEED}\)"


class _Vehicle:
    """The ego's control state: what a meta-action changes."""

    def __init__(self) -> None:
        self.target_lane_index = ("a", "b", 1)
        self.speed_index = 1
        self.target_speed = 25.0

    def act(self, action: str) -> None:
        lane = self.target_lane_index[2] + {"LANE_LEFT": -1, "LANE_RIGHT": 1}.get(action, 0)
        self.target_lane_index = ("a", "b", min(max(lane, 0), 1))  # two lanes
        self.speed_index += {"FASTER": 1, "SLOWER": -1}.get(action, 0)


class _Env:
    """Deterministic: observation [t, seed], reward 1 a step, the episode ends after
    ``length`` steps."""

    def __init__(self, length: int) -> None:
        self.length = length
        self.vehicle = _Vehicle()

    @property
    def unwrapped(self) -> _Env:
        return self

    def _obs(self) -> np.ndarray:
        return np.array([self.t, self.seed], dtype=np.float64)

    def reset(self, seed: int) -> tuple[np.ndarray, dict]:
        self.t, self.seed = 0, seed
        return self._obs(), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        return self._obs(), 1.0, self.t >= self.length, False, {}


class _EnvPolicy(ProbsPolicy):
    """Needs the simulator (no ``obs_type``): one-hot on ``t mod N_ACTIONS``."""

    name = "env-policy"

    def action_probs(self, obs: np.ndarray, env: object) -> np.ndarray:
        return np.eye(N_ACTIONS)[int(obs[0]) % N_ACTIONS]


def _logged(make_trajectory, steps: int = 5, **fields):
    obs = np.stack([np.arange(steps + 1), np.full(steps + 1, SEED)], axis=1)
    fields = {"terminated": True, "truncated": False, "seed": SEED, **fields}
    return make_trajectory(obs, **fields)


def _resimulate(tr, env_length: int = 5):
    plan, obs_only = plan_policies([_EnvPolicy()])
    assert obs_only == [] and not plan.empty
    return resimulate(tr, _Env(env_length), plan, 1, index=INDEX)


def test_resimulation_queries_the_policy_at_every_logged_state(make_trajectory) -> None:
    out = _resimulate(_logged(make_trajectory))
    np.testing.assert_array_equal(out[0].argmax(axis=1), np.arange(5) % N_ACTIONS)
    # action classes: in the right lane (of two) LANE_RIGHT is IDLE; the rest differ
    np.testing.assert_array_equal(out[-1], np.tile([0, 1, 1, 3, 4], (5, 1)))


def test_divergence_names_the_logged_episode_and_step(make_trajectory) -> None:
    tr = _logged(make_trajectory)
    tr.obs[2, 1] += 0.5
    with pytest.raises(ReplayError, match=rf"{WHERE}: diverged at step 2 .*difference\| 0\.5"):
        _resimulate(tr)
    tr = _logged(make_trajectory)
    tr.obs[-1, 0] += 1.0  # the final observation is checked too
    with pytest.raises(ReplayError, match=rf"{WHERE}: diverged at step 5"):
        _resimulate(tr)


def test_reward_mismatch_names_the_logged_episode_and_step(make_trajectory) -> None:
    tr = _logged(make_trajectory, rews=np.array([1.0, 0.5, 1.0, 1.0, 1.0]))
    with pytest.raises(ReplayError, match=rf"{WHERE}: reward 1 at step 1, stored 0\.5"):
        _resimulate(tr)


def test_an_episode_that_ends_elsewhere_names_the_logged_episode(make_trajectory) -> None:
    with pytest.raises(ReplayError, match=rf"{WHERE}: the episode ended after 3 of 5 steps"):
        _resimulate(_logged(make_trajectory), env_length=3)
    with pytest.raises(ReplayError, match=rf"{WHERE}: the episode does not end after 5 steps"):
        _resimulate(_logged(make_trajectory), env_length=7)
    with pytest.raises(ReplayError, match=rf"{WHERE}: the episode ends after 5 steps"):
        _resimulate(_logged(make_trajectory, terminated=False, truncated=False))


def test_replay_errors_are_one_line_user_errors(make_trajectory) -> None:
    tr = _logged(make_trajectory)
    tr.obs[1, 0] = 9.0
    with pytest.raises(DriveILError) as info:
        _resimulate(tr)
    assert "\n" not in str(info.value)
