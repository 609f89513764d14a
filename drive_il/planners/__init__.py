"""Planners parameterized by a reward over the hand-crafted features.

The configuration and reward (:mod:`drive_il.planners.config`) load without the simulator;
the planner itself (:mod:`drive_il.planners.ttc_vi`, which imports highway-env) loads on first use.
"""

from typing import Any

from drive_il.planners.config import LinearReward, PlannerConfig, q_to_probs

_LAZY = {"RewardFn", "TTCPlanner", "value_iteration"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from drive_il.planners import ttc_vi

        return getattr(ttc_vi, name)
    raise AttributeError(f"module 'drive_il.planners' has no attribute {name!r}")


__all__ = [
    "LinearReward",
    "PlannerConfig",
    "RewardFn",
    "TTCPlanner",
    "q_to_probs",
    "value_iteration",
]
