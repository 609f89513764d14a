"""Discrete batch-constrained Q-learning (Fujimoto et al. 2019, "Benchmarking batch deep
reinforcement learning algorithms"): a behaviour model ``G(a|s)`` fitted to the logged actions
by cross-entropy, and Q-learning whose policy and backup only consider the actions the
behaviour model finds likely enough,

    A_tau(s) = {a : G(a|s) / max_b G(b|s) >= tau},
    y = r + gamma (1 - d) Q_bar(s', argmax_{a' in A_tau(s')} Q(s', a')),
    pi(s) = argmax_{a in A_tau(s)} Q(s, a).

``tau`` = 0 allows every action (double DQN); ``tau`` = 1 keeps only the behaviour model's most
likely action (behavioral cloning acting greedily).
"""

from __future__ import annotations

import dataclasses

from drive_il.algos.base import Demos, Result, check_finite_fields, in_range
from drive_il.algos.offline.common import RECORDS_COLUMNS, Method, QConfig
from drive_il.algos.offline.learn import load_q_policy as load_policy
from drive_il.algos.offline.learn import q_curves as bench_curves
from drive_il.algos.offline.learn import train_q

__all__ = ["RECORDS_COLUMNS", "BCQConfig", "bench_curves", "load_policy", "train"]


@dataclasses.dataclass(frozen=True)
class BCQConfig:
    """Discrete BCQ hyperparameters."""

    tau: float = 0.3
    """Threshold in [0, 1]: an action is allowed where ``G(a|s) / max_b G(b|s) >= tau``."""
    q: QConfig = dataclasses.field(default_factory=QConfig)
    """The Q-network and its training (the behaviour model has the same layers)"""

    @classmethod
    def fast(cls) -> BCQConfig:
        """Tiny setting for tests."""
        return cls(q=QConfig.fast())

    def validate(self) -> None:
        check_finite_fields(self)
        in_range("tau", self.tau, 0.0, 1.0)
        self.q.validate()


def train(
    cfg: BCQConfig, demos: Demos, *, seed: int, progress: bool = False, workers: int = 1
) -> Result:
    """Discrete BCQ on the logged transitions of ``demos``."""
    method = Method("bcq", tau=cfg.tau)
    return train_q("bcq", cfg, cfg.q, demos, method, seed=seed, progress=progress)
