"""Planners parameterized by a reward over the hand-crafted features."""

from drive_il.planners.ttc_vi import (
    LinearReward,
    PlannerConfig,
    RewardFn,
    TTCPlanner,
    q_to_probs,
    value_iteration,
)

__all__ = [
    "LinearReward",
    "PlannerConfig",
    "RewardFn",
    "TTCPlanner",
    "q_to_probs",
    "value_iteration",
]
