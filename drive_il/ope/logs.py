"""Behavior logs for off-policy evaluation: roll out a noisy expert, record and check what it
sampled from.

:func:`log_behavior` rolls out a noisy expert (:func:`drive_il.policies.behavior_policy`: a
softmax over the planner's Q-values at temperature T, epsilon-greedy around the greedy expert,
or the softmax mixed with a uniform share epsilon, which covers every action) and records, at
every step, the full distribution it sampled from (``Trajectory.behavior_probs``), checked by
:func:`check_behavior`.

Seed range
----------
Logged behavior data is neither training data nor evaluation data: it has its own band
``[LOG_SEED_BASE, LOG_SEED_END)`` of :mod:`drive_il.seeds` (above every evaluation seed in use,
below the holdout band). ``seed`` arguments are absolute first seeds in that band: episode i uses
``seed + i``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from drive_il.envs import get_preset
from drive_il.errors import DriveILError
from drive_il.ope.estimators import SUM_TOL
from drive_il.policies import behavior_policy
from drive_il.seeds import LOG_SEED_BASE, log_seeds
from drive_il.types import Trajectory


def behavior_kind(temperature: float | None, epsilon: float | None) -> str:
    """``softmax``, ``epsilon-greedy`` or ``softmax+uniform`` (for dataset metadata)."""
    if epsilon is None:
        return "softmax"
    return "softmax+uniform" if temperature else "epsilon-greedy"


def episode_name(index: int, tr: Trajectory) -> str:
    """How messages name logged episode ``index``: ``logged episode 3 (seed 5000003)``."""
    return f"logged episode {index} (seed {tr.seed})"


def check_behavior(trajectories: Sequence[Trajectory]) -> None:
    """Every behavior row is a distribution (finite, >= 0, sums to 1 within 1e-6) that gives the
    logged action positive probability; raises :class:`DriveILError` naming episode and step."""
    if not trajectories:
        raise DriveILError("no logged episodes")
    for i, tr in enumerate(trajectories):
        p = np.asarray(tr.behavior_probs, dtype=np.float64)
        where = episode_name(i, tr)
        bad = ~np.isfinite(p).all(axis=1) | (p < 0).any(axis=1) | (p > 1).any(axis=1)
        off = np.abs(p.sum(axis=1) - 1.0) > SUM_TOL
        zero = p[np.arange(len(tr)), tr.acts] <= 0.0 if len(tr) else np.zeros(0, bool)
        for mask, problem in (
            (bad, "behavior probabilities are not finite values in [0, 1]"),
            (off, f"behavior probabilities do not sum to 1 (tol {SUM_TOL:g})"),
            (zero, "the logged action has behavior probability 0"),
        ):
            if mask.any():
                t = int(np.flatnonzero(mask)[0])
                raise DriveILError(
                    f"{where}, step {t}: {problem} (action {int(tr.acts[t])}, "
                    f"probabilities {np.round(p[t], 8).tolist()})"
                )


def log_behavior(
    expert_name: str,
    *,
    temperature: float | None = None,
    epsilon: float | None = None,
    preset: str,
    episodes: int,
    seed: int = LOG_SEED_BASE,
    workers: int = 1,
    obs_type: str = "features",
    progress: bool = False,
) -> list[Trajectory]:
    """Log ``episodes`` episodes of the noisy expert on seeds ``seed ..`` (logging range).

    ``temperature`` gives the softmax over Q (``expert:NAME@T``), ``epsilon`` epsilon-greedy
    around the greedy expert, both the softmax mixed with a uniform share (see
    :func:`drive_il.policies.behavior_spec`). Every trajectory carries the full behavior
    distribution of every step; :func:`check_behavior` has validated it.
    """
    from drive_il.data.rollout import collect

    policy = behavior_policy(expert_name, temperature=temperature, epsilon=epsilon)
    get_preset(preset)
    seeds = log_seeds(episodes, seed)
    eps = collect(
        policy,
        preset,
        seeds,
        obs_type=obs_type,
        workers=workers,
        progress=progress,
        desc=f"log {policy.name}",
    )
    trajs = [e.trajectory for e in eps]
    check_behavior(trajs)
    return trajs


__all__ = ["behavior_kind", "check_behavior", "episode_name", "log_behavior"]
