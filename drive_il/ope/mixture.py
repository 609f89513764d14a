"""Off-policy estimators for episodes logged by several behavior policies (pure numpy).

Episode i was driven by logger l_i, drawn independently for each episode with probability s_l
(the shares), and every logger's probability pi_l(a_t | s_t) of the logged action is known at
every step (recorded at logging time, :mod:`drive_il.ope.loggers`). Two weightings of the
estimators of :mod:`drive_il.ope.estimators` (is, pdis, wis, wpdis, dr, wdr), each unbiased for
the ordinary ones and consistent for the weighted ones:

    own      w_{i,0:t} = prod_{k<=t} pi_e / pi_{l_i}                 each episode by its own logger
    balance  w_{i,0:t} = prod_{k<=t} pi_e / sum_l s_l prod_{k<=t} pi_l
             the balance heuristic of multiple importance sampling (Veach & Guibas, 1995)

The balance heuristic divides by the density of the prefix under the mixture the episodes were
drawn from, whichever logger drew it: a trajectory likely under any logger gets a moderate
weight, and when the target is logger k no weight exceeds 1 / s_k (Veach & Guibas show its
variance is close to the best of any weighted combination of the loggers). The mixture is over
whole prefixes, not step by step:
sum_l s_l pi_l(a_t | s_t) at each step is the density of a behavior that redraws its logger at
every step, which is not how the episodes were drawn, and gives a biased estimate.

    balance-cv  the balance heuristic's terms with every logger's prefix density ratio as a
             control variate (Owen & Zhou, 2000): :mod:`drive_il.ope.control_variates`

The first two are plain importance sampling with the behavior density replaced, so every
estimator and its bootstrap interval are :func:`drive_il.ope.estimators.result_from_log_weights`
applied to :func:`logger_log_weights`; ``balance-cv`` uses the balance weights and
:func:`drive_il.ope.control_variates.cv_result`. In log space:

    log w_{0:t} = -logsumexp_l (log s_l - D_{l,t}),   D_{l,t} = sum_{k<=t} (log pi_e - log pi_l)

(D_{l,t} = +inf once logger l gives a logged action probability 0), so one logger with share 1
gives exactly the ordinary log weights, and products over 30+ steps neither overflow nor
underflow. Ragged episodes continue in an absorbing state with ratio 1 under every logger, as in
:mod:`~drive_il.ope.estimators`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from drive_il.errors import one_of
from drive_il.ope.estimators import (
    SUM_TOL,
    Episodes,
    FloatArray,
    IntArray,
    OPEInputError,
    OPEResult,
    _check_finite,
    _check_probabilities,
    _check_same_shape,
    _ragged,
    check_settings,
    pad,
    q_and_v,
    result_from_log_weights,
)

WEIGHTINGS: tuple[str, ...] = ("balance", "own", "balance-cv")
"""Valid values of ``weighting``: the balance heuristic, each episode by its own logger, or the
balance heuristic with the loggers' density ratios as control variates."""


def check_shares(shares: npt.ArrayLike, n_loggers: int | None = None) -> FloatArray:
    """Logger shares as an array: finite, each > 0, summing to 1 within :data:`SUM_TOL`."""
    try:
        s = np.asarray(shares, dtype=np.float64)
    except (TypeError, ValueError):
        raise OPEInputError(f"logger shares must be numbers, got {shares!r}") from None
    if s.ndim != 1 or s.size == 0:
        raise OPEInputError(f"logger shares must be one number per logger, got {shares!r}")
    if n_loggers is not None and s.size != n_loggers:
        raise OPEInputError(f"{s.size} logger shares for {n_loggers} loggers")
    if not np.isfinite(s).all():
        raise OPEInputError(f"logger shares must be finite numbers, got {s.tolist()}")
    if (s <= 0).any():
        k = int(np.flatnonzero(s <= 0)[0])
        raise OPEInputError(f"logger {k}'s share is {s[k]:g}: every share must be > 0")
    if abs(s.sum() - 1.0) > SUM_TOL:
        raise OPEInputError(
            f"logger shares must sum to 1, got {s.tolist()} (sum {s.sum():.6g}, tol {SUM_TOL:g})"
        )
    return s


def check_weighting(weighting: str) -> str:
    """``weighting`` if it is one of :data:`WEIGHTINGS`."""
    one_of(weighting, WEIGHTINGS, "weighting", OPEInputError)
    return weighting


