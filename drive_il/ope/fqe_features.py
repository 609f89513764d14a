"""FQE feature maps of logged driving episodes, by name (:data:`FQE_FEATURES`).

A map takes the logged episodes and gives per-episode rows for :func:`drive_il.ope.fqe.fit_fqe`:
(T, d) state features (one weight vector per action) or (T, N_ACTIONS, d) state-action features
(one shared weight vector). States are given as (T, d) rows, so the last logged step of every
episode backs up 0 (time limit or crash).

:func:`default_fqe_features` (``"state"``) uses the logged observation s_t when it is a feature
vector (the ``features`` observation type: lanes, speeds, neighbours' gaps and speeds,
lane-relative TTC grid), plus the time-to-go ``u = (H - t) / H`` and its products with the
observation. The estimated return is finite-horizon, so Q must depend on time; a Q of the form
``a(s) + u b(s)`` lets "how much is left" scale what the state says.

:func:`action_fqe_features` (``"action"``) gives state-action rows instead: for each action, the
lane and speed it leads into and what the observation says about them (TTC risk, gaps, TTC grid
row), with one weight vector shared by all actions. A per-action model can only value an action
from the states where the behavior took it; the shared one values a rarely logged action by what
its features have meant for the others (``reports/ope-softmax0.3-fqe-action`` compares the two).

Light: the registry imports numpy only (the command line lists its names while parsing).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from drive_il.errors import one_of
from drive_il.ope.estimators import OPEInputError
from drive_il.spaces import N_ACTIONS, OBS_DIM, OBS_STATE_DIM
from drive_il.types import Trajectory

FQEFeatures = Callable[[Sequence[Trajectory]], list[np.ndarray]]
"""Maps episodes to per-episode FQE rows: (T, d) state features (a weight vector per action) or
(T, N_ACTIONS, d) state-action features (one shared weight vector)."""


def _with_time(x: np.ndarray, horizon: int) -> np.ndarray:
    """[x, u, u x] on the last axis, u = (H - t) / H along the first (the time step)."""
    u = (horizon - np.arange(len(x))) / horizon
    u = u.reshape((-1,) + (1,) * (x.ndim - 1)) * np.ones(x.shape[:-1] + (1,))
    return np.concatenate([x, u, u * x], axis=-1)


def _logged_obs(tr: Trajectory) -> np.ndarray:
    return np.asarray(tr.obs[:-1], dtype=np.float64).reshape(len(tr), -1)


def default_fqe_features(trajectories: Sequence[Trajectory]) -> list[np.ndarray]:
    """State features [s_t, u_t, u_t s_t] per logged step, with u_t = (H - t) / H the
    time-to-go fraction and H the longest episode; s_t is the stored observation, flattened (see
    the module doc). FQE fits one weight vector per action on them."""
    horizon = max(len(tr) for tr in trajectories)
    return [_with_time(_logged_obs(tr), horizon) for tr in trajectories]


def action_fqe_features(trajectories: Sequence[Trajectory]) -> list[np.ndarray]:
    """State-action features (T, N_ACTIONS, d) per episode: [psi, u psi, u] with psi(s_t, a) =
    :func:`drive_il.features.action_features` of the stored observation beside its state part
    (speed, lane, TTC risks), u as in :func:`default_fqe_features`. FQE fits one shared weight
    vector on them, so the risk of the lane and speed an action leads into is valued the same
    whichever action leads there, including actions the behavior seldom takes."""
    from drive_il.features import action_features

    horizon = max(len(tr) for tr in trajectories)
    out = []
    for i, tr in enumerate(trajectories):
        obs = _logged_obs(tr)
        if obs.shape[1] != OBS_DIM:
            raise OPEInputError(
                f"episode {i}: action FQE features need the 'features' observation "
                f"({OBS_DIM} values), got {obs.shape[1]}"
            )
        state = np.repeat(obs[:, None, :OBS_STATE_DIM], N_ACTIONS, axis=1)
        out.append(_with_time(np.concatenate([action_features(obs), state], axis=2), horizon))
    return out


FQE_FEATURES: dict[str, FQEFeatures] = {
    "state": default_fqe_features,
    "action": action_fqe_features,
}
"""FQE feature maps by name: per-action weights on state features, or shared weights on
state-action features."""


def fqe_feature_map(spec: FQEFeatures | str | None) -> FQEFeatures:
    """A feature map from :data:`FQE_FEATURES` by name (None: "state"), or ``spec`` itself."""
    if spec is None or isinstance(spec, str):
        name = spec or "state"
        one_of(name, FQE_FEATURES, "FQE features")
        return FQE_FEATURES[name]
    return spec


__all__ = [
    "FQE_FEATURES",
    "FQEFeatures",
    "action_fqe_features",
    "default_fqe_features",
    "fqe_feature_map",
]
