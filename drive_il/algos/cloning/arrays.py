"""Demonstrations as training arrays, labels and validation splits for the MLP policy (numpy
only; shared by behavioral cloning, DAgger and the imitation peers)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from drive_il.errors import DriveILError, one_of
from drive_il.spaces import N_ACTIONS, OBS_DIM
from drive_il.types import Trajectory

OBS_SHAPES: dict[str, tuple[int, ...]] = {
    "features": (OBS_DIM,),
    "ttc": (3, 3, 10),
    "kinematics": (5, 5),
}
"""Observation shape of each observation type (the same for every preset; checked in tests)."""


def softmax(logits: np.ndarray) -> np.ndarray:
    """Row-wise softmax in float64 (max-shifted): action distributions from logits or Q / T."""
    z = logits.astype(np.float64)
    z = z - z.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=-1, keepdims=True)


def split_groups(
    groups: np.ndarray, val_fraction: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Boolean (train, val) masks holding out ``round(val_fraction * G)`` whole groups (at least
    one when ``val_fraction > 0`` and there are two or more groups; always one for training)."""
    ids = np.unique(groups)
    n_val = int(round(val_fraction * len(ids)))
    if val_fraction > 0 and len(ids) >= 2:
        n_val = min(max(n_val, 1), len(ids) - 1)
    else:
        n_val = 0
    val_ids = rng.permutation(ids)[:n_val]
    val = np.isin(groups, val_ids)
    return ~val, val


def label_costs(y: np.ndarray) -> np.ndarray:
    """``c(s, a) = log y_max(s) - log y(s, a)`` of action-distribution labels ``(N, N_ACTIONS)``:
    ``(max Q - Q(s, a)) / T`` for Boltzmann labels (see ``BCConfig.regret_weight``)."""
    y = np.asarray(y, dtype=np.float64)
    if y.ndim != 2:
        raise DriveILError(
            "regret_weight needs action-distribution labels (soft labels, as DAgger's "
            "label_temperature > 0 gives), not actions"
        )
    logy = np.log(np.maximum(y, 1e-300))
    return logy.max(1, keepdims=True) - logy


# -- input checks ------------------------------------------------------------------------------
def demos_to_arrays(
    demos: Sequence[Trajectory], *, obs_type: str | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """``(obs (N, ...), acts (N,), episode index (N,), obs_type)`` of non-empty demonstrations,
    after checking they share one observation type and shape (matching ``obs_type`` if given)."""
    demos = list(demos)
    if not demos or sum(len(tr) for tr in demos) == 0:
        raise DriveILError("empty dataset: no demonstration steps to learn from")
    types = sorted({tr.obs_type for tr in demos})
    if len(types) > 1:
        raise DriveILError(f"demonstrations mix observation types {types}")
    kind = types[0]
    if obs_type is not None and kind != obs_type:
        raise DriveILError(
            f"demonstrations carry {kind!r} observations but {obs_type!r} was requested"
        )
    shapes = sorted({tuple(tr.obs.shape[1:]) for tr in demos})
    if len(shapes) > 1:
        raise DriveILError(f"demonstrations mix observation shapes {shapes}")
    check_obs_shape(kind, shapes[0])
    kept = [tr for tr in demos if len(tr)]
    obs = np.concatenate([tr.obs[:-1] for tr in kept]).astype(np.float32, copy=False)
    acts = np.concatenate([tr.acts for tr in kept]).astype(np.int64, copy=False)
    groups = np.concatenate([np.full(len(tr), i) for i, tr in enumerate(kept)])
    return obs, acts, groups, kind


def check_obs_shape(obs_type: str, shape: tuple[int, ...]) -> None:
    """One-line error unless ``shape`` is the observation shape of ``obs_type``."""
    one_of(obs_type, OBS_SHAPES, "observation type")
    if tuple(shape) != OBS_SHAPES[obs_type]:
        raise DriveILError(
            f"{obs_type!r} observations must have shape {OBS_SHAPES[obs_type]}, got {tuple(shape)}"
        )


def flat_inputs(policy: Any, obs: np.ndarray, *, batched: bool) -> np.ndarray:
    """``obs`` as float32 rows of ``policy.input_dim`` entries (C order; one row unless
    ``batched``); a one-line error naming the ``obs_type`` and ``obs_shape`` the policy expects
    when the size does not fit (the MLP and SB3 policies' input check)."""
    x = np.asarray(obs, dtype=np.float32)
    n = x.shape[0] if batched and x.ndim > 0 else 1
    if x.size != n * policy.input_dim:
        raise DriveILError(
            f"policy {policy.name} expects {policy.obs_type} observations of shape "
            f"{policy.obs_shape}, got shape {x.shape}"
        )
    return x.reshape(n, policy.input_dim)


def check_arrays(obs: np.ndarray, acts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flattened float32 observations and the labels: int64 actions ``(N,)``, or float32 action
    distributions ``(N, N_ACTIONS)`` (soft targets, each row on the simplex)."""
    obs = np.asarray(obs)
    acts = np.asarray(acts)
    if obs.ndim < 1 or obs.shape[0] == 0:
        raise DriveILError("empty dataset: no samples to learn from")
    if acts.shape not in ((obs.shape[0],), (obs.shape[0], N_ACTIONS)):
        raise DriveILError(
            f"{obs.shape[0]} observations but labels of shape {acts.shape}: expected "
            f"({obs.shape[0]},) actions or ({obs.shape[0]}, {N_ACTIONS}) action distributions"
        )
    if acts.ndim == 2:
        bad = ~np.isfinite(acts).all(1) | (acts < 0).any(1) | (np.abs(acts.sum(1) - 1) > 1e-5)
        if bad.any():
            raise DriveILError(
                f"label distribution of sample {int(np.flatnonzero(bad)[0])} is not a "
                "probability vector"
            )
        labels = acts.astype(np.float32)
    elif not np.issubdtype(acts.dtype, np.integer) or (acts < 0).any() or (acts >= N_ACTIONS).any():
        raise DriveILError(f"actions must be integers in [0, {N_ACTIONS})")
    else:
        labels = acts.astype(np.int64)
    x = obs.reshape(obs.shape[0], -1).astype(np.float32)
    if not np.isfinite(x).all():
        bad_x = int((~np.isfinite(x)).any(axis=1).sum())
        raise DriveILError(f"non-finite observations in {bad_x} of {len(x)} samples")
    return x, labels