def check_logger_index(logger: npt.ArrayLike, n: int, n_loggers: int) -> IntArray:
    """One integer logger index in [0, n_loggers) per episode."""
    arr = np.asarray(logger)
    if arr.shape != (n,) or arr.dtype.kind not in "iu":
        raise OPEInputError(
            f"logger must hold one integer logger index per episode ({n}), got {arr.dtype} "
            f"{arr.shape}"
        )
    bad = (arr < 0) | (arr >= n_loggers)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise OPEInputError(f"logger: episode {i}: index {arr[i]} not in [0, {n_loggers})")
    return arr.astype(np.int64)


def check_logger_probs(
    logger_probs: Sequence[np.ndarray],
    n_loggers: int,
    logger: IntArray | None = None,
    names: Sequence[str] | None = None,
) -> None:
    """Every logger's probability of every logged action is there (finite, in [0, 1]), some
    logger could take each logged action, and the logger that drove an episode (or, without
    ``logger``, at least one logger) could take all of its actions. Per episode (T, L) rows;
    errors name the episode (``names[i]``, default ``episode i``), the step and the logger."""
    for i, e in enumerate(logger_probs):
        if e.ndim != 2 or e.shape[1] != n_loggers:
            where = names[i] if names is not None else f"episode {i}"
            raise OPEInputError(
                f"logger probabilities: {where}: shape {e.shape}, expected (T, {n_loggers})"
            )
    rows = np.concatenate(logger_probs)
    lengths = np.array([len(e) for e in logger_probs])
    starts = np.cumsum(lengths) - lengths

    def fail(k: int, problem: str) -> None:
        i = int(np.searchsorted(starts + lengths, k, side="right"))
        where = names[i] if names is not None else f"episode {i}"
        raise OPEInputError(f"{where}, step {k - int(starts[i])}: {problem}")

    bad = ~np.isfinite(rows)
    if bad.any():
        k, j = (int(x) for x in np.argwhere(bad)[0])
        fail(k, f"logger {j}'s probability of the logged action is missing (got {rows[k, j]})")
    out = (rows < 0.0) | (rows > 1.0)
    if out.any():
        k, j = (int(x) for x in np.argwhere(out)[0])
        fail(k, f"logger {j}'s probability {rows[k, j]:g} is outside [0, 1]")
    positive = rows > 0.0
    none = ~positive.any(axis=1)
    if none.any():
        fail(int(np.flatnonzero(none)[0]), "no logger could take the logged action (probability "
             "0 under every logger)")  # fmt: skip
    if logger is not None:
        own = ~positive[np.arange(len(rows)), np.repeat(logger, lengths)]
        if own.any():
            k = int(np.flatnonzero(own)[0])
            i = int(np.searchsorted(starts + lengths, k, side="right"))
            fail(k, f"the logged action has probability 0 under logger {int(logger[i])}, which "
                 "drove the episode")  # fmt: skip
        return
    whole = np.logical_and.reduceat(positive, starts, axis=0).any(axis=1)
    if not whole.all():
        i = int(np.flatnonzero(~whole)[0])
        where = names[i] if names is not None else f"episode {i}"
        raise OPEInputError(
            f"{where}: no single logger could have taken all its actions (each logger gives one "
            "of them probability 0)"
        )


def logger_log_weights(
    logger_probs: Sequence[np.ndarray],
    target_probs: Sequence[np.ndarray],
    shares: npt.ArrayLike,
    *,
    logger: npt.ArrayLike | None = None,
    weighting: str = "balance",
) -> FloatArray:
    """Cumulative log weights log w_{0:t}, (n, H), of episodes drawn from several loggers
    (module docstring): ``logger_probs`` per episode (T, L) pi_l of the logged actions,
    ``target_probs`` (T,) pi_e, ``shares`` (L,) s_l, ``logger`` (n,) the driving loggers (needed
    by ``"own"``); ``"balance-cv"`` has the balance weights. Steps after an episode's end have
    ratio 1 under every logger; a zero target probability gives weight 0 from that step on.
    Inputs are assumed checked (:func:`estimate_loggers` does)."""
    s = np.asarray(shares, dtype=np.float64)
    pe = pad(target_probs, 1.0)
    lp = np.ones((len(logger_probs), pe.shape[1], s.size))
    for i, e in enumerate(logger_probs):
        lp[i, : len(e)] = e
    zero_e = pe == 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        step = np.log(np.where(zero_e, 1.0, pe))[:, :, None] - np.log(lp)
    step = np.where(lp > 0.0, step, np.inf)  # logger l cannot have taken this action
    d = np.cumsum(step, axis=1)  # D_{l,t}, finite or +inf (never nan)
    if weighting == "own":
        if logger is None:
            raise OPEInputError("weighting 'own' needs logger: the logger of each episode")
        log_w = d[np.arange(len(d)), :, np.asarray(logger)]
    else:
        x = np.log(s)[None, None, :] - d
        top = np.max(x, axis=2, keepdims=True)
        top = np.where(np.isfinite(top), top, 0.0)
        with np.errstate(divide="ignore"):
            log_w = -(top[:, :, 0] + np.log(np.sum(np.exp(x - top), axis=2)))
    dead = np.cumsum(zero_e, axis=1) > 0  # the target gave a logged action probability 0
    return np.where(dead, -np.inf, log_w)


