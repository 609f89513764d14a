"""The balance heuristic with the loggers' density ratios as control variates (pure numpy).

Episodes drawn from the mixture q = sum_l s_l p_l of L loggers (:mod:`drive_il.ope.mixture`).
For every logger l and prefix length t the ratio of its prefix density to the mixture's,

    c_{l,t} = p_l(tau_{0:t}) / sum_m s_m p_m(tau_{0:t}),   E_q[c_{l,t}] = 1,

has a known mean, so it can be subtracted from any balance-heuristic term without bias (the
environment's transition probabilities cancel in the ratio, so only the loggers' action
probabilities enter it). With Y_t the balance-heuristic term of step t (below) and C_t the
vector of controls c_{l,t} - 1, the regression estimator is

    V = sum_t (mean_i Y_{i,t} - beta_t' mean_i C_{i,t}),

beta_t the least-squares coefficient of Y_t on C_t over the episodes; equivalently the
intercept of the least-squares fit of Y_t on (1, C_t). Owen & Zhou (2000, "Safe and effective
importance sampling", JASA 95) show that with the optimal beta its variance is at most
min_l sigma_l^2 / (n s_l), sigma_l^2 the variance of ordinary importance sampling from logger
l alone: the mixture with control variates is never worse than the best single logger given
its share of the episodes (He & Owen 2014, "Optimal mixture weights in multiple importance
sampling", extend it). In particular, for a target that is logger k, it is never worse than
the on-policy mean of logger k's own episodes, which the self-normalized estimators with each
episode weighted by its own logger come close to (and the plain balance heuristic does not
match). With beta estimated the estimator is consistent with an O(1/n) bias, like the
self-normalized ones.

Terms, per estimator (w_t the balance-heuristic weight of the prefix, G the discounted
return, Q, V as in :mod:`drive_il.ope.estimators`):

    is      one term: Y = w_{T-1} G,                 controls c_{l,T-1} - 1
    pdis    Y_t = gamma^t w_t r_t,                   controls c_{l,t} - 1
    dr      Y_t = gamma^t [w_t (r_t - Q_t) + w_{t-1} V_t],  controls c_{l,t} - 1, c_{l,t-1} - 1

and the weighted forms (wis, wpdis, wdr) add the target's own ratio, w_t - 1 (and w_{t-1} - 1
for wdr), as one more control: self-normalizing is, to first order, this regression with the
coefficient fixed at the estimate. Controls are standardized before the fit, and a control
that is constant over the episodes is dropped (it would be confounded with the intercept); the
controls are collinear (sum_l s_l c_{l,t} = 1), which leaves the intercept identified, and the
fit uses the pseudo-inverse. The bootstrap refits beta on every resample.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from drive_il.ope.estimators import (
    FloatArray,
    OPEResult,
    _Spec,
    _weight_diagnostics,
    bootstrap_counts,
    pad,
)

RCOND = 1e-10
"""Relative cut-off of the pseudo-inverse of the (standardized) normal equations."""


def _shift(a: FloatArray, first: float) -> FloatArray:
    """a_{t-1} along axis 1, with ``first`` at t = 0."""
    head = np.full_like(a[:, :1], first)
    return np.concatenate([head, a[:, :-1]], axis=1)


def regression_terms(
    rewards: FloatArray,
    log_w: FloatArray,
    ratios: FloatArray,
    q_values: FloatArray | None,
    v_values: FloatArray | None,
    spec: _Spec,
    gamma: float,
) -> tuple[FloatArray, FloatArray]:
    """(Y, X): per-episode terms (n, K) and their design (n, K, 1 + P), a column of ones and
    the P centred controls (module docstring); K = 1 for is / wis, the horizon otherwise."""
    n, horizon = rewards.shape
    discount = gamma ** np.arange(horizon, dtype=np.float64)
    w = np.exp(log_w)
    controls = [ratios - 1.0]
    if not spec.per_decision:
        y = (w[:, -1] * (rewards * discount).sum(axis=1))[:, None]
        if spec.weighted:
            controls.append((w - 1.0)[:, :, None])
        x = np.concatenate(controls, axis=2)[:, -1:, :]
    else:
        if spec.doubly_robust:
            assert q_values is not None and v_values is not None
            w_prev = _shift(w, 1.0)
            y = discount * (w * (rewards - q_values) + w_prev * v_values)
            controls.append(_shift(ratios, 1.0) - 1.0)
        else:
            y = discount * w * rewards
        if spec.weighted:
            controls.append((w - 1.0)[:, :, None])
            if spec.doubly_robust:
                controls.append((w_prev - 1.0)[:, :, None])
        x = np.concatenate(controls, axis=2)
    ones = np.ones((n, x.shape[1], 1))
    return y, np.concatenate([ones, x], axis=2)


def _standardized(x: FloatArray) -> FloatArray:
    """Controls divided by their standard deviation over episodes; constant ones set to 0."""
    sd = x[:, :, 1:].std(axis=0)
    scale = np.abs(x[:, :, 1:]).max(axis=0)
    keep = sd > 1e-12 * np.maximum(scale, 1.0)
    out = x.copy()
    out[:, :, 1:] = np.where(keep, x[:, :, 1:] / np.where(keep, sd, 1.0), 0.0)
    return out


def intercepts(y: FloatArray, x: FloatArray, counts: FloatArray) -> FloatArray:
    """Sum over terms of the weighted least-squares intercept of y_k on x_k, one row of
    episode counts (B, n) a fit: (B,). ``x`` is standardized (:func:`_standardized`)."""
    a = np.einsum("bn,nkp,nkq->bkpq", counts, x, x, optimize=True)
    g = np.einsum("bn,nkp,nk->bkp", counts, x, y, optimize=True)
    beta = np.linalg.pinv(a, rcond=RCOND, hermitian=True) @ g[..., None]
    return beta[:, :, 0, 0].sum(axis=1)


def _chunks(n: int, n_bootstrap: int, seed: int, per: int) -> Iterator[FloatArray]:
    """Bootstrap counts in blocks small enough for the (B, K, P, P) normal equations."""
    for counts in bootstrap_counts(n, n_bootstrap, seed):
        for start in range(0, len(counts), per):
            yield counts[start : start + per]


def cv_result(
    rewards: list[np.ndarray],
    log_w: FloatArray,
    ratios: FloatArray,
    q: FloatArray | None,
    v: FloatArray | None,
    spec: _Spec,
    *,
    estimator: str,
    gamma: float,
    n_bootstrap: int,
    seed: int,
) -> OPEResult:
    """The regression estimate (module docstring), its percentile bootstrap interval (beta
    refitted on each resample, the resamples of :func:`~drive_il.ope.estimators.bootstrap_values`)
    and the balance weights' diagnostics, from checked rewards, balance log weights (n, H) and
    the loggers' density ratios (n, H, L) (:func:`~drive_il.ope.mixture.density_ratios`)."""
    y, x = regression_terms(pad(rewards), log_w, ratios, q, v, spec, float(gamma))
    x = _standardized(x)
    n = len(rewards)
    value = float(intercepts(y, x, np.ones((1, n)))[0])
    ci = (float("nan"), float("nan"))
    if n_bootstrap > 0:
        per = max(1, 2**24 // (x.shape[1] * x.shape[2] ** 2 * 8))
        boot = np.concatenate([intercepts(y, x, c) for c in _chunks(n, n_bootstrap, seed, per)])
        low, high = np.percentile(boot, [2.5, 97.5])
        ci = (float(low), float(high))
    ess, max_weight = _weight_diagnostics(log_w[:, -1])
    return OPEResult(value=value, ess=ess, ci=ci, max_weight=max_weight, n=n, estimator=estimator)


__all__ = ["RCOND", "cv_result", "intercepts", "regression_terms"]
