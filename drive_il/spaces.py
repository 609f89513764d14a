"""The vocabulary every module shares: actions, reward features and the policy observation's
layout. Plain constants and one predicate on them (no simulator import), so the command line
and the configs load fast.

Actions are highway-env's ``DiscreteMetaAction`` indices; reward features are documented in
:mod:`drive_il.features`, which computes them.
"""

from __future__ import annotations

from typing import Any

REWARD_FEATURES: tuple[str, ...] = (
    "collision",
    "on_road",
    "speed",
    "speed_low",
    "speed_mid",
    "speed_high",
    "right_lane",
    "lane_leftmost",
    "lane_middle",
    "lane_rightmost",
    "lane_change",
    "ttc_risk",
    "ttc_risk_left",
    "ttc_risk_right",
)
N_FEATURES = len(REWARD_FEATURES)
FEATURE_INDEX = {name: i for i, name in enumerate(REWARD_FEATURES)}


def collided(phi: Any) -> bool:
    """Whether a step's features ``phi`` (``REWARD_FEATURES`` order) record a crash: its
    ``collision`` term is 1 (above one half)."""
    return bool(phi[FEATURE_INDEX["collision"]] > 0.5)


ACTIONS: tuple[str, ...] = ("LANE_LEFT", "IDLE", "LANE_RIGHT", "FASTER", "SLOWER")
N_ACTIONS = len(ACTIONS)
LANE_CHANGE_ACTIONS = (0, 2)
IDLE = 1
"""Index of IDLE: ties between equivalent actions go to it."""

TTC_HORIZON = 6.0
"""[s] TTC at or above which the risk feature is 0."""
GRID_DT = 1.0
"""[s] time quantization of the TTC grid."""
GRID_HORIZON = 10.0
"""[s] horizon of the TTC grid."""
GAP_SCALE = 100.0
"""[m] gaps are divided by this and clipped to [0, 1]."""
SPEED_SCALE = 10.0
"""[m/s] relative speeds are divided by this and clipped to [-1, 1]."""

N_GRID_TIMES = int(GRID_HORIZON / GRID_DT)
N_SPEEDS = 3
OBS_STATE_PHI: tuple[int, ...] = (*range(2, 10), 11, 12, 13)
"""Indices into phi of the state part at the head of :func:`observation_features`."""
OBS_STATE_DIM = len(OBS_STATE_PHI)
"""The state part of phi at the head of :func:`observation_features`."""
OBS_LANE_FIELDS = 7
"""Fields per lane (current, left, right) after the state part."""
OBS_GRID_START = OBS_STATE_DIM + 3 * OBS_LANE_FIELDS
OBS_DIM = OBS_GRID_START + N_SPEEDS * 3 * N_GRID_TIMES + 3
"""Length of :func:`observation_features`."""
LANE_OFFSET = (-1, 0, 1, 0, 0)
"""Per action, the target lane relative to the current one (left is -1)."""
SPEED_OFFSET = (0, 0, 0, 1, -1)
"""Per action, the change of the target speed index."""
