"""What the Q-learners share (light: no torch): the Q-network settings, the method switch of
the one training loop, and the summary figures."""

from __future__ import annotations

import dataclasses
from typing import Any

from drive_il.algos.base import at_least, check_finite_fields, in_range, require


@dataclasses.dataclass(frozen=True)
class Method:
    """What distinguishes the Q-learners inside the one training loop
    (:func:`drive_il.algos.offline.qnet.fit_q`)."""

    name: str
    """``fqi``, ``cql`` or ``bcq``."""
    alpha: float = 0.0
    """CQL's penalty weight (0: none)."""
    tau: float | None = None
    """BCQ's threshold (None: no behaviour model)."""


@dataclasses.dataclass(frozen=True)
class QConfig:
    """The discrete Q-network and its training by minibatch temporal-difference steps."""

    hidden_sizes: tuple[int, ...] = (256, 256)
    """Widths of the Q-network's hidden layers (ReLU); inputs standardized with the log's mean
    and standard deviation."""
    lr: float = 3e-4
    """Adam learning rate."""
    weight_decay: float = 0.0
    """Adam weight decay (L2 penalty)."""
    batch_size: int = 128
    """Transitions per gradient step, drawn uniformly with replacement from the log."""
    steps: int = 5_000
    """Gradient steps."""
    gamma: float = 0.9
    """Discount factor of the Q-values (the planner expert plans with 0.9 too)."""
    target_update: int = 100
    """Gradient steps between copies of the online network into the target network."""
    checkpoint_every: int = 500
    """K: a checkpoint (weights and training figures) every K gradient steps; the last step
    is always one. The model keeps them all; the policy acts with the last."""
    huber: bool = True
    """Huber (smooth L1) temporal-difference loss, as DQN; False: squared error."""

    @classmethod
    def fast(cls) -> QConfig:
        """Tiny setting for tests."""
        return cls(hidden_sizes=(32, 32), batch_size=32, steps=60, target_update=20,
                   checkpoint_every=20)  # fmt: skip

    def validate(self) -> None:
        check_finite_fields(self)
        require(
            bool(self.hidden_sizes) and all(int(h) >= 1 for h in self.hidden_sizes),
            f"hidden_sizes must be positive widths, got {self.hidden_sizes}",
        )
        require(self.lr > 0, f"lr must be > 0, got {self.lr}")
        at_least(self, 0, "weight_decay")
        at_least(self, 1, "batch_size", "steps", "target_update", "checkpoint_every")
        in_range("gamma", self.gamma, 0.0, 1.0, hi_open=True)


RECORDS_COLUMNS = ("step", "td_loss", "penalty", "bc_loss", "q_data", "q_start", "q_unseen_gap")
"""The checkpoint figures a bench report shows (one row per checkpoint)."""


def q_stats(records: list[dict[str, Any]], checkpoints: int) -> dict[str, Any]:
    """The summary figures of a fitted Q-learner: its last checkpoint's."""
    last = records[-1] if records else {}
    return {
        "gradient_steps": int(last.get("step", 0)),
        "checkpoints": int(checkpoints),
        "final_td_loss": last.get("td_loss"),
        "final_q_start": last.get("q_start"),
        "final_q_unseen_gap": last.get("q_unseen_gap"),
    }
