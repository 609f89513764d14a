"""The imitation library's behavioral cloning (``imitation.algorithms.bc.BC``, imitation 1.0.1) on
exactly the demonstrations and observations our BC gets, observations flattened in C order.

It trains for a fixed number of epochs on all demonstrations (no validation split, no early
stopping, no input standardization: that is imitation's BC), minimizing its own loss

    -(1/N) sum_i log pi(a_i | o_i)  -  ent_weight * H(pi(. | o_i))  +  l2_weight * ||theta||^2.

The policy is an SB3 ``ActorCriticPolicy`` with the same hidden sizes and activation as our BC
by default, so the comparison is about the training procedure, not capacity
(:mod:`drive_il.algos.peers.common`).
"""

from __future__ import annotations

import dataclasses
import time
import typing
from typing import TYPE_CHECKING, Any, Literal

from drive_il.algos.base import Demos, Result, check_finite_fields, require

if TYPE_CHECKING:
    from drive_il.algos.peers.common import ImitationPolicy

Activation = Literal["relu", "tanh"]
ACTIVATION_NAMES: tuple[str, ...] = typing.get_args(Activation)


def check_widths(name: str, widths: tuple[int, ...]) -> None:
    """Hidden layer widths: at least one layer, every width >= 1."""
    require(
        bool(widths) and all(int(h) >= 1 for h in widths),
        f"{name} must be positive widths, got {widths}",
    )


def check_activation(name: str, value: str) -> None:
    require(
        value in ACTIVATION_NAMES,
        f"unknown {name} {value!r}; choose from {', '.join(ACTIVATION_NAMES)}",
    )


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
        require(self.batch_size >= 1, f"batch_size must be >= 1, got {self.batch_size}")
        require(self.n_epochs >= 1, f"n_epochs must be >= 1, got {self.n_epochs}")
        require(self.ent_weight >= 0, f"ent_weight must be >= 0, got {self.ent_weight}")
        require(self.l2_weight >= 0, f"l2_weight must be >= 0, got {self.l2_weight}")


def train(
    cfg: ImitationBCConfig, demos: Demos, *, seed: int, progress: bool = False, workers: int = 1
) -> Result:
    """imitation's ``bc.BC`` on all of ``demos`` (seeded by ``seed``; see the module docstring)."""
    import torch

    from drive_il.algos.base import config_dict
    from drive_il.algos.cloning.arrays import check_arrays, demos_to_arrays
    from drive_il.algos.peers.common import (
        ImitationPolicy,
        box,
        demos_result,
        fit_stats,
        flat_trajectories,
        make_bc,
        quiet,
    )
    from drive_il.data import to_imitation

    cfg.validate()
    demos.require(1, "imitation-bc")
    obs, acts, _, kind = demos_to_arrays(demos.trajectories, obs_type=demos.obs_type)
    x, y = check_arrays(obs, acts)
    trajs = to_imitation(flat_trajectories(demos.trajectories))
    meta: dict[str, Any] = {
        "obs_type": kind,
        "obs_shape": tuple(obs.shape[1:]),
        "hidden_sizes": cfg.hidden_sizes,
        "activation": cfg.activation,
        "name": "imitation-bc",
        "config": config_dict(cfg),
    }
    hist: dict[str, Any] = {"train_loss": [], "train_acc": []}
    with torch.random.fork_rng(devices=[]), quiet():
        torch.manual_seed(seed)
        t0 = time.perf_counter()
        trainer = make_bc(cfg, box(x.shape[1]), len(y), seed)
        trainer.set_demonstrations(trajs)
        view = ImitationPolicy(trainer.policy, **meta)

        def on_epoch_end() -> None:
            loss, acc = fit_stats(view, x, y)
            hist["train_loss"].append(loss)
            hist["train_acc"].append(acc)

        trainer.train(n_epochs=cfg.n_epochs, on_epoch_end=on_epoch_end, progress_bar=progress)
        wall = time.perf_counter() - t0
    hist.update(epochs=cfg.n_epochs, n_train=int(len(y)), wall_time_s=wall)
    policy = ImitationPolicy.snapshot(trainer.policy, **meta, history=hist)
    stats = {
        "epochs": hist["epochs"],
        "train_accuracy": hist["train_acc"][-1],
        "train_loss": hist["train_loss"][-1],
        "n_train": hist["n_train"],
    }
    return demos_result("imitation-bc", policy, cfg, demos, wall, stats)


def load_policy(model: dict[str, Any], name: str) -> ImitationPolicy:
    """The SB3 policy saved by :func:`train`."""
    from drive_il.algos.peers.common import policy_from_model

    return policy_from_model(model, name)
