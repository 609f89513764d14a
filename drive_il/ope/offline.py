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

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from drive_il.errors import DriveILError, one_of
from drive_il.ope.classes import lumped, merge_equivalent
from drive_il.ope.estimators import (
    ESTIMATORS,
    CoverageError,
    OPEInputError,
    OPEResult,
    estimate_from_distributions,
    log_weights,
)
from drive_il.ope.fqe import fqe_q_rows, fqe_values
from drive_il.ope.fqe_features import FQEFeatures, fqe_feature_map
from drive_il.ope.logs import episode_name
from drive_il.spaces import N_ACTIONS
from drive_il.types import Trajectory

if TYPE_CHECKING:
    import pandas as pd

    from drive_il.ope.bounds import Bound
    from drive_il.ope.loggers import LoggerLog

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
        raise DriveILError(f"no estimator given; choose from {', '.join(ESTIMATORS)}")
    for s in names:
        one_of(s, ESTIMATORS, "estimator")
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
        q_values, v_values = fqe_values(
            fqe_feature_map(fqe_features)(trajs),
            actions,
            rewards,
            [tr.dones for tr in trajs],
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
        rows.append(_row(name, res, mean_weight))
    import pandas as pd

    return pd.DataFrame(rows, columns=list(COLUMNS))


def _row(name: str, res: OPEResult, mean_weight: float) -> dict[str, Any]:
    return {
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


def _final_mean(log_w: np.ndarray) -> float:
    """(1/n) sum_i exp(log w_i) of final log weights, in log space (0 if all are zero)."""
    top = np.max(log_w)
    if not np.isfinite(top):
        return 0.0 if top == -np.inf else float("nan")
    return float(np.exp(top) * np.mean(np.exp(log_w - top)))


def evaluate_logged(
    log: LoggerLog,
    target_dists: Sequence[np.ndarray],
    *,
    weighting: str = "balance",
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
    """:func:`evaluate_offline` on a log of several loggers (:mod:`drive_il.ope.loggers`): one
    row per estimator, the columns :data:`COLUMNS`, weighted by ``weighting`` (the balance
    heuristic, or each episode by its own logger: :mod:`drive_il.ope.mixture`).

    ``target_dists`` are the target's (T_i, N_ACTIONS) distributions at the logged states, not
    merged over equivalent actions (``target_probs_many(..., merge_equivalent_actions=False)``).
    Where the log recorded the action classes, every ratio is taken between classes (the
    target's and each logger's probability of the logged action's class,
    :meth:`~drive_il.ope.loggers.LoggerLog.logged_probs`), the same value with a smaller
    variance, for every target; "dr" / "wdr" fit FQE for the target spread within each class
    as the loggers' average is (:func:`~drive_il.ope.classes.merge_equivalent`, a policy of
    the same value), and correct with the target's average Q over the logged action's class,
    so that the correction has expectation zero under the class ratios.

    Coverage: a target that puts mass on a class of actions no logger takes (the loggers'
    average gives it 0) raises :class:`~drive_il.ope.estimators.CoverageError` unless
    ``on_uncovered="report"``, which reports that mass as ``uncovered_mass``. ``mean_weight`` is
    the mean final weight under ``weighting``, whose expectation is 1.
    """
    from drive_il.ope.mixture import check_weighting, estimate_loggers, logger_log_weights

    names = parse_estimators(estimators)
    check_weighting(weighting)
    if on_uncovered not in ("raise", "report"):
        raise OPEInputError(f"on_uncovered must be 'raise' or 'report', got {on_uncovered!r}")
    trajs = log.trajectories
    dists = [np.asarray(d, dtype=np.float64) for d in target_dists]
    if len(dists) != len(trajs):
        raise OPEInputError(f"target_dists has {len(dists)} episodes but the log has {len(trajs)}")
    for i, (tr, d) in enumerate(zip(trajs, dists)):
        if d.shape != (len(tr), N_ACTIONS):
            raise OPEInputError(
                f"target_dists: {episode_name(i, tr)}: shape {d.shape}, expected "
                f"{(len(tr), N_ACTIONS)}"
            )
    classes = log.action_classes
    mixture = log.mixture()
    uncovered = _uncovered(log, dists, mixture, on_uncovered)
    rewards = [tr.rews for tr in trajs]
    actions = [tr.acts for tr in trajs]
    target_logged = log.logged_probs(dists)
    logger_logged = log.logged_probs()
    q_values = v_values = None
    if any(e in ("dr", "wdr") for e in names):
        spread = (
            dists
            if classes is None
            else [merge_equivalent(d, m, c) for d, m, c in zip(dists, mixture, classes)]
        )
        q_rows = fqe_q_rows(
            fqe_feature_map(fqe_features)(trajs),
            actions,
            rewards,
            [tr.dones for tr in trajs],
            spread,
            gamma=gamma,
            n_iterations=fqe_iterations or max(len(tr) for tr in trajs),
            ridge=fqe_ridge,
            folds=fqe_folds,
        )
        cls: list[np.ndarray | None] = list(classes) if classes is not None else [None] * len(trajs)
        q_values = [_class_q(q, p, a, c) for q, p, a, c in zip(q_rows, spread, actions, cls)]
        v_values = [np.sum(p * q, axis=1) for p, q in zip(spread, q_rows)]
    final = logger_log_weights(
        logger_logged, target_logged, log.shares, logger=log.logger, weighting=weighting
    )[:, -1]
    mean_weight = _final_mean(final)
    rows = []
    for name in names:
        res = estimate_loggers(
            rewards,
            logger_logged,
            target_logged,
            shares=log.shares,
            logger=log.logger,
            weighting=weighting,
            estimator=name,
            gamma=gamma,
            q_values=q_values if name in ("dr", "wdr") else None,
            v_values=v_values if name in ("dr", "wdr") else None,
            n_bootstrap=n_bootstrap,
            seed=seed,
        )
        rows.append(_row(name, dataclasses.replace(res, uncovered_mass=uncovered), mean_weight))
    import pandas as pd

    return pd.DataFrame(rows, columns=list(COLUMNS))


def logged_bounds(
    log: LoggerLog,
    target_dists: Sequence[np.ndarray],
    delta: float,
    *,
    target_spec: str | None = None,
    weighting: str = "balance",
    estimator: str = "pdis",
    gamma: float = 1.0,
    n_bootstrap: int = 2000,
    seed: int = 0,
) -> list[Bound]:
    """The lower bounds of :mod:`drive_il.ope.bounds` at ``delta`` of a target on a log (of one
    behavior: :func:`~drive_il.ope.loggers.single_logger`), with the weights of
    :func:`evaluate_logged`. ``bernstein`` is defined when ``target_spec`` is one of the
    loggers under the balance heuristic (then every weight is at most 1 / s_k and rewards lie
    in [0, 1], so the per-decision terms lie in [0, H / s_k], H the longest logged episode);
    otherwise it is nan. ``"balance-cv"`` gives the balance heuristic's bounds (its
    regression terms are not bounded, which the concentration bounds need)."""
    from drive_il.ope.bounds import check_delta, lower_bounds
    from drive_il.ope.mixture import check_weighting, logger_log_weights

    delta = check_delta(delta)
    check_weighting(weighting)
    rewards = [np.asarray(tr.rews, np.float64) for tr in log.trajectories]
    dists = [np.asarray(d, dtype=np.float64) for d in target_dists]
    log_w = logger_log_weights(
        log.logged_probs(), log.logged_probs(dists), log.shares, logger=log.logger,
        weighting=weighting,
    )  # fmt: skip
    high = None
    if weighting != "own" and target_spec in log.specs:
        share = float(log.shares[log.specs.index(target_spec)])
        high = max(len(tr) for tr in log.trajectories) / share
    return lower_bounds(
        rewards, log_w, delta, estimator=estimator, gamma=gamma, high=high,
        n_bootstrap=n_bootstrap, seed=seed,
    )  # fmt: skip


def _class_q(
    q: np.ndarray, spread: np.ndarray, acts: np.ndarray, classes: np.ndarray | None
) -> np.ndarray:
    """Q of the logged action; with classes, the target's average Q over the logged action's
    class (sum_{a ~ a_t} pi(a) Q(a) / pi(class)), plain Q(a_t) where the target gives the
    class 0 (its weight is 0 there)."""
    t = np.arange(len(acts))
    if classes is None:
        return q[t, acts]
    same = classes == classes[t, acts][:, None]
    mass = np.sum(spread * same, axis=1)
    avg = np.sum(spread * same * q, axis=1) / np.where(mass > 0, mass, 1.0)
    return np.where(mass > 0, avg, q[t, acts])


def _uncovered(
    log: LoggerLog, dists: list[np.ndarray], mixture: list[np.ndarray], on_uncovered: str
) -> float:
    """Mean over logged steps of the target's mass on classes of actions no logger takes;
    raises :class:`CoverageError` at the first such step when ``on_uncovered="raise"``."""
    total, steps = 0.0, 0
    for i, (tr, d, m) in enumerate(zip(log.trajectories, dists, mixture)):
        if log.action_classes is not None:
            m = lumped(m, log.action_classes[i])
        bad = (d > 0.0) & (m <= 0.0)
        if on_uncovered == "raise" and bad.any():
            t, a = (int(x) for x in np.argwhere(bad)[0])
            raise CoverageError(
                f"coverage: {episode_name(i, tr)}, step {t}: the target gives action {a} "
                f"probability {d[t, a]:g} but no logger takes it, so importance sampling "
                "cannot estimate the target there",
                "pass on_uncovered='report' to estimate anyway and report the uncovered target "
                "mass",
            )
        total += float(np.sum(np.where(bad, d, 0.0)))
        steps += len(tr)
    return total / steps


def _mean_final_weight(
    behavior: Sequence[np.ndarray], target: Sequence[np.ndarray], actions: Sequence[np.ndarray]
) -> float:
    """(1/n) sum_i w_{i,0:T-1}, computed in log space; nan if the inputs are not valid yet."""
    try:
        idx = [np.arange(len(a)) for a in actions]
        pb = [np.asarray(b, np.float64)[i, a] for b, i, a in zip(behavior, idx, actions)]
        pe = [np.asarray(t, np.float64)[i, a] for t, i, a in zip(target, idx, actions)]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return _final_mean(log_weights(pb, pe)[:, -1])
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
    "evaluate_logged",
    "evaluate_offline",
    "logged_bounds",
    "parse_estimators",
]
