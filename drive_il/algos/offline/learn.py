"""The one ``train``, ``load_policy`` and bench curve behind fqi, cql and bcq (light: the
torch loop of :mod:`drive_il.algos.offline.qnet` is imported when they run)."""

from __future__ import annotations

from typing import Any

from drive_il.algos.base import Demos, Result, records_curve
from drive_il.algos.offline.common import QConfig, q_stats
from drive_il.types import Policy


def train_q(
    algo: str, cfg: Any, q: QConfig, demos: Demos, method: Any, *, seed: int, progress: bool
) -> Result:
    """The one ``train`` of the Q-learners: the log's transitions (checked), the fit of
    :func:`drive_il.algos.offline.qnet.fit_q`, the result with every checkpoint in the model and
    one record per checkpoint."""
    from drive_il.algos.offline import qnet
    from drive_il.algos.offline.data import logged_transitions

    cfg.validate()
    tr = logged_transitions(demos, algo)
    return q_result(
        algo, cfg, demos, len(tr), qnet.fit_q(q, tr, method, seed=seed, progress=progress)
    )


def q_result(algo: str, cfg: Any, demos: Demos, transitions: int, fit: Any) -> Result:
    """The result of a Q-learner's ``fit`` (its ``policy``, ``model`` with every checkpoint,
    one record per checkpoint and ``wall_time_s``), ours or a peer's."""
    return Result(
        algo=algo,
        policy=fit.policy,
        config=cfg,
        model=fit.model,
        train_time_s=fit.wall_time_s,
        demos=len(demos),
        demo_steps=demos.steps,
        stats={"transitions": transitions, **q_stats(fit.records, len(fit.records))},
        records=fit.records,
    )


def load_q_policy(model: dict[str, Any], name: str) -> Policy:
    """The greedy Q-network policy of a saved Q-learner (its last weights)."""
    from drive_il.algos.offline.qnet import policy_from_model

    return policy_from_model(model, name)


def q_curves(res: Result) -> list[dict[str, Any]]:
    """Bench curves of a Q-learner: its estimate of its own start-state value per checkpoint."""
    return records_curve(
        res, "offline_q_start", "step", "q_start", xlabel="gradient step",
        ylabel="max_a Q(s0, a)", label=res.algo,
    )  # fmt: skip
