"""Importance-sampling and doubly robust off-policy estimators (pure numpy).

Notation, for episode i and time t = 0 .. T_i - 1 of logged data (s_t, a_t, r_t):

    rho_t    = pi_e(a_t | s_t) / pi_b(a_t | s_t)
    w_{0:t}  = prod_{k <= t} rho_k,   computed as exp(cumsum_k (log pi_e - log pi_b))
    w_{0:-1} = 1
    G        = sum_t gamma^t r_t

Estimators (n episodes, sums over i and t):

    is     (1/n) sum_i w_{i,0:T-1} G_i                                   trajectory-wise IS
    wis    sum_i w_{i,0:T-1} G_i / sum_i w_{i,0:T-1}                    weighted (self-normalized)
    pdis   (1/n) sum_i sum_t gamma^t w_{i,0:t} r_{i,t}                   Precup et al. (2000)
    wpdis  sum_t gamma^t sum_i (w_{i,0:t} / sum_j w_{j,0:t}) r_{i,t}
    dr     V_DR(t) = V(s_t) + rho_t (r_t + gamma V_DR(t+1) - Q(s_t, a_t)), V_DR(T) = 0,
           averaged over episodes (Jiang & Li, 2016); unrolled:
           (1/n) sum_i sum_t gamma^t [w_{i,0:t} (r_{i,t} - Q_{i,t}) + w_{i,0:t-1} V_{i,t}]
    wdr    sum_t gamma^t sum_i [wbar_{i,t} (r_{i,t} - Q_{i,t}) + wbar_{i,t-1} V_{i,t}],
           wbar_{i,t} = w_{i,0:t} / sum_j w_{j,0:t}, wbar_{i,-1} = 1/n
           (per-decision weighted doubly robust, Thomas & Brunskill, 2016)

with V(s) = sum_a pi_e(a | s) Q(s, a) supplied by the caller. With Q = V = 0, dr is pdis and
wdr is wpdis, term by term.

Ragged episodes: an episode that ends before the longest one is continued in an absorbing state
with ratio 1, reward 0 and Q = V = 0, so its weight w_{0:t} is carried forward, and the weighted
estimators normalize every time step over all n episodes. This is the convention under which
the weighted estimators are consistent; zeroing the weight after the end, or normalizing only
over the episodes still running, leaves a bias that does not shrink with more data.

Numerics: all estimators start from :func:`log_weights`. Ordinary estimators form w * x as
sign(x) exp(log w + log |x|); weighted ones scale each time step's weights by their maximum
before exponentiating (the scale cancels in the ratio), so horizons of hundreds of steps neither
overflow nor give 0/0. Every estimator is written as sum_k (sum_i num_ik) / (sum_i den_ik) over
per-episode statistics (:func:`_statistics`), which makes the bootstrap a matrix product.
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Iterator, Sequence
from typing import Literal

import numpy as np
import numpy.typing as npt

from drive_il.errors import DriveILError, one_of

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
Episodes = Sequence[npt.ArrayLike]

ESTIMATORS: tuple[str, ...] = ("is", "pdis", "wis", "wpdis", "dr", "wdr")
"""Valid values of ``estimator``."""

SUM_TOL = 1e-6
"""Tolerance on action distributions summing to 1."""


class OPEInputError(DriveILError):
    """Invalid input to an off-policy estimator; the message names the episode and step.

    A :class:`~drive_il.errors.DriveILError` (so a ``ValueError``): on the command line, one
    line and exit code 2."""


class CoverageError(OPEInputError):
    """The target puts mass on an action the behavior never takes (importance sampling cannot
    see it there). ``problem`` says where; the message adds the Python API's remedy, which a
    caller with another interface (the command line's flag) replaces."""

    def __init__(self, problem: str, remedy: str) -> None:
        super().__init__(f"{problem}; {remedy}")
        self.problem = problem


@dataclasses.dataclass(frozen=True)
class OPEResult:
    """One off-policy estimate with its diagnostics."""

    value: float
    """The estimate of the target policy's expected (discounted) return."""
    ess: float
    """Kish effective sample size (sum w)^2 / sum w^2 of the final weights w_{0:T-1}."""
    ci: tuple[float, float]
    """95% two-sided percentile bootstrap interval over episodes; (nan, nan) if n_bootstrap=0."""
    max_weight: float
    """Largest share max_i w_i / sum_j w_j of the final weights (1/n when all are equal)."""
    n: int
    """Number of episodes."""
    estimator: str
    """Estimator name, one of :data:`ESTIMATORS`."""
    uncovered_mass: float = 0.0
    """Mean over logged steps of the target's probability on actions the behavior never takes."""


@dataclasses.dataclass(frozen=True)
class _Spec:
    per_decision: bool
    weighted: bool
    doubly_robust: bool


_SPECS: dict[str, _Spec] = {
    "is": _Spec(per_decision=False, weighted=False, doubly_robust=False),
    "wis": _Spec(per_decision=False, weighted=True, doubly_robust=False),
    "pdis": _Spec(per_decision=True, weighted=False, doubly_robust=False),
    "wpdis": _Spec(per_decision=True, weighted=True, doubly_robust=False),
    "dr": _Spec(per_decision=True, weighted=False, doubly_robust=True),
    "wdr": _Spec(per_decision=True, weighted=True, doubly_robust=True),
}


# --------------------------------------------------------------------------- numerics


def pad(episodes: Sequence[np.ndarray], fill: float = 0.0) -> FloatArray:
    """Stack 1-D ragged episodes into an (n, H) array, H the longest length, padded with fill."""
    lengths = np.array([len(e) for e in episodes])
    out = np.full((len(episodes), int(lengths.max())), fill, dtype=np.float64)
    out[np.arange(out.shape[1]) < lengths[:, None]] = np.concatenate(episodes)
    return out


def log_weights(
    behavior_probs: Sequence[np.ndarray], target_probs: Sequence[np.ndarray]
) -> FloatArray:
    """Cumulative log importance weights log w_{0:t} = sum_{k<=t} (log pi_e - log pi_b), (n, H).

    Steps after an episode's end have ratio 1 (log ratio 0), so the weight is carried forward.
    A zero target probability gives log w = -inf (weight 0) from that step on.
    """
    with np.errstate(divide="ignore"):
        log_rho = np.log(pad(target_probs, 1.0)) - np.log(pad(behavior_probs, 1.0))
    return np.cumsum(log_rho, axis=1)


def _times_weight(log_w: FloatArray, x: FloatArray) -> FloatArray:
    """w * x elementwise, as sign(x) exp(log w + log |x|): exact zeros, no inf * 0."""
    with np.errstate(divide="ignore", over="ignore"):
        return np.sign(x) * np.exp(log_w + np.log(np.abs(x)))


def _column_scaled(log_w: FloatArray) -> FloatArray:
    """w / max_i w per column (time step), in [0, 1]; a column of zero weights stays 0."""
    top = np.max(log_w, axis=0, keepdims=True)
    return np.exp(log_w - np.where(np.isfinite(top), top, 0.0))


def _statistics(
    rewards: FloatArray,
    log_w: FloatArray,
    q_values: FloatArray | None,
    v_values: FloatArray | None,
    spec: _Spec,
    gamma: float,
) -> tuple[FloatArray, FloatArray]:
    """Per-episode columns (num, den), (n, K) each, with estimate = sum_k sum_i num / sum_i den.

    Written this way every estimator is a sum of ratios of sums over episodes, so a bootstrap
    resample with counts c is sum_k (c @ num_k) / (c @ den_k). Ordinary estimators have one
    column with den = 1 (the sum over episodes divided by n); weighted ones have one column per
    normalized weight (w_{0:T-1} for wis; w_{0:t} and w_{0:t-1} for each t for wpdis / wdr),
    scaled by the column maximum, which cancels in the ratio.
    """
    n, horizon = rewards.shape
    discount = gamma ** np.arange(horizon, dtype=np.float64)
    rewards = rewards * discount
    if spec.doubly_robust:
        assert q_values is not None and v_values is not None
        residual, v_disc = rewards - q_values * discount, v_values * discount
    if spec.weighted:
        u = _column_scaled(log_w)
        if not spec.per_decision:
            return u[:, -1:] * rewards.sum(axis=1, keepdims=True), u[:, -1:]
        if not spec.doubly_robust:
            return u * rewards, u
        u_prev = np.hstack([np.ones((n, 1)), u[:, :-1]])  # w_{0:-1} = 1
        return np.hstack([u * residual, u_prev * v_disc]), np.hstack([u, u_prev])
    if not spec.per_decision:
        z = _times_weight(log_w[:, -1], rewards.sum(axis=1))
    elif not spec.doubly_robust:
        z = _times_weight(log_w, rewards).sum(axis=1)
    else:
        log_prev = np.hstack([np.zeros((n, 1)), log_w[:, :-1]])  # log w_{0:-1} = 0
        z = _times_weight(log_w, residual).sum(axis=1) + _times_weight(log_prev, v_disc).sum(axis=1)
    return z[:, None], np.ones((n, 1))


def _ratio_sum(counts: FloatArray, num: FloatArray, den: FloatArray) -> FloatArray:
    """sum_k (counts @ num_k) / (counts @ den_k) per row of counts (B, n); 0/0 terms count 0."""
    top, bottom = counts @ num, counts @ den
    safe = bottom > 0
    return np.sum(np.where(safe, top, 0.0) / np.where(safe, bottom, 1.0), axis=1)


def _weight_diagnostics(final_log_w: FloatArray) -> tuple[float, float]:
    """(Kish ESS, max share) of the final trajectory weights, computed in log space."""
    top = float(np.max(final_log_w))
    if not np.isfinite(top):  # every weight is zero
        return 0.0, float("nan")
    u = np.exp(final_log_w - top)
    return float(u.sum() ** 2 / np.sum(u**2)), float(1.0 / u.sum())


def _bootstrap_ci(
    num: FloatArray, den: FloatArray, n_bootstrap: int, seed: int
) -> tuple[float, float]:
    """95% two-sided percentile interval of the estimate, episodes resampled with replacement."""
    if n_bootstrap == 0:
        return float("nan"), float("nan")
    low, high = np.percentile(bootstrap_values(num, den, n_bootstrap, seed), [2.5, 97.5])
    return float(low), float(high)


def bootstrap_counts(n: int, n_bootstrap: int, seed: int) -> Iterator[FloatArray]:
    """``n_bootstrap`` resamples of n episodes with replacement (generator
    ``default_rng(seed)``), as blocks (B, n) of how often each episode is drawn, about 8 MB a
    block."""
    rng = np.random.default_rng(seed)
    chunk = max(1, 2**20 // n)
    for start in range(0, n_bootstrap, chunk):
        b = min(chunk, n_bootstrap - start)
        idx = rng.integers(0, n, size=(b, n)) + n * np.arange(b)[:, None]
        yield np.bincount(idx.ravel(), minlength=b * n).reshape(b, n).astype(np.float64)


def bootstrap_values(num: FloatArray, den: FloatArray, n_bootstrap: int, seed: int) -> FloatArray:
    """The estimator sum_k (sum_i num_ik) / (sum_i den_ik) on the resamples of
    :func:`bootstrap_counts`, (n_bootstrap,)."""
    counts = bootstrap_counts(num.shape[0], n_bootstrap, seed)
    return np.concatenate([_ratio_sum(c, num, den) for c in counts])


# --------------------------------------------------------------------------- validation


def _ragged(name: str, episodes: Episodes | None, ndim: int = 1) -> list[np.ndarray]:
    """Per-episode arrays of ``ndim`` dimensions, none empty; dtype as given (numbers only)."""
    if episodes is None:
        raise OPEInputError(f"{name} is missing")
    if isinstance(episodes, str | bytes) or not hasattr(episodes, "__iter__"):
        raise OPEInputError(f"{name} must be a sequence of per-episode arrays, got {episodes!r}")
    out = []
    for i, e in enumerate(episodes):
        try:
            arr = np.asarray(e)
        except (ValueError, TypeError):  # e.g. a ragged inner list: no rectangular array
            raise OPEInputError(
                f"{name}: episode {i}: not an array of numbers with one length per axis"
            ) from None
        if arr.dtype.kind not in "biuf":
            raise OPEInputError(f"{name}: episode {i}: expected numbers, got dtype {arr.dtype}")
        if arr.ndim != ndim:
            raise OPEInputError(
                f"{name}: episode {i}: expected a {ndim}-D array, got shape {arr.shape}"
            )
        if arr.shape[0] == 0:
            raise OPEInputError(f"{name}: episode {i} is empty (0 steps)")
        out.append(arr)
    if not out:
        raise OPEInputError(f"{name} is empty: need at least one episode")
    return out


def _check_same_shape(
    ref_name: str, ref: list[np.ndarray], name: str, eps: list[np.ndarray]
) -> None:
    """Same number of episodes, and per episode the same number of steps, as the reference."""
    if len(eps) != len(ref):
        raise OPEInputError(f"{name} has {len(eps)} episodes but {ref_name} has {len(ref)}")
    for i, (a, b) in enumerate(zip(ref, eps)):
        if len(a) != len(b):
            raise OPEInputError(
                f"episode {i}: {ref_name} has {len(a)} steps but {name} has {len(b)} "
                f"(step {min(len(a), len(b))} is missing from one of them)"
            )


def _locate(eps: Sequence[np.ndarray], k: int) -> tuple[int, int]:
    """(episode, step) of row k of the concatenated episodes."""
    ends = np.cumsum([len(e) for e in eps])
    i = int(np.searchsorted(ends, k, side="right"))
    return i, k - int(ends[i] - len(eps[i]))


def _fail_at(name: str, eps: list[np.ndarray], bad_rows: npt.ArrayLike, problem: str) -> None:
    """Raise naming the first (episode, step) where ``bad_rows`` (over concatenated steps) holds."""
    hits = np.flatnonzero(bad_rows)
    if hits.size == 0:
        return
    i, t = _locate(eps, int(hits[0]))
    raise OPEInputError(f"{name}: episode {i}, step {t}: {problem} (got {eps[i][t]})")


def _rows(eps: list[np.ndarray]) -> np.ndarray:
    """All steps of all episodes, one row per step: (sum_i T_i, -1)."""
    flat = np.concatenate(eps)
    return flat.reshape(flat.shape[0], -1)


def _check_finite(name: str, eps: list[np.ndarray]) -> None:
    _fail_at(name, eps, ~np.isfinite(_rows(eps)).all(axis=1), "value is NaN or infinite")


def _check_probabilities(name: str, eps: list[np.ndarray], *, distributions: bool = False) -> None:
    """Finite, within [0, 1], and (for (T, n_actions) distributions) rows summing to 1."""
    rows = _rows(eps)
    _fail_at(name, eps, ~np.isfinite(rows).all(axis=1), "value is NaN or infinite")
    _fail_at(name, eps, ((rows < 0.0) | (rows > 1.0)).any(axis=1), "probability outside [0, 1]")
    if distributions:
        off = np.abs(rows.sum(axis=1) - 1.0) > SUM_TOL
        _fail_at(name, eps, off, f"action probabilities do not sum to 1 (tol {SUM_TOL:g})")


def _check_estimator(estimator: str) -> _Spec:
    one_of(estimator, ESTIMATORS, "estimator", OPEInputError)
    return _SPECS[estimator]


def check_settings(estimator: str, gamma: float, n_bootstrap: int) -> _Spec:
    """The estimator's spec, with gamma in [0, 1] and n_bootstrap >= 0 checked."""
    spec = _check_estimator(estimator)
    if not (isinstance(gamma, numbers.Real) and 0.0 <= gamma <= 1.0):
        raise OPEInputError(f"gamma must be a number in [0, 1], got {gamma!r}")
    if not isinstance(n_bootstrap, numbers.Integral) or n_bootstrap < 0:
        raise OPEInputError(f"n_bootstrap must be an integer >= 0, got {n_bootstrap!r}")
    return spec


def q_and_v(
    spec: _Spec,
    estimator: str,
    r: list[np.ndarray],
    q_values: Episodes | None,
    v_values: Episodes | None,
) -> tuple[FloatArray | None, FloatArray | None]:
    """Padded, checked Q(s_t, a_t) and V(s_t) of the doubly robust estimators (else None)."""
    if not spec.doubly_robust:
        return None, None
    if q_values is None or v_values is None:
        raise OPEInputError(
            f"estimator {estimator!r} needs q_values (Q(s_t, a_t)) and v_values (V(s_t)) "
            "per episode, e.g. from drive_il.ope.fqe.fit_fqe"
        )
    qs, vs = _ragged("q_values", q_values), _ragged("v_values", v_values)
    for name, eps in (("q_values", qs), ("v_values", vs)):
        _check_same_shape("rewards", r, name, eps)
        _check_finite(name, eps)
    return pad(qs), pad(vs)


def result_from_log_weights(
    rewards: list[np.ndarray],
    log_w: FloatArray,
    q: FloatArray | None,
    v: FloatArray | None,
    spec: _Spec,
    *,
    estimator: str,
    gamma: float,
    n_bootstrap: int,
    seed: int,
) -> OPEResult:
    """The estimate, its bootstrap interval and weight diagnostics from checked per-episode
    rewards and cumulative log weights (n, H)."""
    num, den = _statistics(pad(rewards), log_w, q, v, spec, float(gamma))
    ess, max_weight = _weight_diagnostics(log_w[:, -1])
    return OPEResult(
        value=float(_ratio_sum(np.ones((1, len(rewards))), num, den)[0]),
        ess=ess,
        ci=_bootstrap_ci(num, den, int(n_bootstrap), seed),
        max_weight=max_weight,
        n=len(rewards),
        estimator=estimator,
    )


# --------------------------------------------------------------------------- public API


def estimate(
    rewards: Episodes,
    behavior_probs: Episodes,
    target_probs: Episodes,
    *,
    estimator: str,
    gamma: float = 1.0,
    q_values: Episodes | None = None,
    v_values: Episodes | None = None,
    n_bootstrap: int = 200,
    seed: int = 0,
) -> OPEResult:
    """Off-policy estimate of the target policy's expected return from logged episodes.

    Args:
        rewards: per episode, 1-D array of r_t (episodes may have different lengths).
        behavior_probs: per episode, pi_b(a_t | s_t) of the logged actions; all > 0.
        target_probs: per episode, pi_e(a_t | s_t) of the logged actions.
        estimator: one of "is", "pdis", "wis", "wpdis", "dr", "wdr" (module docstring).
        gamma: discount in [0, 1].
        q_values: per episode Q(s_t, a_t); required by "dr" and "wdr", ignored otherwise.
        v_values: per episode V(s_t) = sum_a pi_e(a | s_t) Q(s_t, a); required by "dr", "wdr".
        n_bootstrap: bootstrap resamples over episodes for ``ci``; 0 skips it (ci = (nan, nan)).
        seed: seed of the bootstrap generator (the interval is deterministic given it).

    Raises:
        OPEInputError: on missing, empty, mismatched or invalid input, naming episode and step.
    """
    spec = check_settings(estimator, gamma, n_bootstrap)
    r = _ragged("rewards", rewards)
    pb = _ragged("behavior_probs", behavior_probs)
    pe = _ragged("target_probs", target_probs)
    _check_same_shape("rewards", r, "behavior_probs", pb)
    _check_same_shape("rewards", r, "target_probs", pe)
    _check_finite("rewards", r)
    _check_probabilities("behavior_probs", pb)
    _check_probabilities("target_probs", pe)
    _fail_at(
        "behavior_probs",
        pb,
        np.concatenate(pb) == 0.0,
        "the logged action has behavior probability 0, so the behavior policy cannot have taken it",
    )
    q, v = q_and_v(spec, estimator, r, q_values, v_values)
    return result_from_log_weights(
        r,
        log_weights(pb, pe),
        q,
        v,
        spec,
        estimator=estimator,
        gamma=gamma,
        n_bootstrap=n_bootstrap,
        seed=seed,
    )


def estimate_from_distributions(
    rewards: Episodes,
    behavior_dists: Episodes,
    target_dists: Episodes,
    actions: Episodes,
    *,
    estimator: str,
    gamma: float = 1.0,
    on_uncovered: Literal["raise", "report"] = "raise",
    q_values: Episodes | None = None,
    v_values: Episodes | None = None,
    n_bootstrap: int = 200,
    seed: int = 0,
) -> OPEResult:
    """:func:`estimate` from full action distributions, with a coverage check.

    Args:
        rewards: per episode, 1-D array of r_t.
        behavior_dists: per episode, (T, n_actions) pi_b(. | s_t); rows sum to 1.
        target_dists: per episode, (T, n_actions) pi_e(. | s_t); rows sum to 1.
        actions: per episode, (T,) integer logged actions a_t.
        on_uncovered: what to do where the target puts probability > 0 on an action the
            behavior gives probability 0 (importance sampling cannot see those actions, so every
            estimator here is biased there). "raise" raises :class:`CoverageError` naming the
            first such episode, step and action; "report" estimates anyway and sets
            ``uncovered_mass`` to the mean over logged steps of the target probability on
            uncovered actions.
        Other arguments: as in :func:`estimate`.
    """
    if on_uncovered not in ("raise", "report"):
        raise OPEInputError(f"on_uncovered must be 'raise' or 'report', got {on_uncovered!r}")
    _check_estimator(estimator)
    r = _ragged("rewards", rewards)
    bd = _ragged("behavior_dists", behavior_dists, ndim=2)
    td = _ragged("target_dists", target_dists, ndim=2)
    acts = _ragged("actions", actions)
    for name, eps in (("behavior_dists", bd), ("target_dists", td), ("actions", acts)):
        _check_same_shape("rewards", r, name, eps)
    n_actions = bd[0].shape[1]
    for name, eps in (("behavior_dists", bd), ("target_dists", td)):
        for i, e in enumerate(eps):
            if e.shape[1] != n_actions:
                raise OPEInputError(
                    f"{name}: episode {i}: {e.shape[1]} actions, but behavior_dists episode 0 "
                    f"has {n_actions}"
                )
        _check_probabilities(name, eps, distributions=True)
    for i, a in enumerate(acts):
        if a.dtype.kind not in "iu":
            raise OPEInputError(f"actions: episode {i}: expected integers, got dtype {a.dtype}")
    flat_a = np.concatenate(acts)
    _fail_at("actions", acts, (flat_a < 0) | (flat_a >= n_actions), f"not in [0, {n_actions})")

    flat_b, flat_t = np.concatenate(bd), np.concatenate(td)
    uncovered = (flat_t > 0.0) & (flat_b == 0.0)
    if on_uncovered == "raise" and uncovered.any():
        k, action = (int(x) for x in np.argwhere(uncovered)[0])
        i, t = _locate(r, k)
        raise CoverageError(
            f"coverage: episode {i}, step {t}: the target gives action {action} probability "
            f"{flat_t[k, action]:g} but the behavior gives it 0, so importance sampling cannot "
            "estimate the target there",
            "pass on_uncovered='report' to estimate anyway and report the uncovered target mass",
        )
    uncovered_mass = float(np.mean(np.sum(np.where(uncovered, flat_t, 0.0), axis=1)))

    def logged(dists: list[np.ndarray]) -> list[FloatArray]:
        return [d[np.arange(len(a)), a].astype(np.float64) for d, a in zip(dists, acts)]

    result = estimate(
        r,
        logged(bd),
        logged(td),
        estimator=estimator,
        gamma=gamma,
        q_values=q_values,
        v_values=v_values,
        n_bootstrap=n_bootstrap,
        seed=seed,
    )
    return dataclasses.replace(result, uncovered_mass=uncovered_mass)
