"""The one trajectory type and the policy protocol."""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol, runtime_checkable

import numpy as np

from drive_il.errors import DriveILError
from drive_il.spaces import N_ACTIONS, N_FEATURES, collided


@dataclasses.dataclass(frozen=True, eq=False)
class Trajectory:
    """One episode.

    ``obs`` has T+1 entries (the reset observation first), every other per-step array T.
    ``features`` is phi(s_t, a_t) (see :mod:`drive_il.features`); ``behavior_probs`` is the full
    action distribution the logging policy sampled ``acts`` from. ``seed`` is the reset seed:
    ``reset(seed=seed)`` followed by ``acts`` re-simulates the episode exactly.
    """

    obs: np.ndarray
    acts: np.ndarray
    rews: np.ndarray
    features: np.ndarray
    behavior_probs: np.ndarray
    terminated: bool
    truncated: bool
    seed: int
    obs_type: str = "features"

    def __post_init__(self) -> None:
        t = len(self.acts)
        checks = [
            (self.obs.shape[0] == t + 1, f"obs has {self.obs.shape[0]} rows, expected T+1={t + 1}"),
            (self.acts.ndim == 1, f"acts must be 1-D, got shape {self.acts.shape}"),
            (self.rews.shape == (t,), f"rews shape {self.rews.shape}, expected ({t},)"),
            (
                self.features.shape == (t, N_FEATURES),
                f"features shape {self.features.shape}, expected ({t}, {N_FEATURES})",
            ),
            (
                self.behavior_probs.shape == (t, N_ACTIONS),
                f"behavior_probs shape {self.behavior_probs.shape}, expected ({t}, {N_ACTIONS})",
            ),
        ]
        for ok, msg in checks:
            if not ok:
                raise DriveILError(f"invalid trajectory (seed {self.seed}): {msg}")
        if t and ((self.acts < 0).any() or (self.acts >= N_ACTIONS).any()):
            raise DriveILError(f"invalid trajectory (seed {self.seed}): action out of range")

    def __len__(self) -> int:
        return len(self.acts)

    @property
    def crashed(self) -> bool:
        return bool(len(self)) and collided(self.features[-1])

    @property
    def ret(self) -> float:
        return float(self.rews.sum())

    def head(self, k: int) -> Trajectory:
        """The first ``k`` steps (the whole episode if it is no longer). A cut episode neither
        terminated nor was truncated: it stops before its end, and re-simulating its steps
        leaves the environment running."""
        if k >= len(self):
            return self
        return dataclasses.replace(
            self,
            obs=self.obs[: k + 1],
            acts=self.acts[:k],
            rews=self.rews[:k],
            features=self.features[:k],
            behavior_probs=self.behavior_probs[:k],
            terminated=False,
            truncated=False,
        )

    @property
    def dones(self) -> np.ndarray:
        """(T,) True only at the last step of an episode that terminated (a crash); a time-limit
        truncation is not terminal, so value estimates bootstrap through it."""
        d = np.zeros(len(self), dtype=bool)
        if len(self) and self.terminated:
            d[-1] = True
        return d


@runtime_checkable
class Policy(Protocol):
    """What evaluation, DAgger, logging and OPE need from a policy.

    ``env`` is the live gymnasium env (planners search on copies of ``env.unwrapped``); policies
    that decide from observations alone ignore it.
    """

    name: str

    def action_probs(self, obs: np.ndarray, env: Any) -> np.ndarray:
        """pi(. | s): array (N_ACTIONS,) summing to 1."""
        ...

    def act(self, obs: np.ndarray, env: Any, rng: np.random.Generator) -> int:
        """Sample (or, for a deterministic policy, pick) an action."""
        ...


class ProbsPolicy:
    """Mixin: ``act`` samples from ``action_probs`` (a one-hot distribution picks its action)."""

    name: str = "policy"

    def action_probs(self, obs: np.ndarray, env: Any) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def act(self, obs: np.ndarray, env: Any, rng: np.random.Generator) -> int:
        p = self.action_probs(obs, env)
        if p.max() >= 1.0 - 1e-12:
            return int(p.argmax())
        return int(rng.choice(N_ACTIONS, p=p))


class RandomPolicy(ProbsPolicy):
    """Uniform over the five meta-actions."""

    name = "random"

    def action_probs(self, obs: np.ndarray, env: Any) -> np.ndarray:
        return np.full(N_ACTIONS, 1.0 / N_ACTIONS)
