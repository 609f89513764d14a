"""The README's example learner: the expert's most frequent action in each (target speed, lane
position) cell of the observation,

    pi(s) = argmax_a  N(cell(s), a) + k,

with N the demonstrated action counts and k an add-k smoothing. It is the whole learner
contract in fifty lines (a config, ``train``, ``load_policy``); register it with one
:class:`~drive_il.algos.registry.Learner` line to get ``drive-il train``, the bench and the
loader for free. It decides from the ``features`` observation alone.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from drive_il.algos.base import Demos, Result, at_least, check_finite_fields
from drive_il.spaces import N_ACTIONS
from drive_il.types import ProbsPolicy

SPEED, LANE = slice(1, 4), slice(5, 8)
"""The target-speed and lane-position one-hots at the head of the ``features`` observation."""


@dataclasses.dataclass(frozen=True)
class MajorityConfig:
    smoothing: float = 1.0
    """k: added to every action count (an unseen cell then takes the overall majority)."""

    def validate(self) -> None:
        check_finite_fields(self)
        at_least(self, 0, "smoothing")

    @classmethod
    def fast(cls) -> MajorityConfig:
        return cls()


def cell(obs: np.ndarray) -> int:
    """Index of the observation's (speed, lane position) cell: 3 x 3 cells."""
    return int(np.argmax(obs[SPEED])) * 3 + int(np.argmax(obs[LANE]))


class MajorityPolicy(ProbsPolicy):
    obs_type = "features"

    def __init__(self, counts: np.ndarray, name: str = "majority") -> None:
        self.counts, self.name = counts, name

    def action_probs(self, obs: np.ndarray, env: Any) -> np.ndarray:
        return np.eye(N_ACTIONS)[int(np.argmax(self.counts[cell(obs)]))]


def train(
    cfg: MajorityConfig, demos: Demos, *, seed: int, progress: bool = False, workers: int = 1
) -> Result:
    cfg.validate()
    demos.require(1, "majority")
    counts = np.zeros((9, N_ACTIONS))
    for tr in demos.trajectories:
        for o, a in zip(tr.obs[:-1], tr.acts):
            counts[cell(o), a] += 1
    counts += cfg.smoothing + 1e-9 * counts.sum(0)  # ties: the overall majority
    return Result(
        algo="majority",
        policy=MajorityPolicy(counts),
        config=cfg,
        model={"counts": counts.tolist()},
        train_time_s=0.0,
        demos=len(demos),
        demo_steps=demos.steps,
        expert_labels=demos.steps,
    )


def load_policy(model: dict[str, Any], name: str) -> MajorityPolicy:
    return MajorityPolicy(np.asarray(model["counts"], dtype=float), name)
