"""Logged datasets with rewards as transition arrays (numpy only; shared by every offline
learner).

An offline learner reads a log (``drive-il log``: Minari, rewards and behaviour distributions
kept) through :func:`logged_transitions`, the one check of what it needs: at least one logged
step and a finite reward at every step. A transition ``(s_t, a_t, r_t, s_{t+1}, d_t)`` has
``d_t = 1`` only at the last step of a terminated episode (a crash): a time-limit truncation
bootstraps from ``s_T`` (Pardo et al. 2018, time limits in RL), since the policy observation
carries no clock.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from drive_il.algos.base import Demos
from drive_il.algos.cloning.arrays import demos_to_arrays
from drive_il.errors import DriveILError
from drive_il.types import Trajectory


@dataclasses.dataclass(frozen=True, eq=False)
class Transitions:
    """One row per logged step: ``obs (N, ...)``, ``acts (N,)``, ``rews (N,)``,
    ``next_obs (N, ...)``, ``dones (N,)`` (1.0 at a terminal step), ``episode (N,)`` (index of
    its episode) and ``starts`` (row of each episode's first step)."""

    obs: np.ndarray
    acts: np.ndarray
    rews: np.ndarray
    next_obs: np.ndarray
    dones: np.ndarray
    episode: np.ndarray
    starts: np.ndarray
    obs_type: str

    def __len__(self) -> int:
        return len(self.acts)


def check_rewards(trajectories: tuple[Trajectory, ...], learner: str) -> None:
    """A one-line error unless every logged step has a finite reward (offline RL learns from
    them; a log whose rewards were not recorded stores NaN)."""
    for i, tr in enumerate(trajectories):
        bad = ~np.isfinite(np.asarray(tr.rews, dtype=np.float64))
        if bad.any():
            t = int(np.flatnonzero(bad)[0])
            raise DriveILError(
                f"{learner} learns from logged rewards: episode {i} (seed {tr.seed}) has no "
                f"finite reward at step {t} ({tr.rews[t]}); log with drive-il log"
            )


def logged_transitions(demos: Demos, learner: str) -> Transitions:
    """The transitions of a log, checked: non-empty, finite rewards, one observation type."""
    demos.require(1, learner)
    check_rewards(demos.trajectories, learner)
    kept = [tr for tr in demos.trajectories if len(tr)]
    obs, acts, episode, kind = demos_to_arrays(kept, obs_type=demos.obs_type)
    next_obs = np.concatenate([tr.obs[1:] for tr in kept]).astype(np.float32, copy=False)
    rews = np.concatenate([tr.rews for tr in kept]).astype(np.float32)
    dones = np.concatenate([tr.dones for tr in kept]).astype(np.float32)
    lengths = np.array([len(tr) for tr in kept])
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    return Transitions(obs, acts, rews, next_obs, dones, episode, starts, kind)


def top_episodes(demos: Demos, share: float, learner: str) -> tuple[Trajectory, ...]:
    """The ``ceil(share * n)`` episodes of highest return (ties: the earlier episode first),
    in log order; rewards checked as for every offline learner."""
    demos.require(1, learner)
    check_rewards(demos.trajectories, learner)
    trajs = [tr for tr in demos.trajectories if len(tr)]
    keep = max(1, int(np.ceil(share * len(trajs) - 1e-9)))
    rets = np.array([tr.ret for tr in trajs])
    order = np.argsort(-rets, kind="stable")[:keep]
    return tuple(trajs[i] for i in sorted(order))


def discounted_returns(rews: np.ndarray, gamma: float) -> float:
    """``sum_t gamma^t r_t`` of one episode's rewards."""
    r = np.asarray(rews, dtype=np.float64)
    return float((gamma ** np.arange(len(r)) * r).sum())
