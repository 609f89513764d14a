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

from typing import TYPE_CHECKING, Any

import numpy as np

from drive_il.algos.base import Demos, Result
from drive_il.algos.cloning.arrays import demos_to_arrays
from drive_il.algos.cloning.config import BCConfig as BCConfig  # the learner's config

if TYPE_CHECKING:
    from drive_il.algos.cloning.mlp import BCPolicy, Fit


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