def density_ratios(logger_probs: Sequence[np.ndarray], shares: FloatArray) -> FloatArray:
    """c_{l,t} = p_l(prefix) / sum_m s_m p_m(prefix), (n, H, L), the control variates of
    ``"balance-cv"``: each logger's own balance-heuristic weight, as if it were the target
    (:func:`logger_log_weights`; 0 once it could not have taken a logged action, carried forward
    past an episode's end). Inputs are assumed checked."""
    per_logger = [
        logger_log_weights(logger_probs, [e[:, k] for e in logger_probs], shares)
        for k in range(shares.size)
    ]
    return np.exp(np.stack(per_logger, axis=2))


def estimate_loggers(
    rewards: Episodes,
    logger_probs: Episodes,
    target_probs: Episodes,
    *,
    shares: npt.ArrayLike,
    estimator: str,
    logger: npt.ArrayLike | None = None,
    weighting: str = "balance",
    gamma: float = 1.0,
    q_values: Episodes | None = None,
    v_values: Episodes | None = None,
    n_bootstrap: int = 200,
    seed: int = 0,
) -> OPEResult:
    """Off-policy estimate from episodes logged by several behavior policies.

    Args:
        rewards: per episode, 1-D array of r_t.
        logger_probs: per episode, (T, L) pi_l(a_t | s_t): every logger's probability of the
            logged action at every step (the logger that drove the episode and the others).
        target_probs: per episode, (T,) pi_e(a_t | s_t) of the logged actions.
        shares: (L,) the probability s_l with which each episode was given to logger l; each
            > 0, summing to 1.
        estimator: one of :data:`drive_il.ope.estimators.ESTIMATORS`.
        logger: per episode, the index of the logger that drove it. Required by ``"own"``;
            optional with ``"balance"``, and then checked (the driving logger gives every logged
            action probability > 0).
        weighting: ``"balance"`` (the balance heuristic), ``"own"`` (each episode by its own
            logger) or ``"balance-cv"`` (the balance heuristic with control variates).
        gamma, q_values, v_values, n_bootstrap, seed: as in
            :func:`drive_il.ope.estimators.estimate`.

    Raises:
        OPEInputError: on invalid input, naming the episode and step: a missing logger
            probability, a logged action no logger could take, shares that are not positive or
            do not sum to 1.
    """
    spec = check_settings(estimator, gamma, n_bootstrap)
    check_weighting(weighting)
    r = _ragged("rewards", rewards)
    lp = [e.astype(np.float64) for e in _ragged("logger_probs", logger_probs, ndim=2)]
    pe = _ragged("target_probs", target_probs)
    _check_same_shape("rewards", r, "target_probs", pe)
    _check_same_shape("rewards", r, "logger_probs", lp)
    _check_finite("rewards", r)
    _check_probabilities("target_probs", pe)
    s = check_shares(shares, lp[0].shape[1])
    idx = None if logger is None else check_logger_index(logger, len(r), s.size)
    if weighting == "own" and idx is None:
        raise OPEInputError("weighting 'own' needs logger: the logger that drove each episode")
    check_logger_probs(lp, s.size, idx)
    q, v = q_and_v(spec, estimator, r, q_values, v_values)
    log_w = logger_log_weights(lp, pe, s, logger=idx, weighting=weighting)
    if weighting == "balance-cv":
        from drive_il.ope.control_variates import cv_result

        return cv_result(
            r, log_w, density_ratios(lp, s), q, v, spec, estimator=estimator, gamma=gamma,
            n_bootstrap=n_bootstrap, seed=seed,
        )  # fmt: skip
    return result_from_log_weights(
        r, log_w, q, v, spec, estimator=estimator, gamma=gamma, n_bootstrap=n_bootstrap, seed=seed
    )


__all__ = [
    "WEIGHTINGS",
    "density_ratios",
    "check_logger_index",
    "check_logger_probs",
    "check_shares",
    "check_weighting",
    "estimate_loggers",
    "logger_log_weights",
]
