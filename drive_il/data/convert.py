"""Converters between drive-il trajectories and other representations.

* :func:`to_imitation` -- ``imitation.data.types.TrajectoryWithRew`` for imitation's BC, DAgger
  and IRL: ``obs`` as float32, ``acts``, ``rews``, ``terminal = terminated`` (a time-limit
  truncation is not terminal), ``infos = None``. With ``keep_extras=True`` the per-step infos
  carry what imitation has no field for, so :func:`from_imitation` can rebuild the trajectory.
* :func:`from_imitation` -- the inverse, only for trajectories made by
  ``to_imitation(..., keep_extras=True)``: drive-il never invents features or behavior
  probabilities (a one-hot guess would silently corrupt off-policy evaluation).
* :func:`flatten` -- ``(obs[N, ...], acts[N])`` for supervised learners: the observation of each
  step t < T with the action taken there (the final observation has no action and is dropped).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from drive_il.errors import DriveILError
from drive_il.types import Trajectory

EPISODE_INFO_KEY = "drive_il_episode"
"""Key of the last step's info holding ``seed``, ``truncated`` and ``obs_type``."""


def to_imitation(trajectories: Sequence[Trajectory], *, keep_extras: bool = False) -> list[Any]:
    """Convert to ``imitation.data.types.TrajectoryWithRew`` (one per trajectory).

    With ``keep_extras`` each step's info is ``{"features": phi_t, "behavior_probs": p_t}`` and
    the last step's info also has ``"drive_il_episode": {"seed", "truncated", "obs_type"}``.
    """
    from imitation.data.types import TrajectoryWithRew

    out = []
    for tr in trajectories:
        rews = tr.rews if np.issubdtype(tr.rews.dtype, np.floating) else tr.rews.astype(np.float32)
        infos = None
        if keep_extras:
            infos_list: list[dict[str, Any]] = [
                {"features": tr.features[t], "behavior_probs": tr.behavior_probs[t]}
                for t in range(len(tr))
            ]
            if infos_list:
                infos_list[-1][EPISODE_INFO_KEY] = {
                    "seed": int(tr.seed),
                    "truncated": bool(tr.truncated),
                    "obs_type": tr.obs_type,
                }
            infos = np.array(infos_list, dtype=object)
        try:
            out.append(
                TrajectoryWithRew(
                    obs=np.asarray(tr.obs, dtype=np.float32),
                    acts=tr.acts,
                    infos=infos,
                    terminal=bool(tr.terminated),
                    rews=rews,
                )
            )
        except ValueError as e:  # imitation rejects 0-step trajectories
            raise DriveILError(f"trajectory (seed {tr.seed}) cannot be converted: {e}") from None
    return out


def from_imitation(trajectories: Sequence[Any]) -> list[Trajectory]:
    """Rebuild drive-il trajectories from ``to_imitation(..., keep_extras=True)`` output.

    Raises :class:`~drive_il.envs.DriveILError` when the infos lack the drive-il extras.
    """
    out = []
    for i, tr in enumerate(trajectories):
        infos = tr.infos
        n = len(tr.acts)
        if infos is None or len(infos) != n or n == 0:
            raise DriveILError(
                f"imitation trajectory {i} has no drive-il infos; only output of "
                "to_imitation(..., keep_extras=True) can be converted back"
            )
        try:
            features = np.stack([info["features"] for info in infos])
            probs = np.stack([info["behavior_probs"] for info in infos])
            episode = infos[-1][EPISODE_INFO_KEY]
            seed, truncated, obs_type = episode["seed"], episode["truncated"], episode["obs_type"]
        except (KeyError, TypeError) as e:
            raise DriveILError(
                f"imitation trajectory {i} lacks drive-il info {e}; only output of "
                "to_imitation(..., keep_extras=True) can be converted back"
            ) from None
        rews = getattr(tr, "rews", None)
        if rews is None:
            raise DriveILError(f"imitation trajectory {i} has no rewards (need TrajectoryWithRew)")
        out.append(
            Trajectory(
                obs=np.asarray(tr.obs),
                acts=np.asarray(tr.acts),
                rews=np.asarray(rews),
                features=features,
                behavior_probs=probs,
                terminated=bool(tr.terminal),
                truncated=bool(truncated),
                seed=int(seed),
                obs_type=str(obs_type),
            )
        )
    return out


def flatten(trajectories: Sequence[Trajectory]) -> tuple[np.ndarray, np.ndarray]:
    """``(obs[N, ...], acts[N])``: each step's observation (t < T) with its action, in order."""
    trajs = list(trajectories)
    if not trajs:
        raise DriveILError("no trajectories to flatten")
    obs = np.concatenate([tr.obs[:-1] for tr in trajs])
    acts = np.concatenate([tr.acts for tr in trajs])
    return obs, acts


__all__ = ["flatten", "from_imitation", "to_imitation"]
