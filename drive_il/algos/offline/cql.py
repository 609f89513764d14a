"""Discrete conservative Q-learning (Kumar et al. 2020, CQL(H), eq. 4): fitted Q iteration plus
a penalty that pushes down the Q-values of every action and pushes up the logged one's,

    min_Q  alpha E_s~log [log sum_a exp Q(s, a) - E_a~log Q(s, a)]
           + E_(s,a,r,s',d)~log  l(Q(s, a) - r - gamma (1 - d) max_a' Q_bar(s', a')),

so actions the log never took in a state end up below the logged ones instead of being
overestimated. ``alpha`` = 0 is :mod:`~drive_il.algos.offline.fqi`. The policy is greedy on Q.
"""

from __future__ import annotations

import dataclasses

from drive_il.algos.base import Demos, Result, check_finite_fields, require
from drive_il.algos.offline.common import RECORDS_COLUMNS, Method, QConfig
from drive_il.algos.offline.learn import load_q_policy as load_policy
from drive_il.algos.offline.learn import q_curves as bench_curves
from drive_il.algos.offline.learn import train_q

__all__ = ["RECORDS_COLUMNS", "CQLConfig", "bench_curves", "load_policy", "train"]


@dataclasses.dataclass(frozen=True)
class CQLConfig:
    """Discrete CQL hyperparameters."""

    alpha: float = 1.0
    """Weight of the conservative penalty ``log sum_a exp Q(s, a) - Q(s, a_data)`` (>= 0; 0 is
    naive fitted Q iteration)."""
    q: QConfig = dataclasses.field(default_factory=QConfig)
    """The Q-network and its training"""

    @classmethod
    def fast(cls) -> CQLConfig:
        """Tiny setting for tests."""
        return cls(q=QConfig.fast())

    def validate(self) -> None:
        check_finite_fields(self)
        require(self.alpha >= 0, f"alpha (the CQL weight) must be >= 0, got {self.alpha}")
        self.q.validate()


def train(
    cfg: CQLConfig, demos: Demos, *, seed: int, progress: bool = False, workers: int = 1
) -> Result:
    """Discrete CQL on the logged transitions of ``demos``."""
    method = Method("cql", alpha=cfg.alpha)
    return train_q("cql", cfg, cfg.q, demos, method, seed=seed, progress=progress)
