"""Policy selection from off-policy estimates, scored as the DOPE benchmark does (Fu et al. 2021,
"Benchmarks for deep off-policy evaluation").

For candidate policies i = 1 .. m with estimates vhat_i and true values v_i:

    spearman             Spearman's rank correlation of vhat with v
    regret@k             max_i v_i - max_{i in top_k(vhat)} v_i, the true value lost by deploying
                         the best of the k policies the estimates rank highest; 0 when the best
                         policy is among them. ``normalize="max"`` divides by max_i v_i (DOPE's
                         form), ``"range"`` by max_i v_i - min_i v_i, ``"none"`` keeps the raw
                         difference
    normalized_abs_error (1/m) sum_i |vhat_i - v_i| / (high - low): the absolute error of values
                         mapped to [0, 1] by (v - low) / (high - low), low and high defaulting
                         to the smallest and largest true value

top_k(vhat) takes the k largest estimates, ties in the order given. Any NaN among the inputs
gives NaN (as ``scipy.stats.spearmanr`` does), and so does a normalization by 0. Pure
numpy; scipy's ``spearmanr`` is imported when called.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from drive_il.errors import DriveILError

Normalize = Literal["none", "max", "range"]


def _pair(estimates: npt.ArrayLike, truths: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    est = np.asarray(estimates, dtype=np.float64)
    tru = np.asarray(truths, dtype=np.float64)
    if est.ndim != 1 or est.shape != tru.shape or est.size == 0:
        raise DriveILError(
            f"ranking metrics need one estimate and one true value per policy, got shapes "
            f"{est.shape} and {tru.shape}"
        )
    return est, tru


def spearman(estimates: npt.ArrayLike, truths: npt.ArrayLike) -> float:
    """Spearman's rank correlation of the estimates with the true values; NaN for fewer than 3
    policies (too few to rank)."""
    est, tru = _pair(estimates, truths)
    if est.size < 3:
        return float("nan")
    from scipy.stats import spearmanr

    return float(spearmanr(est, tru)[0])


def top_k(estimates: npt.ArrayLike, k: int) -> np.ndarray:
    """Indices of the ``k`` largest estimates (all of them when there are fewer), largest first,
    ties in the order given."""
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise DriveILError(f"k must be an integer >= 1, got {k!r}")
    est = np.asarray(estimates, dtype=np.float64)
    return np.argsort(-est, kind="stable")[:k]


def regret_at_k(
    estimates: npt.ArrayLike,
    truths: npt.ArrayLike,
    k: int = 1,
    *,
    normalize: Normalize = "none",
) -> float:
    """regret@k (module docstring): the best true value minus the best true value among the
    ``k`` policies ranked highest by the estimates, raw or divided as ``normalize`` says."""
    est, tru = _pair(estimates, truths)
    chosen = top_k(est, k)
    if np.isnan(est).any() or np.isnan(tru).any():
        return float("nan")
    best = float(np.max(tru))
    regret = best - float(np.max(tru[chosen]))
    if normalize == "none":
        return regret
    if normalize == "max":
        scale = best
    elif normalize == "range":
        scale = best - float(np.min(tru))
    else:
        raise DriveILError(f"normalize must be 'none', 'max' or 'range', got {normalize!r}")
    return regret / scale if scale != 0 else float("nan")


def normalized_abs_error(
    estimates: npt.ArrayLike,
    truths: npt.ArrayLike,
    *,
    low: float | None = None,
    high: float | None = None,
) -> float:
    """Mean absolute error of the values normalized by (v - low) / (high - low); ``low`` and
    ``high`` default to the smallest and largest true value (e.g. pass the random policy's and
    the expert's values for the benchmark's normalized score)."""
    est, tru = _pair(estimates, truths)
    lo = float(np.min(tru)) if low is None else float(low)
    hi = float(np.max(tru)) if high is None else float(high)
    if hi == lo or not np.isfinite(hi - lo):
        return float("nan")
    return float(np.mean(np.abs(est - tru)) / abs(hi - lo))


def selection_metrics(
    estimates: npt.ArrayLike,
    truths: npt.ArrayLike,
    *,
    ks: tuple[int, ...] = (1, 5),
    low: float | None = None,
    high: float | None = None,
) -> dict[str, float]:
    """The DOPE policy-selection scores of one set of candidates, by name: ``policies``,
    ``spearman``, ``regret_at_K`` (raw) and ``regret_at_K_normalized`` (divided by the range of
    the true values, so 1 is the worst candidate) for every K in ``ks``, and
    ``normalized_abs_error`` (values normalized by ``low`` and ``high``, defaulting to the
    smallest and largest true value). The one place the bench and the scripts compute them."""
    est, tru = _pair(estimates, truths)
    out: dict[str, float] = {"policies": est.size, "spearman": spearman(est, tru)}
    for k in ks:
        out[f"regret_at_{k}"] = regret_at_k(est, tru, k)
        out[f"regret_at_{k}_normalized"] = regret_at_k(est, tru, k, normalize="range")
    out["normalized_abs_error"] = normalized_abs_error(est, tru, low=low, high=high)
    return out


def selection_table(
    rows: Sequence[Mapping[str, Any]],
    *,
    by: str = "estimator",
    value: str = "value",
    truth: str = "truth",
    ks: tuple[int, ...] = (1, 5),
) -> list[dict[str, Any]]:
    """:func:`selection_metrics` of every group of ``rows`` (dicts with the keys ``by``,
    ``value`` and ``truth``, one per candidate and group), in the order the groups first
    appear: one dict per group, ``{by: group, **metrics}``."""
    groups: dict[Any, list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault(r[by], []).append(r)
    return [
        {by: g, **selection_metrics([r[value] for r in rs], [r[truth] for r in rs], ks=ks)}
        for g, rs in groups.items()
    ]


__all__ = [
    "Normalize",
    "normalized_abs_error",
    "regret_at_k",
    "selection_metrics",
    "selection_table",
    "spearman",
    "top_k",
]
