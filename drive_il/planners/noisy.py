"""A planner with noise: ``(1 - epsilon) pi_T(a | s) + epsilon / N_ACTIONS`` around its Q.

The behaviour policies of the logs and the rungs of the ladders (``expert:NAME+eps=E``,
``expert:NAME@T+eps=E``, :mod:`drive_il.ladder`). Light: numpy and the planner's Q are used only
when a distribution is computed.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from drive_il.errors import DriveILError
from drive_il.experts import check_temperature
from drive_il.planners.config import q_to_probs
from drive_il.spaces import N_ACTIONS
from drive_il.types import ProbsPolicy

if TYPE_CHECKING:
    import numpy as np

    from drive_il.planners.ttc_vi import TTCPlanner


def check_epsilon(epsilon: float) -> float:
    """A uniform share: finite, in [0, 1]."""
    if isinstance(epsilon, bool) or not isinstance(epsilon, (int, float)):
        raise DriveILError(f"epsilon must be a number, got {epsilon!r}")
    if not (math.isfinite(epsilon) and 0.0 <= epsilon <= 1.0):
        raise DriveILError(f"epsilon must lie in [0, 1], got {epsilon}")
    return float(epsilon)


class EpsilonGreedyPolicy(ProbsPolicy):
    """``(1 - epsilon) pi_T(a|s) + epsilon / N_ACTIONS`` around a planner's Q, where ``pi_T`` is
    the greedy one-hot (``temperature`` 0: epsilon-greedy) or ``softmax(Q / T)`` (a softmax
    expert with a uniform floor: every action keeps probability >= epsilon / N_ACTIONS)."""

    def __init__(
        self, base: TTCPlanner, epsilon: float, name: str | None = None, *, temperature: float = 0
    ) -> None:
        self.base = base
        self.epsilon = check_epsilon(epsilon)
        self.temperature = check_temperature(temperature)
        at = f"@{self.temperature:g}" if self.temperature > 0 else ""
        self.name = name or f"{base.name}{at}+eps={self.epsilon:g}"

    def probs_from_q(self, q: np.ndarray) -> np.ndarray:
        return (1.0 - self.epsilon) * q_to_probs(q, self.temperature) + self.epsilon / N_ACTIONS

    def action_probs(self, obs: np.ndarray, env: Any) -> np.ndarray:
        return self.probs_from_q(self.base.q_values(env))
