"""Behavioral cloning (Pomerleau 1989; Bain & Sammut 1995): a policy fitted by supervised
learning to the expert's (observation, action) pairs,

    min_theta  -(1/N) sum_i sum_a y_i(a) log pi_theta(a | o_i),

with ``y_i`` the one-hot of the demonstrated action (or, for DAgger's soft labels, the expert's
action distribution: policy distillation, Rusu et al. 2016). ``pi_theta`` is an MLP over the
policy observation (:mod:`drive_il.algos.cloning.mlp`); it samples its softmax unless
``BCConfig.greedy`` makes it take its most likely action.

The policy decides from the observation alone (no simulator access), whatever observation type
the demonstrations carry: ``features`` (125,), ``ttc`` (3, 3, 10) or ``kinematics`` (5, 5);
non-vector observations are flattened in C order (``obs.reshape(len(obs), -1)``, the same as
``torch.nn.Flatten``). Inputs are standardized with the training split's mean and standard
deviation, stored in the model. Training minimizes the cross-entropy with Adam on minibatches,
holds out whole episodes for validation and stops early on the monitored validation score,
restoring the best epoch's weights.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from drive_il.algos.base import Demos, Result, check_finite_fields
from drive_il.algos.cloning.arrays import demos_to_arrays
from drive_il.errors import DriveILError

if TYPE_CHECKING:
    from drive_il.algos.cloning.mlp import BCPolicy, Fit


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


# -- the contract --------------------------------------------------------------------------------
def train_on_arrays(
    cfg: BCConfig,
    obs: np.ndarray,
    acts: np.ndarray,
    *,
    seed: int,
    obs_type: str = "features",
    groups: np.ndarray | None = None,
    init: BCPolicy | None = None,
    name: str = "bc",
    progress: bool = False,
) -> Fit:
    """Fit the MLP policy to ``obs`` and labels ``acts``: :func:`drive_il.algos.cloning.mlp.fit`."""
    from drive_il.algos.cloning import mlp

    return mlp.fit(
        cfg,
        obs,
        acts,
        seed=seed,
        obs_type=obs_type,
        groups=groups,
        init=init,
        name=name,
        progress=progress,
    )


def fit_stats(fit: Fit) -> dict[str, Any]:
    """The learner's own summary figures of a fit: epochs, accuracies, losses, split sizes."""
    h = fit.history
    b = h["best_epoch"] - 1
    return {
        "epochs": h["epochs"],
        "best_epoch": h["best_epoch"],
        "train_accuracy": h["final_train_acc"],
        "val_accuracy": h["val_acc"][b] if h["val_acc"] else None,
        "train_loss": h["final_train_loss"],
        "val_loss": h["val_loss"][b] if h["val_loss"] else None,
        "n_train": h["n_train"],
        "n_val": h["n_val"],
    }


def train(
    cfg: BCConfig, demos: Demos, *, seed: int, progress: bool = False, workers: int = 1
) -> Result:
    """Behavioral cloning on ``demos`` (validation split by episode, seeded by ``seed``)."""
    cfg.validate()
    demos.require(1, "bc")
    obs, acts, groups, kind = demos_to_arrays(demos.trajectories, obs_type=demos.obs_type)
    fit = train_on_arrays(
        cfg, obs, acts, seed=seed, obs_type=kind, groups=groups, name="bc", progress=progress
    )
    return Result(
        algo="bc-greedy" if cfg.greedy else "bc",
        policy=fit.policy,
        config=cfg,
        model=fit.policy.payload(),
        train_time_s=fit.history["wall_time_s"],
        demos=len(demos),
        demo_steps=demos.steps,
        expert_labels=demos.steps,
        stats=fit_stats(fit),
    )


def load_policy(model: dict[str, Any], name: str) -> BCPolicy:
    """The MLP policy saved by :func:`train` (and by DAgger, which trains the same network)."""
    from drive_il.algos.base import config_from_dict
    from drive_il.algos.cloning.mlp import policy_from_model

    return policy_from_model(model, name, config_from_dict(BCConfig, model["config"]))
