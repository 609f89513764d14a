"""Off-policy estimates of a target from logged episodes: every estimator, its diagnostics, and
a warning when they are unreliable.

:func:`evaluate_offline` runs the estimators of :mod:`drive_il.ope.estimators` (coverage
checked) on the target's distributions at the logged states (:mod:`drive_il.ope.targets`) and,
for "dr" / "wdr", a linear FQE (:func:`drive_il.ope.fqe.fqe_values`, cross-fitted over folds of
episodes) on a feature map of :mod:`drive_il.ope.fqe_features`. :func:`ess_warning` flags an
estimate that rests on few effective episodes or on a mean importance weight far below its
expectation 1. Light: pandas is imported when a table is built.

The pipeline, one module a step: :mod:`drive_il.ope.logs` (log a behavior),
:mod:`drive_il.ope.targets` (target probabilities, re-simulating where needed), this module
(estimates), :mod:`drive_il.ope.ranking` (policy selection across targets).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from drive_il.errors import DriveILError
from drive_il.ope.estimators import (
    ESTIMATORS,
    OPEInputError,
    estimate_from_distributions,
    log_weights,
)
from drive_il.ope.fqe import fqe_values
from drive_il.ope.fqe_features import FQEFeatures, fqe_feature_map
from drive_il.types import Trajectory

if TYPE_CHECKING:
    import pandas as pd

ESS_WARNING = 0.1
"""ESS / n below which an estimate is flagged as unreliable."""
MEAN_WEIGHT_WARNING = 0.5
"""Mean final importance weight below which an estimate is flagged (its expectation is 1): the
episodes that carry a target's weight may be almost never logged, which ESS cannot see
(``reports/ope`` shows such a target)."""

COLUMNS = (
    "estimator",
    "value",
    "ci_lo",
    "ci_hi",
    "ess",
    "ess_over_n",
    "max_weight",
    "mean_weight",
    "uncovered_mass",
    "n",
)
"""Columns of :func:`evaluate_offline`'s DataFrame."""


def parse_estimators(spec: str | Sequence[str]) -> tuple[str, ...]:
    """``"is,wdr"`` (or a sequence) -> validated tuple; DriveILError on an unknown name."""
    names = [s.strip() for s in spec.split(",")] if isinstance(spec, str) else list(spec)
    names = [s for s in names if s]
    if not names:
        raise DriveILError(f"no estimator given; valid: {', '.join(ESTIMATORS)}")
    for s in names:
        if s not in ESTIMATORS:
            raise DriveILError(f"unknown estimator {s!r}; valid: {', '.join(ESTIMATORS)}")
    return tuple(dict.fromkeys(names))


