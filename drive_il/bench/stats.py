"""Aggregate statistics of benchmark scores, as rliable made standard (Agarwal et al. 2021, "Deep
reinforcement learning at the edge of the statistical precipice"), on scipy.

Scores come as one array per *stratum* (a task: an evaluation preset; its entries are runs, i.e.
training seeds, or evaluation episodes when a learner has fewer than 3 seeds).

* **IQM**, the interquartile mean: the mean of the middle 50 % of all scores,
  ``scipy.stats.trim_mean(x, 0.25)``; robust to outlier runs, more efficient than the median.
* **Stratified bootstrap** intervals: every stratum resampled with replacement on its own, the
  statistic recomputed on the pooled resample, percentile interval (``scipy.stats.bootstrap``
  with several samples, ``paired=False``: each sample resampled independently).
* **Performance profile** ``P(X > tau)``: the share of runs scoring above ``tau``.
* **Probability of improvement** ``P(X > Y) = (1 / K) sum_k P(X_k > Y_k)`` with
  ``P(X_k > Y_k) = (1 / (M N)) sum_{m, n} S(x_km, y_kn)``, ``S = 1`` if ``x > y``, ``1/2`` on
  ties, ``0`` otherwise (the Mann-Whitney U statistic normalized), averaged over strata.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

Strata = Sequence[np.ndarray]
"""Scores per stratum (task); each a 1-d array of runs."""

LEVEL = 0.95
REPS = 2000


def iqm(x: np.ndarray, axis: int = -1) -> np.ndarray | float:
    """Interquartile mean (``scipy.stats.trim_mean(x, 0.25)``, as rliable computes it)."""
    from scipy.stats import trim_mean

    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return float("nan")
    return trim_mean(x, 0.25, axis=axis)


def _pooled(stat: Callable[..., object]) -> Callable[..., object]:
    def pooled(*samples: np.ndarray, axis: int = -1) -> object:
        return stat(np.concatenate(samples, axis=axis), axis=axis)

    return pooled


def _mean(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(x, axis=axis)


STATISTICS: dict[str, Callable[..., object]] = {"iqm": iqm, "mean": _mean}


def interval(
    strata: Strata, statistic: str = "iqm", *, reps: int = REPS, seed: int = 0
) -> tuple[float, float, float]:
    """``(point, lo, hi)``: the statistic on the pooled scores and its 95 % stratified-bootstrap
    percentile interval (``reps`` resamples, seeded). A single score gives a zero-width
    interval; no score gives NaNs."""
    from scipy.stats import bootstrap

    stat = STATISTICS[statistic]
    data = [np.asarray(s, dtype=float) for s in strata if len(s)]
    if not data:
        return (float("nan"),) * 3
    point = float(stat(np.concatenate(data)))  # type: ignore[arg-type]
    if sum(len(s) for s in data) < 2 or all(np.ptp(s) == 0 for s in data):
        return point, point, point
    res = bootstrap(
        tuple(data),
        _pooled(stat),
        n_resamples=reps,
        confidence_level=LEVEL,
        method="percentile",
        paired=False,
        vectorized=True,
        rng=np.random.default_rng(seed),
    )
    ci = res.confidence_interval
    return point, float(ci.low), float(ci.high)


def performance_profile(
    strata: Strata, taus: np.ndarray, *, reps: int = REPS, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``P(X > tau)`` over the pooled runs for each ``tau``, with a 95 % stratified-bootstrap
    band: ``(profile, lo, hi)``, each of ``taus``' shape."""
    data = [np.asarray(s, dtype=float) for s in strata if len(s)]
    taus = np.asarray(taus, dtype=float)
    if not data:
        nan = np.full(taus.shape, np.nan)
        return nan, nan, nan
    pooled = np.concatenate(data)
    profile = (pooled[:, None] > taus[None, :]).mean(0)
    rng = np.random.default_rng(seed)
    boot = np.concatenate(
        [s[rng.integers(0, len(s), size=(reps, len(s)))] for s in data], axis=1
    )  # (reps, runs)
    curves = (boot[:, :, None] > taus[None, None, :]).mean(1)
    lo, hi = np.quantile(curves, [(1 - LEVEL) / 2, (1 + LEVEL) / 2], axis=0)
    return profile, lo, hi


def _p_improve(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``P(X > Y)`` with ties as 1/2 over the last axis' pairs; leading axes are batches."""
    d = x[..., :, None] - y[..., None, :]
    return (d > 0).mean(axis=(-2, -1)) + 0.5 * (d == 0).mean(axis=(-2, -1))


def probability_of_improvement(
    xs: Strata, ys: Strata, *, reps: int = REPS, seed: int = 0
) -> tuple[float, float, float]:
    """``(P(X > Y), lo, hi)`` over the strata both have, with a 95 % stratified-bootstrap
    interval (each algorithm's runs resampled within each stratum)."""
    pairs = [
        (np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        for x, y in zip(xs, ys)
        if len(x) and len(y)
    ]
    if not pairs:
        return (float("nan"),) * 3
    point = float(np.mean([_p_improve(x, y) for x, y in pairs]))
    rng = np.random.default_rng(seed)
    boots = np.mean(
        [
            _p_improve(
                x[rng.integers(0, len(x), (reps, len(x)))],
                y[rng.integers(0, len(y), (reps, len(y)))],
            )
            for x, y in pairs
        ],
        axis=0,
    )
    lo, hi = np.quantile(boots, [(1 - LEVEL) / 2, (1 + LEVEL) / 2])
    return point, float(lo), float(hi)
