"""High-confidence lower bounds on a target's value from logged episodes (pure numpy).

A lower bound L at level delta holds when L <= v (the target's true value) with probability at
least 1 - delta over the logs. All bounds here are one-sided: the quantile or the deviation is
that of one tail at delta, never a two-sided interval's delta / 2 (a known slip elsewhere). They
start from per-episode importance-weighted estimates X_i, i.i.d. with E[X_i] = v when the
episodes are i.i.d. draws of the behavior (of the mixture of loggers, whose logger is drawn per
episode: :mod:`drive_il.ope.loggers`):

    X_i = w_{i,0:T-1} G_i                        "is"  (trajectory-wise)
    X_i = sum_t gamma^t w_{i,0:t} r_{i,t}        "pdis" (per-decision, the default)

with w the ordinary or several-logger weights (:mod:`~drive_il.ope.estimators`,
:mod:`~drive_il.ope.mixture`). With rewards >= 0 these are >= 0, which the concentration bounds
need. Sample mean m, unbiased sample variance s^2, n episodes:

thomas     Thomas, Theocharous & Ghavamzadeh (2015), "High-confidence off-policy evaluation",
           theorem 1 with one threshold c: with Y_i = min(X_i, c), E[Y] <= E[X], and
               L = mean(Y) - 7 c ln(2/delta) / (3 (n - 1)) - sqrt(2 ln(2/delta) var(Y) / n)
           (Maurer & Pontil's empirical Bernstein bound on Y in [0, c]). c is chosen as in the
           paper on a random 1/20 of the episodes, by the bound it predicts for the others, and
           the bound is computed on the others only (so c does not depend on them). Valid
           whenever X >= 0 and the episodes are i.i.d.: clipping only lowers the mean.
bernstein  Maurer & Pontil (2009), theorem 4, on X itself in [0, b], b an upper bound of X known
           before seeing the data:
               L = m - sqrt(2 s^2 ln(2/delta) / n) - 7 b ln(2/delta) / (3 (n - 1))
           Valid when X in [0, b]; b must come from the policies, not the log (with the balance
           heuristic and the target equal to logger k, w <= 1 / s_k, so b = R_max / s_k;
           :func:`weight_bound`). Without such a b it is not defined (nan).
t          Student's t: L = m - t_{n-1}(1 - delta) s / sqrt(n). Exact for normal X, otherwise
           approximate (the heavy right tail of importance weights makes it too high).
bootstrap  Bias-corrected and accelerated (BCa, Efron 1987) bootstrap lower bound of any
           estimator (weighted ones too), as Thomas et al. (2015, "High confidence policy
           improvement") use: approximate.

The difference ``thomas`` vs ``bernstein``: both are Maurer & Pontil on a bounded variable; the
first makes the variable bounded by clipping at a c it chooses, the second needs a bound b of
the unclipped weights, which is astronomically large unless the target is one of the loggers.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import numpy as np
import numpy.typing as npt

from drive_il.errors import one_of
from drive_il.ope.estimators import (
    _SPECS,
    FloatArray,
    OPEInputError,
    _ratio_sum,
    _statistics,
    bootstrap_values,
    pad,
)

BOUNDS: tuple[str, ...] = ("thomas", "bernstein", "t", "bootstrap")
"""Valid bound names (module docstring)."""
PRE_FRACTION = 0.05
"""Share of the episodes on which ``thomas`` chooses its threshold c (1/20, as in the paper)."""


@dataclasses.dataclass(frozen=True)
class Bound:
    """One lower bound."""

    name: str
    """One of :data:`BOUNDS`."""
    lower: float
    """The lower bound (nan where the bound is not defined)."""
    delta: float
    """L <= v with probability at least 1 - delta (where the bound's assumptions hold)."""
    estimator: str
    """The estimator whose per-episode terms (or, for the bootstrap, whose value) it bounds."""
    threshold: float = float("nan")
    """``thomas``: the clipping threshold c; ``bernstein``: the a-priori upper bound b."""


def check_delta(delta: float) -> float:
    """``delta`` as a float if it lies in (0, 1), else :class:`OPEInputError`."""
    if isinstance(delta, bool) or not isinstance(delta, numbers.Real):
        raise OPEInputError(f"delta must be a number in (0, 1), got {delta!r}")
    if not (math.isfinite(delta) and 0.0 < delta < 1.0):
        raise OPEInputError(f"delta must lie in (0, 1), got {delta!r}")
    return float(delta)


def _checked_terms(x: npt.ArrayLike, *, nonnegative: bool) -> FloatArray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 1 or arr.size < 2:
        raise OPEInputError(
            f"a lower bound needs per-episode estimates of >= 2 episodes, got {arr.shape}"
        )
    if not np.isfinite(arr).all():
        i = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise OPEInputError(f"episode {i}: per-episode estimate is not finite ({arr[i]})")
    if nonnegative and (arr < 0).any():
        i = int(np.flatnonzero(arr < 0)[0])
        raise OPEInputError(
            f"episode {i}: per-episode estimate {arr[i]:g} < 0; the concentration bounds need "
            "estimates >= 0 (rewards >= 0)"
        )
    return arr


def maurer_pontil(x: npt.ArrayLike, delta: float, value_range: float) -> float:
    """Empirical Bernstein lower bound (Maurer & Pontil 2009, theorem 4) of E[X] for i.i.d. X in
    an interval of width ``value_range``: m - sqrt(2 s^2 ln(2/delta) / n) - 7 R ln(2/delta) /
    (3 (n - 1)). The half-width shrinks as 1 / sqrt(n)."""
    arr = np.asarray(x, dtype=np.float64)
    n = arr.size
    log_term = math.log(2.0 / delta)
    var = float(np.var(arr, ddof=1))
    return float(
        arr.mean()
        - math.sqrt(2.0 * var * log_term / n)
        - 7.0 * value_range * log_term / (3.0 * (n - 1))
    )


def clipped_bound(x: npt.ArrayLike, delta: float, c: float) -> float:
    """Thomas et al. (2015), theorem 1, with the one threshold ``c``: the empirical Bernstein
    bound of min(X, c), which lies in [0, c] and has a mean no larger than E[X]."""
    arr = _checked_terms(x, nonnegative=True)
    return maurer_pontil(np.minimum(arr, c), check_delta(delta), c)


def _predicted(pre: FloatArray, c: FloatArray, n_post: int, delta: float) -> FloatArray:
    """The bound each threshold ``c`` predicts for ``n_post`` episodes from the ``pre`` ones."""
    log_term = math.log(2.0 / delta)
    y = np.minimum(pre[None, :], c[:, None])
    var = np.var(y, axis=1, ddof=1)
    return (
        y.mean(axis=1)
        - 7.0 * c * log_term / (3.0 * (n_post - 1))
        - np.sqrt(2.0 * var * log_term / n_post)
    )


def thomas_lower(
    x: npt.ArrayLike, delta: float, *, pre_fraction: float = PRE_FRACTION, seed: int = 0
) -> tuple[float, float]:
    """(lower bound, threshold c): the ``thomas`` bound of the module docstring. A random
    ``pre_fraction`` of the episodes (at least 2) chooses c among their own values and a
    geometric grid, maximizing the bound predicted for the other episodes; the bound is then
    computed on the other episodes alone."""
    arr = _checked_terms(x, nonnegative=True)
    delta = check_delta(delta)
    n = arr.size
    n_pre = max(2, int(round(pre_fraction * n)))
    if n - n_pre < 2:
        raise OPEInputError(f"the thomas bound needs at least {n_pre + 2} episodes, got {n}")
    perm = np.random.default_rng(seed).permutation(n)
    pre, post = arr[perm[:n_pre]], arr[perm[n_pre:]]
    top = float(pre.max())
    if top <= 0:  # every pre estimate is 0: any c predicts the same; the smallest is tightest
        c = 1e-12
    else:
        grid = np.geomspace(top * 1e-4, top * 10.0, 200)
        cands = np.unique(np.concatenate([pre[pre > 0], grid]))
        c = float(cands[int(np.argmax(_predicted(pre, cands, post.size, delta)))])
    return clipped_bound(post, delta, c), c


def bernstein_lower(x: npt.ArrayLike, delta: float, high: float | None) -> float:
    """The ``bernstein`` bound of X in [0, ``high``] (nan when no a-priori ``high`` is given)."""
    arr = _checked_terms(x, nonnegative=True)
    delta = check_delta(delta)
    if high is None or not math.isfinite(high):
        return float("nan")
    if (arr > high * (1 + 1e-9)).any():
        i = int(np.flatnonzero(arr > high * (1 + 1e-9))[0])
        raise OPEInputError(
            f"episode {i}: per-episode estimate {arr[i]:g} exceeds the a-priori bound {high:g}"
        )
    return maurer_pontil(arr, delta, high)


def t_lower(x: npt.ArrayLike, delta: float) -> float:
    """Student's t lower bound m - t_{n-1}(1 - delta) s / sqrt(n) (one-sided)."""
    from scipy.stats import t as student_t

    arr = _checked_terms(x, nonnegative=False)
    delta = check_delta(delta)
    n = arr.size
    q = float(student_t.ppf(1.0 - delta, n - 1))
    return float(arr.mean() - q * arr.std(ddof=1) / math.sqrt(n))


def bootstrap_lower(
    num: FloatArray, den: FloatArray, delta: float, *, n_bootstrap: int = 2000, seed: int = 0
) -> float:
    """BCa bootstrap lower bound at ``delta`` of the estimator sum_k (sum_i num_ik) /
    (sum_i den_ik) (:func:`drive_il.ope.estimators._statistics`), episodes resampled with
    replacement; the acceleration from the jackknife."""
    from scipy.stats import norm

    delta = check_delta(delta)
    n = num.shape[0]
    full = float(_ratio_sum(np.ones((1, n)), num, den)[0])
    boot = bootstrap_values(num, den, n_bootstrap, seed)
    below = (np.sum(boot < full) + 0.5 * np.sum(boot == full)) / boot.size
    if below <= 0.0 or below >= 1.0:  # degenerate: every resample on one side
        return float(np.quantile(boot, delta))
    z0 = float(norm.ppf(below))
    top, bottom = num.sum(axis=0) - num, den.sum(axis=0) - den  # leave-one-out sums, (n, K)
    safe = bottom > 0
    jack = np.sum(np.where(safe, top, 0.0) / np.where(safe, bottom, 1.0), axis=1)
    d = jack.mean() - jack
    denom = 6.0 * float(np.sum(d**2)) ** 1.5
    accel = float(np.sum(d**3)) / denom if denom > 0 else 0.0
    z = z0 + float(norm.ppf(delta))
    level = float(norm.cdf(z0 + z / (1.0 - accel * z)))
    return float(np.quantile(boot, min(max(level, 0.0), 1.0)))


def episode_terms(
    rewards: list[np.ndarray], log_w: FloatArray, estimator: str, gamma: float = 1.0
) -> FloatArray:
    """The per-episode terms X_i (n,) whose mean is the ordinary ``estimator`` ("is" or
    "pdis"), from checked rewards and cumulative log weights (n, H)."""
    if estimator not in ("is", "pdis"):
        raise OPEInputError(f"per-episode terms of 'is' or 'pdis' only, got {estimator!r}")
    num, _ = _statistics(pad(rewards), log_w, None, None, _SPECS[estimator], float(gamma))
    return num[:, 0]


def lower_bounds(
    rewards: list[np.ndarray],
    log_w: FloatArray,
    delta: float,
    *,
    names: tuple[str, ...] = BOUNDS,
    estimator: str = "pdis",
    gamma: float = 1.0,
    high: float | None = None,
    boot_num_den: tuple[FloatArray, FloatArray] | None = None,
    boot_estimator: str | None = None,
    n_bootstrap: int = 2000,
    seed: int = 0,
) -> list[Bound]:
    """The bounds ``names`` at ``delta`` from checked rewards and log weights: thomas,
    bernstein (with the a-priori upper bound ``high`` of the per-episode terms) and t on the
    per-episode terms of ``estimator`` ("is" or "pdis"); the bootstrap on ``boot_num_den`` (the
    statistics of ``boot_estimator``), by default those of ``estimator``. ``thomas`` is nan
    when there are too few episodes to set its threshold apart (fewer than 4)."""
    delta = check_delta(delta)
    for name in names:
        one_of(name, BOUNDS, "bound", OPEInputError)
    x = episode_terms(rewards, log_w, estimator, gamma)
    out = []
    for name in names:
        if name == "thomas":
            enough = x.size >= max(2, int(round(PRE_FRACTION * x.size))) + 2
            lower, c = thomas_lower(x, delta, seed=seed) if enough else (float("nan"),) * 2
            out.append(Bound(name, lower, delta, estimator, c))
        elif name == "bernstein":
            lower = bernstein_lower(x, delta, high)
            out.append(Bound(name, lower, delta, estimator, float("nan") if high is None else high))
        elif name == "t":
            out.append(Bound(name, t_lower(x, delta), delta, estimator))
        else:
            if boot_num_den is None:
                num, den = _statistics(pad(rewards), log_w, None, None, _SPECS[estimator], gamma)
                boot_num_den, boot_estimator = (num, den), estimator
            lower = bootstrap_lower(*boot_num_den, delta, n_bootstrap=n_bootstrap, seed=seed)
            out.append(Bound(name, lower, delta, boot_estimator or estimator))
    return out


def weight_bound(shares: npt.ArrayLike, step_ratio_bounds: npt.ArrayLike, horizon: int) -> float:
    """An a-priori upper bound of the several-logger balance weights w_{0:t}, t < ``horizon``:
    min_l rho_l^H / s_l, with rho_l >= max_{s, a} pi_e(a | s) / pi_l(a | s) known from the
    policies (rho_l >= 1; 1 when the target is logger l, so w <= 1 / s_l)."""
    s = np.asarray(shares, dtype=np.float64)
    rho = np.maximum(np.asarray(step_ratio_bounds, dtype=np.float64), 1.0)
    with np.errstate(over="ignore"):
        return float(np.min(rho**horizon / s))


__all__ = [
    "BOUNDS",
    "PRE_FRACTION",
    "Bound",
    "bernstein_lower",
    "bootstrap_lower",
    "check_delta",
    "clipped_bound",
    "episode_terms",
    "lower_bounds",
    "maurer_pontil",
    "t_lower",
    "thomas_lower",
    "weight_bound",
]
