"""Naive offline DQN / fitted Q iteration (Ernst et al. 2005; Mnih et al. 2015's target
network) on a logged dataset with rewards:

    min_Q  E_(s,a,r,s',d)~log  l(Q(s, a) - r - gamma (1 - d) max_a' Q_bar(s', a')),

with ``Q_bar`` the target network. Nothing keeps ``max_a'`` away from actions the log never
took, so their Q-values are never corrected: the extrapolation error that CQL and BCQ address
(Fujimoto et al. 2019; Kumar et al. 2020). The policy is greedy on Q.
"""

from __future__ import annotations

import dataclasses

from drive_il.algos.base import Demos, Result
from drive_il.algos.offline.common import RECORDS_COLUMNS, Method, QConfig
from drive_il.algos.offline.learn import load_q_policy as load_policy
from drive_il.algos.offline.learn import q_curves as bench_curves
from drive_il.algos.offline.learn import train_q

__all__ = ["RECORDS_COLUMNS", "FQIConfig", "bench_curves", "load_policy", "train"]


@dataclasses.dataclass(frozen=True)
class FQIConfig:
    """Fitted Q iteration hyperparameters."""

    q: QConfig = dataclasses.field(default_factory=QConfig)
    """The Q-network and its training"""

    @classmethod
    def fast(cls) -> FQIConfig:
        """Tiny setting for tests."""
        return cls(q=QConfig.fast())

    def validate(self) -> None:
        self.q.validate()


def train(
    cfg: FQIConfig, demos: Demos, *, seed: int, progress: bool = False, workers: int = 1
) -> Result:
    """Fitted Q iteration on the logged transitions of ``demos``."""
    return train_q("fqi", cfg, cfg.q, demos, Method("fqi"), seed=seed, progress=progress)
