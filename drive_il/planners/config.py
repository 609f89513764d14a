"""The planner's configuration and reward, and the Q -> action-probabilities rule: no simulator
import, and numpy only when an array is computed, so configs and experts load fast (the command
line reads expert files before anything heavy loads; the planner itself is
:mod:`drive_il.planners.ttc_vi`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

from drive_il.errors import DriveILError
from drive_il.spaces import IDLE, REWARD_FEATURES

if TYPE_CHECKING:
    import numpy as np


@dataclasses.dataclass(frozen=True)
class LinearReward:
    """``r(phi) = w . phi`` with ``w`` given by feature name (missing names weigh 0)."""

    weights: tuple[float, ...]

    @classmethod
    def from_dict(cls, weights: dict[str, float]) -> LinearReward:
        unknown = set(weights) - set(REWARD_FEATURES)
        if unknown:
            raise DriveILError(
                f"unknown reward feature(s) {sorted(unknown)}; known: {', '.join(REWARD_FEATURES)}"
            )
        bad = [k for k, v in weights.items() if not math.isfinite(float(v))]
        if bad:
            raise DriveILError(f"reward weight(s) {sorted(bad)} must be finite")
        return cls(tuple(float(weights.get(n, 0.0)) for n in REWARD_FEATURES))

    @property
    def w(self) -> np.ndarray:
        import numpy as np

        return np.asarray(self.weights)

    def __call__(self, phi: np.ndarray) -> np.ndarray:
        return phi @ self.w


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    gamma: float = 0.9
    """Discount of the value iteration and the lookahead."""
    lookahead_steps: int = 3
    """Policy steps simulated per candidate action (0: value iteration alone)."""
    lookahead_radius: float = 80.0
    """[m] only vehicles within this longitudinal distance of the ego are simulated."""
    temperature: float = 0.0
    """0: greedy one-hot; > 0: softmax(Q / temperature) action probabilities."""
    soft_vi: float = 0.0
    """0: hard value iteration; > 0: soft (Boltzmann) value iteration with this temperature."""

    def validate(self) -> None:
        """One-line errors for values the planner cannot use."""
        if not 0.0 < self.gamma < 1.0:
            raise DriveILError(f"gamma must lie in (0, 1), got {self.gamma}")
        steps = self.lookahead_steps
        if isinstance(steps, bool) or not isinstance(steps, int) or not 0 <= steps <= 20:
            raise DriveILError(f"lookahead_steps must be an integer in 0 .. 20, got {steps!r}")
        if not (math.isfinite(self.lookahead_radius) and self.lookahead_radius > 0):
            raise DriveILError(f"lookahead_radius must be > 0 (m), got {self.lookahead_radius}")
        for name in ("temperature", "soft_vi"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise DriveILError(f"{name} must be finite and >= 0, got {v}")

    @classmethod
    def learned_reward(cls) -> PlannerConfig:
        """The planner a learned reward drives: the expert's search within 50 m of the ego."""
        return cls(lookahead_steps=3, lookahead_radius=50.0)

    @classmethod
    def tiny(cls) -> PlannerConfig:
        """The tests' planner: one lookahead step within 50 m."""
        return cls(lookahead_steps=1, lookahead_radius=50.0)


def planner_field() -> Any:
    """A learner config's ``planner`` field: :meth:`PlannerConfig.learned_reward` by default,
    its options on the command line as ``--planner-*``."""
    return dataclasses.field(
        default_factory=PlannerConfig.learned_reward, metadata={"flag_prefix": "planner-"}
    )


def q_to_probs(q: np.ndarray, temperature: float) -> np.ndarray:
    """One-hot argmax if ``temperature <= 0``, else ``softmax(q / temperature)``, over the last
    axis (one vector of action values, or a batch of them as rows).

    Ties in the argmax go to IDLE when it is among the maximizers (equivalent actions, e.g.
    LANE_LEFT in the leftmost lane, have exactly IDLE's value), else to the first maximizer, so the
    greedy expert labels a no-op consistently as IDLE.
    """
    import numpy as np

    q = np.asarray(q)
    if temperature <= 0:
        best = q >= q.max(axis=-1, keepdims=True)
        pick = np.where(best[..., IDLE], IDLE, best.argmax(axis=-1))
        p = np.zeros(q.shape, dtype=float)
        np.put_along_axis(p, np.expand_dims(pick, -1), 1.0, axis=-1)
        return p
    z = (q - q.max(axis=-1, keepdims=True)) / temperature
    e = np.exp(z)
    return e / e.sum(axis=-1, keepdims=True)