def evaluate_offline(
    trajectories: Sequence[Trajectory],
    target_dists: Sequence[np.ndarray],
    *,
    estimators: Sequence[str] = ESTIMATORS,
    gamma: float = 1.0,
    fqe_features: FQEFeatures | str | None = None,
    fqe_ridge: float = 1.0,
    fqe_iterations: int | None = None,
    fqe_folds: int = 2,
    on_uncovered: str = "raise",
    n_bootstrap: int = 200,
    seed: int = 0,
) -> pd.DataFrame:
    """Off-policy estimates of one target from logged episodes: one row per estimator with the
    columns :data:`COLUMNS`.

    ``target_dists`` are the target's (T_i, N_ACTIONS) distributions at the logged states
    (:func:`drive_il.ope.targets.target_probs`). "dr" and "wdr" use a linear FQE fit of the
    target's Q on ``fqe_features(trajectories)`` (a callable or a name in
    :data:`drive_il.ope.fqe_features.FQE_FEATURES`; default: ``"state"``), ``fqe_ridge`` its L2
    penalty, ``fqe_iterations`` its backups (default: the longest episode, which reaches the
    fixed point of a time-indexed Q), cross-fitted over ``fqe_folds`` folds of episodes
    (:func:`drive_il.ope.fqe.fqe_values`; 1 fits in-sample). Errors name the logged episode
    (its place in ``trajectories``), also those of the FQE fit.

    Diagnostics, the same on every row: ``ess`` (Kish, of the final trajectory weights),
    ``ess_over_n``, ``max_weight`` (largest share of the total weight) and ``mean_weight``
    ((1/n) sum_i w_i). The behavior expectation of w is exactly 1 for any target it covers, so a
    mean weight far below 1 says the log lacks the episodes the target would produce, which the
    ESS (a measure of how concentrated the weights are, not of how large) cannot see.

    Raises :class:`~drive_il.ope.estimators.OPEInputError` on invalid input or, with
    ``on_uncovered="raise"``, :class:`~drive_il.ope.estimators.CoverageError` when the target
    puts mass on an action the behavior never takes.
    """
    names = parse_estimators(estimators)
    trajs = list(trajectories)
    dists = [np.asarray(d, dtype=np.float64) for d in target_dists]
    if len(dists) != len(trajs):
        raise OPEInputError(
            f"target_dists has {len(dists)} episodes but there are {len(trajs)} trajectories"
        )
    rewards = [tr.rews for tr in trajs]
    behavior = [tr.behavior_probs for tr in trajs]
    actions = [tr.acts for tr in trajs]
    q_values = v_values = None
    if any(e in ("dr", "wdr") for e in names):
        feats = fqe_feature_map(fqe_features)(trajs)
        dones = []
        for tr in trajs:
            d = np.zeros(len(tr), dtype=bool)
            d[-1] = bool(tr.terminated)
            dones.append(d)
        q_values, v_values = fqe_values(
            feats,
            actions,
            rewards,
            dones,
            dists,
            gamma=gamma,
            n_iterations=fqe_iterations or max(len(tr) for tr in trajs),
            ridge=fqe_ridge,
            folds=fqe_folds,
        )
    mean_weight = _mean_final_weight(behavior, dists, actions)
    rows = []
    for name in names:
        res = estimate_from_distributions(
            rewards,
            behavior,
            dists,
            actions,
            estimator=name,
            gamma=gamma,
            on_uncovered=on_uncovered,  # type: ignore[arg-type]
            q_values=q_values if name in ("dr", "wdr") else None,
            v_values=v_values if name in ("dr", "wdr") else None,
            n_bootstrap=n_bootstrap,
            seed=seed,
        )
        rows.append(
            {
                "estimator": name,
                "value": res.value,
                "ci_lo": res.ci[0],
                "ci_hi": res.ci[1],
                "ess": res.ess,
                "ess_over_n": res.ess / res.n,
                "max_weight": res.max_weight,
                "mean_weight": mean_weight,
                "uncovered_mass": res.uncovered_mass,
                "n": res.n,
            }
        )
    import pandas as pd

    return pd.DataFrame(rows, columns=list(COLUMNS))


def _mean_final_weight(
    behavior: Sequence[np.ndarray], target: Sequence[np.ndarray], actions: Sequence[np.ndarray]
) -> float:
    """(1/n) sum_i w_{i,0:T-1}, computed in log space; nan if the inputs are not valid yet."""
    try:
        idx = [np.arange(len(a)) for a in actions]
        pb = [np.asarray(b, np.float64)[i, a] for b, i, a in zip(behavior, idx, actions)]
        pe = [np.asarray(t, np.float64)[i, a] for t, i, a in zip(target, idx, actions)]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            final = log_weights(pb, pe)[:, -1]
            top = np.max(final)
            if not np.isfinite(top):
                return 0.0 if top == -np.inf else float("nan")
            return float(np.exp(top) * np.mean(np.exp(final - top)))
    except (IndexError, ValueError):
        return float("nan")


def ess_warning(policy_name: str, df: pd.DataFrame) -> str | None:
    """A one-line warning when the estimates rest on few effective episodes (ESS / n < 0.1) or
    the mean importance weight is far below its expectation 1 (< :data:`MEAN_WEIGHT_WARNING`:
    the log holds few of the episodes the target would produce, which ESS alone cannot see)."""
    if df.empty:
        return None
    r = df.iloc[0]
    problems = []
    if not r["ess_over_n"] >= ESS_WARNING:
        problems.append(
            f"ESS/n = {r['ess_over_n']:.3g} < {ESS_WARNING:g} (ESS {r['ess']:.3g} of "
            f"{int(r['n'])} episodes)"
        )
    mean_w = r.get("mean_weight", float("nan"))
    if np.isfinite(mean_w) and mean_w < MEAN_WEIGHT_WARNING:
        problems.append(f"mean importance weight {mean_w:.3g} (expected 1)")
    if not problems:
        return None
    return (
        f"warning: {policy_name}: {'; '.join(problems)}: the target is far from the behavior "
        "and these estimates are unreliable"
    )


__all__ = [
    "COLUMNS",
    "ESS_WARNING",
    "MEAN_WEIGHT_WARNING",
    "ess_warning",
    "evaluate_offline",
    "parse_estimators",
]
