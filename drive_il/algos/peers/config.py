"""The imitation peers' shared config pieces (the hidden activation, the width and activation
checks) and imitation's BC config, apart from the learners (:mod:`drive_il.algos.peers.bc` and
the rest) and their SB3 helpers (:mod:`drive_il.algos.peers.common`), which use them: plain
fields and their checks, no torch."""

from __future__ import annotations

import dataclasses
import typing
from typing import Literal

from drive_il.algos.base import at_least, check_finite_fields, require
from drive_il.errors import one_of

Activation = Literal["relu", "tanh"]
ACTIVATION_NAMES: tuple[str, ...] = typing.get_args(Activation)


def check_widths(name: str, widths: tuple[int, ...]) -> None:
    """Hidden layer widths: at least one layer, every width >= 1."""
    require(
        bool(widths) and all(int(h) >= 1 for h in widths),
        f"{name} must be positive widths, got {widths}",
    )


def check_activation(name: str, value: str) -> None:
    one_of(value, ACTIVATION_NAMES, name)


@dataclasses.dataclass(frozen=True)
class ImitationBCConfig:
    """imitation's BC hyperparameters."""

    hidden_sizes: tuple[int, ...] = (256, 256)
    """Widths of the SB3 policy's hidden layers (policy and value nets alike)."""
    activation: Activation = "relu"
    """Hidden-layer activation: relu (as our BC) or tanh (SB3's default)."""
    lr: float = 1e-3
    """Adam learning rate."""
    batch_size: int = 64
    """Minibatch size (lowered to the dataset size when the dataset is smaller)."""
    n_epochs: int = 30
    """Passes over the demonstrations (imitation's BC has no early stopping)."""
    ent_weight: float = 1e-3
    """Entropy bonus weight (imitation's default)."""
    l2_weight: float = 0.0
    """L2 penalty on the parameters (imitation's default)."""

    @classmethod
    def fast(cls) -> ImitationBCConfig:
        """Tiny preset for tests."""
        return cls(hidden_sizes=(32, 32), batch_size=16, n_epochs=4)

    def validate(self) -> None:
        check_finite_fields(self)
        check_widths("hidden_sizes", self.hidden_sizes)
        check_activation("activation", self.activation)
        require(self.lr > 0, f"lr must be > 0, got {self.lr}")
        at_least(self, 1, "batch_size", "n_epochs")
        at_least(self, 0, "ent_weight", "l2_weight")
