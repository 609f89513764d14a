"""Fitted Q evaluation (FQE) of a stochastic target policy with a linear model.

Two linear models, chosen by the shape of the features:

* state features phi(s), rows (d,): one weight vector per action, Q(s, a) = phi(s) . W_a;
* state-action features psi(s, a), rows (n_actions, d): one shared weight vector,
  Q(s, a) = psi(s, a) . w, so what is learned about one action's features (e.g. the TTC of the
  lane it leads into) carries over to actions the behavior seldom takes.

(A constant is appended when ``fit_intercept``.) Starting from zero weights, each of K iterations
regresses the targets

    y_t = r_t + gamma (1 - done_t) sum_{a'} pi_e(a' | s_{t+1}) Q(s_{t+1}, a')

by ridge regression in closed form, W = (X^T X + ridge I)^{-1} X^T y: on phi(s_t) over the
logged steps with a_t = a for each W_a, or on psi(s_t, a_t) over all steps for the shared w.
The backup is the expectation under the target's full distribution, never the greedy max (that
would evaluate a different policy). Le, Voloshin & Yue (2019) analyse FQE; it supplies the Q of
doubly robust estimators (Jiang & Li, 2016).

A step with no next state (the last row of an episode whose states are given as (T, d)) backs up
0, as does a step with done_t. For the finite-horizon return that :func:`estimate` targets, give
(T, d) states (or mark the last step done) and include the time step in the features; a
stationary Q fitted on (T+1, d) states bootstraps past the logged horizon.

:func:`fqe_values` cross-fits: each episode's Q comes from an FQE fitted on the other folds of
episodes, the Q a doubly robust estimate needs (:mod:`drive_il.ope.fqe_features` has the
feature maps of logged driving episodes).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from drive_il.ope.estimators import (
    OPEInputError,
    _check_finite,
    _check_probabilities,
    _check_same_shape,
    _fail_at,
    _ragged,
)

FloatArray = npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True, eq=False)
class FQEResult:
    """Fitted Q and its values along the logged episodes, ready for ``estimate(..., "dr")``."""

    q_values: list[FloatArray]
    """Per episode (T,): Q(s_t, a_t) of the logged actions."""
    v_values: list[FloatArray]
    """Per episode (T,): V(s_t) = sum_a pi_e(a | s_t) Q(s_t, a)."""
    weights: FloatArray
    """Linear weights, the intercept last when fitted: (n_actions, d [+ 1]) W_a for state
    features, (d [+ 1],) the shared w for state-action features."""
    fit_intercept: bool

    def q(self, features: npt.ArrayLike) -> FloatArray:
        """Q(s, .) for m states, features (m, d) or (m, n_actions, d): array (m, n_actions)."""
        return _q(_design(np.asarray(features, dtype=np.float64), self.fit_intercept), self.weights)


def _q(x: FloatArray, weights: FloatArray) -> FloatArray:
    """Q(s, .) (m, n_actions) of design rows: (m, d) with per-action weights (n_actions, d), or
    (m, n_actions, d) with shared weights (d,)."""
    return x @ weights.T if weights.ndim == 2 else x @ weights


def _design(x: FloatArray, fit_intercept: bool) -> FloatArray:
    """Append a constant feature on the last axis (rows of state or state-action features)."""
    return np.concatenate([x, np.ones(x.shape[:-1] + (1,))], axis=-1) if fit_intercept else x


def _ridge_hat(x: FloatArray, ridge: float) -> np.ndarray:
    """(X^T X + ridge I)^{-1} X^T, the pseudo-inverse when ridge = 0."""
    if ridge == 0:
        return np.linalg.pinv(x)
    return np.linalg.solve(x.T @ x + ridge * np.eye(x.shape[1]), x.T)


def fit_fqe(
    states: Sequence[npt.ArrayLike],
    actions: Sequence[npt.ArrayLike],
    rewards: Sequence[npt.ArrayLike],
    dones: Sequence[npt.ArrayLike],
    target_dists: Sequence[npt.ArrayLike],
    *,
    gamma: float = 1.0,
    n_iterations: int = 50,
    ridge: float = 1e-3,
    fit_intercept: bool = True,
) -> FQEResult:
    """Fit Q of the target policy by K = n_iterations ridge-regression backups.

    Args:
        states: per episode, state features phi(s_t) as (T+1, d) (final state included) or
            (T, d) (no final state: the last step backs up 0); or state-action features
            psi(s_t, .) as (T+1, n_actions, d) or (T, n_actions, d), fitting one shared w.
        actions: per episode, (T,) integer logged actions.
        rewards: per episode, (T,) rewards.
        dones: per episode, (T,) termination flags (true terminal, not time-limit truncation).
        target_dists: per episode, pi_e(. | s) at the same rows as ``states``: (T+1, n_actions)
            or (T, n_actions).
        gamma: discount in [0, 1].
        n_iterations: K backups; with time in the features, K >= horizon reaches the fixed point.
        ridge: L2 penalty (absolute, added to X^T X; 0 uses the pseudo-inverse); with state
            features, actions never logged get W_a = 0.
        fit_intercept: append a constant feature.
    """
    _check_settings(gamma, n_iterations, ridge)
    data = _checked(states, actions, rewards, dones, target_dists)
    return _fit(
        data, gamma=gamma, n_iterations=n_iterations, ridge=ridge, fit_intercept=fit_intercept
    )


def fqe_values(
    features: Sequence[npt.ArrayLike],
    actions: Sequence[npt.ArrayLike],
    rewards: Sequence[npt.ArrayLike],
    dones: Sequence[npt.ArrayLike],
    target_dists: Sequence[npt.ArrayLike],
    *,
    gamma: float = 1.0,
    n_iterations: int,
    ridge: float,
    folds: int = 2,
    fit_intercept: bool = True,
) -> tuple[list[FloatArray], list[FloatArray]]:
    """(Q(s_t, a_t), V(s_t)) per episode from FQE (:func:`fit_fqe`), cross-fitted over
    ``folds`` folds of episodes.

    Episode i belongs to fold i % folds; its Q comes from an FQE fitted on the other folds, so
    the Q a doubly robust estimator corrects is independent of the episode it is applied to
    (cross-fitting, Chernozhukov et al. 2018). Fitted in-sample, Q overfits the very rewards it
    is subtracted from, and DR inherits a bias that is largest at small n. ``folds <= 1`` fits
    in-sample. The inputs are checked once, on all episodes, so an error names the episode as
    given, not its place inside a fold.
    """
    q_out: list[FloatArray] = []
    v_out: list[FloatArray] = []

    def keep(i: int, q_all: FloatArray, data: _Episodes) -> None:
        a = data.acts[i].astype(np.int64)
        q_out.append(q_all[np.arange(len(a)), a])
        v_out.append(np.sum(data.pis[i].astype(np.float64) * q_all, axis=1))

    res, _ = _cross_fit(
        features, actions, rewards, dones, target_dists, keep,
        gamma=gamma, n_iterations=n_iterations, ridge=ridge, folds=folds,
        fit_intercept=fit_intercept,
    )  # fmt: skip
    if res is not None:  # fitted in-sample
        return res.q_values, res.v_values
    return q_out, v_out


def fqe_q_rows(
    features: Sequence[npt.ArrayLike],
    actions: Sequence[npt.ArrayLike],
    rewards: Sequence[npt.ArrayLike],
    dones: Sequence[npt.ArrayLike],
    target_dists: Sequence[npt.ArrayLike],
    *,
    gamma: float = 1.0,
    n_iterations: int,
    ridge: float,
    folds: int = 2,
    fit_intercept: bool = True,
) -> list[FloatArray]:
    """Q(s_t, .) of every action, (T, n_actions) per episode, cross-fitted as in
    :func:`fqe_values` (which gives the logged action's Q and V from the same fits)."""
    rows: list[FloatArray] = []

    def keep(i: int, q_all: FloatArray, data: _Episodes) -> None:
        rows.append(q_all)

    res, data = _cross_fit(
        features, actions, rewards, dones, target_dists, keep,
        gamma=gamma, n_iterations=n_iterations, ridge=ridge, folds=folds,
        fit_intercept=fit_intercept,
    )  # fmt: skip
    if res is not None:
        return [res.q(x) for x in data.xs]
    return rows


def _cross_fit(
    features: Sequence[npt.ArrayLike],
    actions: Sequence[npt.ArrayLike],
    rewards: Sequence[npt.ArrayLike],
    dones: Sequence[npt.ArrayLike],
    target_dists: Sequence[npt.ArrayLike],
    keep: Callable[[int, FloatArray, _Episodes], None],
    *,
    gamma: float,
    n_iterations: int,
    ridge: float,
    folds: int,
    fit_intercept: bool,
) -> tuple[FQEResult | None, _Episodes]:
    """Cross-fit FQE over ``folds`` folds of episodes: ``keep(i, Q(s_t, .) rows, data)`` for
    every episode i in episode order, from the fit on the other folds; returns (None, checked
    inputs). With ``folds <= 1`` (or one episode) fits in-sample and returns that fit instead
    of calling ``keep``."""
    _check_settings(gamma, n_iterations, ridge)
    data = _checked(features, actions, rewards, dones, target_dists)
    n = len(data.acts)
    folds = int(folds)

    def fit(episodes: _Episodes) -> FQEResult:
        return _fit(
            episodes,
            gamma=gamma,
            n_iterations=n_iterations,
            ridge=ridge,
            fit_intercept=fit_intercept,
        )

    if folds <= 1 or n < 2:
        return fit(data), data
    folds = min(folds, n)
    fitted = [fit(data.subset([i for i in range(n) if i % folds != k])) for k in range(folds)]
    for i in range(n):
        keep(i, fitted[i % folds].q(data.xs[i]), data)
    return None, data


def _check_settings(gamma: float, n_iterations: int, ridge: float) -> None:
    if not 0.0 <= gamma <= 1.0:
        raise OPEInputError(f"gamma must be in [0, 1], got {gamma!r}")
    if n_iterations < 1 or ridge < 0:
        raise OPEInputError(f"need n_iterations >= 1 and ridge >= 0, got {n_iterations}, {ridge}")


@dataclasses.dataclass(frozen=True)
class _Episodes:
    """Checked per-episode FQE inputs."""

    xs: list[np.ndarray]
    acts: list[np.ndarray]
    rs: list[np.ndarray]
    ds: list[np.ndarray]
    pis: list[np.ndarray]
    shared: bool
    """State-action rows (one shared weight vector) rather than state rows."""

    def subset(self, idx: Sequence[int]) -> _Episodes:
        def pick(eps: list[np.ndarray]) -> list[np.ndarray]:
            return [eps[i] for i in idx]

        return dataclasses.replace(
            self,
            xs=pick(self.xs),
            acts=pick(self.acts),
            rs=pick(self.rs),
            ds=pick(self.ds),
            pis=pick(self.pis),
        )


def _checked(
    states: Sequence[npt.ArrayLike] | None,
    actions: Sequence[npt.ArrayLike],
    rewards: Sequence[npt.ArrayLike],
    dones: Sequence[npt.ArrayLike],
    target_dists: Sequence[npt.ArrayLike],
) -> _Episodes:
    """The inputs of :func:`fit_fqe` as arrays, checked; errors name episode and step."""
    acts = _ragged("actions", actions)
    pis = _ragged("target_dists", target_dists, ndim=2)
    n_actions = pis[0].shape[1]
    first = states[0] if states is not None and len(states) else None
    shared = first is not None and np.ndim(first) == 3
    xs = _ragged("states", states, ndim=3 if shared else 2)
    rs, ds = _ragged("rewards", rewards), _ragged("dones", dones)
    for name, eps in (("rewards", rs), ("dones", ds), ("states", xs), ("target_dists", pis)):
        if len(eps) != len(acts):
            raise OPEInputError(f"{name} has {len(eps)} episodes but actions has {len(acts)}")
    _check_same_shape("actions", acts, "rewards", rs)
    _check_same_shape("actions", acts, "dones", ds)
    rows = f"(T, {n_actions}, d) or (T+1, {n_actions}, d)" if shared else "(T, d) or (T+1, d)"
    for i, (a, x, pi) in enumerate(zip(acts, xs, pis)):
        if (
            x.shape[0] not in (len(a), len(a) + 1)
            or pi.shape != (x.shape[0], n_actions)
            or (shared and x.shape[1] != n_actions)
        ):
            raise OPEInputError(
                f"episode {i}: states {x.shape} must be {rows} with T={len(a)}, "
                f"and target_dists {pi.shape} must be ({x.shape[0]}, {n_actions})"
            )
    _check_finite("states", xs)
    _check_finite("rewards", rs)
    _check_probabilities("target_dists", pis, distributions=True)
    a_all = np.concatenate(acts)
    if a_all.dtype.kind not in "iu":
        raise OPEInputError(f"actions must be integers, got dtype {a_all.dtype}")
    _fail_at("actions", acts, (a_all < 0) | (a_all >= n_actions), f"not in [0, {n_actions})")
    return _Episodes(xs, acts, rs, ds, pis, shared)


def _fit(
    data: _Episodes, *, gamma: float, n_iterations: int, ridge: float, fit_intercept: bool
) -> FQEResult:
    """K ridge-regression backups on checked episodes (see :func:`fit_fqe`)."""
    acts, xs, pis = data.acts, data.xs, data.pis
    n_actions = pis[0].shape[1]
    a_all = np.concatenate(acts)
    # row of s_t and of s_{t+1} in the concatenated states; no next row -> backup 0
    lengths = np.array([len(a) for a in acts])
    n_rows = np.array([len(x) for x in xs])
    episode = np.repeat(np.arange(len(acts)), lengths)
    t = np.arange(len(a_all)) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    cur = np.repeat(np.cumsum(n_rows) - n_rows, lengths) + t
    has_next = t + 1 < n_rows[episode]
    nxt = np.where(has_next, cur + 1, cur)
    x_rows, pi_rows = np.concatenate(xs).astype(np.float64), np.concatenate(pis)
    x_all = _design(x_rows[cur], fit_intercept)
    x_next = _design(x_rows[nxt], fit_intercept)
    pi_all, pi_n = pi_rows[cur], pi_rows[nxt]
    r_all = np.concatenate(data.rs).astype(np.float64)
    cont = gamma * (has_next & ~np.concatenate(data.ds).astype(bool))
    solve = (
        _shared_solver(x_all, a_all, ridge)
        if data.shared
        else _per_action_solver(x_all, a_all, n_actions, ridge)
    )
    dim = x_all.shape[-1]
    weights = np.zeros(dim) if data.shared else np.zeros((n_actions, dim))
    for _ in range(n_iterations):
        y = r_all + cont * np.sum(pi_n * _q(x_next, weights), axis=1)
        weights = solve(y)
    q_all = _q(x_all, weights)
    q_logged = q_all[np.arange(len(a_all)), a_all]
    v_all = np.sum(pi_all * q_all, axis=1)
    splits = np.cumsum(lengths)[:-1]
    return FQEResult(
        q_values=np.split(q_logged, splits),
        v_values=np.split(v_all, splits),
        weights=weights,
        fit_intercept=fit_intercept,
    )


def _per_action_solver(
    x: FloatArray, actions: np.ndarray, n_actions: int, ridge: float
) -> Callable[[FloatArray], FloatArray]:
    """y -> (n_actions, d) W: ridge of y on phi(s_t) over the steps with a_t = a, per a. The
    "hat" maps are computed once: the design never changes across iterations."""
    masks = [actions == a for a in range(n_actions)]
    hats = [_ridge_hat(x[m], ridge) if m.any() else None for m in masks]
    dim = x.shape[1]
    return lambda y: np.stack(
        [np.zeros(dim) if h is None else h @ y[m] for h, m in zip(hats, masks)]
    )


def _shared_solver(
    x: FloatArray, actions: np.ndarray, ridge: float
) -> Callable[[FloatArray], FloatArray]:
    """y -> (d,) w: ridge of y on psi(s_t, a_t) over all logged steps."""
    hat = _ridge_hat(x[np.arange(len(actions)), actions], ridge)
    return lambda y: hat @ y
