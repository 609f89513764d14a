"""Behavioural cloning's config (:class:`BCConfig`), apart from the learner
(:mod:`drive_il.algos.cloning.bc`) and its network (:mod:`drive_il.algos.cloning.mlp`), which
both use it: plain fields and their checks, no torch."""

from __future__ import annotations

import dataclasses
from typing import Literal

from drive_il.algos.base import check_finite_fields
from drive_il.errors import DriveILError


@dataclasses.dataclass(frozen=True)
class BCConfig:
    """Behavioral cloning hyperparameters."""

    hidden_sizes: tuple[int, ...] = (256, 256)
    """Widths of the hidden layers (ReLU)."""
    lr: float = 1e-3
    """Adam learning rate."""
    weight_decay: float = 1e-5
    """Adam weight decay (L2 penalty)."""
    batch_size: int = 64
    """Minibatch size."""
    max_epochs: int = 200
    """Upper bound on passes over the training split."""
    val_fraction: float = 0.2
    """Fraction of episodes held out for validation and early stopping (0: none)."""
    patience: int = 25
    """Stop after this many epochs without a better monitored validation score."""
    min_delta: float = 1e-4
    """Smallest improvement of the monitored score that counts."""
    monitor: Literal["val_acc", "val_loss"] = "val_acc"
    """Early-stopping score: ``val_acc`` (validation accuracy, ties broken by lower loss) or
    ``val_loss``. The validation loss starts rising (over-confidence) long before the policy
    stops improving, so accuracy is the default (see docs/results.md)."""

    regret_weight: float = 0.0
    """lambda of a cost-sensitive term added to the cross-entropy, for action-distribution
    labels only: ``lambda * sum_a pi(a|s) c(s, a)`` with ``c(s, a) = log y_max(s) - log y(s, a)``,
    the label's regret of ``a`` in units of its temperature (``(max Q - Q(s, a)) / T`` for
    Boltzmann labels ``softmax(Q / T)``): AggreVaTe's expected cost-to-go loss (Ross & Bagnell
    2014) beside the distillation loss. Cross-entropy pulls ``pi(a|s)`` by ``pi(a|s) - y(a)``
    whatever ``a`` costs, this term by ``pi(a|s) (c(s, a) - E_pi c)``, so the few states where
    one action crashes weigh as much as they cost."""
    greedy: bool = False
    """Decision rule of the trained policy. False: a stochastic policy that samples from its
    softmax. True: a deterministic one that takes its most likely action (``action_probs`` is
    one-hot; ties to IDLE, as the planner breaks them). With soft labels (DAgger's
    ``label_temperature``) the softmax imitates the expert's Boltzmann distribution, and
    sampling it re-enacts that distribution's risky actions; its argmax is the action the
    ranking learned from the labels puts first."""

    @classmethod
    def fast(cls) -> BCConfig:
        """Tiny preset for tests."""
        return cls(hidden_sizes=(32, 32), batch_size=16, max_epochs=8, patience=3)

    def validate(self) -> None:
        check_finite_fields(self)
        if not self.hidden_sizes or any(int(h) < 1 for h in self.hidden_sizes):
            raise DriveILError(f"hidden_sizes must be positive widths, got {self.hidden_sizes}")
        if self.lr <= 0 or self.weight_decay < 0:
            raise DriveILError("lr must be > 0 and weight_decay >= 0")
        if self.batch_size < 1 or self.max_epochs < 1 or self.patience < 1:
            raise DriveILError("batch_size, max_epochs and patience must be >= 1")
        if not 0.0 <= self.val_fraction < 1.0:
            raise DriveILError(f"val_fraction must lie in [0, 1), got {self.val_fraction}")
        if not self.regret_weight >= 0:
            raise DriveILError(f"regret_weight must be >= 0, got {self.regret_weight}")
        if self.monitor not in ("val_acc", "val_loss"):
            raise DriveILError(f"monitor must be val_acc or val_loss, got {self.monitor!r}")
