"""MWAL's game arithmetic and D-REX's noise wrapper, on hand-computed arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drive_il.algos.reward import drex, mwal
from drive_il.errors import DriveILError
from drive_il.spaces import FEATURE_INDEX


def test_game_features_orient_and_scale():
    cfg = mwal.MWALConfig(signs=(("speed", 1.0), ("collision", -1.0)), gamma=1.0)
    cols, signs, top = cfg.columns(10)
    np.testing.assert_array_equal(top, [10.0, 1.0])
    g = mwal.game_features(np.array([5.0, 0.25]), signs, top)
    np.testing.assert_allclose(g, [0.5, 0.75])
    w = mwal.planner_weights(np.array([0.5, 0.5]), cols, signs, top)
    assert w[FEATURE_INDEX["speed"]] == pytest.approx(0.05)
    assert w[FEATURE_INDEX["collision"]] == pytest.approx(-0.5)
    assert w.sum() == pytest.approx(-0.45)


def test_multiplicative_update_shrinks_what_the_policy_does_well():
    beta = mwal.mw_beta(2, 8)
    assert beta == pytest.approx(1 / (1 + math.sqrt(2 * math.log(2) / 8)))
    w = mwal.mw_update(np.ones(2), np.array([1.0, 0.0]), np.array([0.0, 0.0]), beta)
    np.testing.assert_allclose(w, [beta, beta**0.5])
    assert w[0] < w[1]


@pytest.mark.parametrize(
    "signs, msg",
    [
        ((("speed", 1.0),), "collision"),
        ((("speed", 1.0), ("collision", 1.0)), "collision"),
        ((("speed", 2.0), ("collision", -1.0)), "sign"),
        ((("sped", 1.0), ("collision", -1.0)), "unknown"),
    ],
)
def test_mwal_bad_signs(signs, msg):
    with pytest.raises(DriveILError, match=msg):
        mwal.MWALConfig(signs=signs).validate()


def test_noisy_policy_mixes_in_the_uniform_share():
    class Fixed:
        name = "fixed"

        def action_probs(self, obs, env):
            return np.array([0.0, 1.0, 0.0, 0.0, 0.0])

    p = drex.NoisyPolicy(Fixed(), 0.5, "noisy").action_probs(None, None)
    np.testing.assert_allclose(p, [0.1, 0.6, 0.1, 0.1, 0.1])


@pytest.mark.parametrize(
    "kw, msg",
    [
        ({"noise_levels": (0.5, 0.5)}, "repeat"),
        ({"noise_levels": (1.2,)}, r"\[0, 1\]"),
        ({"rollouts": 0}, "rollouts"),
        ({"seed_base": 1_000_000}, "rollout band"),
    ],
)
def test_drex_bad_config(kw, msg):
    with pytest.raises(DriveILError, match=msg):
        drex.DREXConfig(**kw).validate()
