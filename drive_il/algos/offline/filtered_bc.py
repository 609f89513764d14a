"""Filtered behavioral cloning (%BC; Chen et al. 2021, Decision Transformer's baseline): rank
the logged episodes by return, keep the top ``share`` of them, and clone those,

    E_top = the ceil(share * n) episodes of highest return,
    min_theta  -(1/|E_top|) sum_{(s, a) in E_top} log pi_theta(a | s).

The rewards only choose which episodes to imitate; the cloning is
:mod:`drive_il.algos.cloning.bc`'s, with its network, early stopping and decision rule
(``--greedy``). ``share`` = 1 is plain behavioral cloning on the whole log.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from drive_il.algos.base import Demos, Result, check_finite_fields, require
from drive_il.algos.cloning import bc
from drive_il.algos.cloning.bc import BCConfig
from drive_il.algos.cloning.bc import load_policy as load_policy
from drive_il.algos.offline.data import top_episodes

__all__ = ["FilteredBCConfig", "load_policy", "train"]


@dataclasses.dataclass(frozen=True)
class FilteredBCConfig:
    """Filtered behavioral cloning hyperparameters."""

    share: float = 0.5
    """Share of the logged episodes kept, by return, in (0, 1] (1: plain BC)."""
    bc: BCConfig = dataclasses.field(default_factory=BCConfig)
    """Behavioral cloning on the kept episodes"""

    @classmethod
    def fast(cls) -> FilteredBCConfig:
        """Tiny setting for tests."""
        return cls(bc=BCConfig.fast())

    def validate(self) -> None:
        check_finite_fields(self)
        require(0.0 < self.share <= 1.0, f"share must lie in (0, 1], got {self.share}")
        self.bc.validate()


def train(
    cfg: FilteredBCConfig, demos: Demos, *, seed: int, progress: bool = False, workers: int = 1
) -> Result:
    """Behavioral cloning on the top ``cfg.share`` of the logged episodes by return."""
    cfg.validate()
    kept = top_episodes(demos, cfg.share, "filtered-bc")
    res = bc.train(cfg.bc, dataclasses.replace(demos, trajectories=kept), seed=seed,
                   progress=progress)  # fmt: skip
    rets = np.array([tr.ret for tr in kept])
    stats = {
        "kept_episodes": len(kept),
        "kept_min_return": float(rets.min()),
        "kept_mean_return": float(rets.mean()),
        "log_mean_return": float(np.mean([tr.ret for tr in demos.trajectories])),
        **res.stats,
    }
    return dataclasses.replace(
        res, algo="filtered-bc", config=cfg, demos=len(demos), demo_steps=demos.steps,
        expert_labels=0, stats=stats,
    )  # fmt: skip
