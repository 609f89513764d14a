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

import time
from typing import TYPE_CHECKING, Any

from drive_il.algos.base import Demos, Result
from drive_il.algos.peers.config import ImitationBCConfig as ImitationBCConfig  # the config

if TYPE_CHECKING:
    from drive_il.algos.peers.common import ImitationPolicy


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
