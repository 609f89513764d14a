"""Apprenticeship learning via inverse reinforcement learning (Abbeel & Ng 2004).

The reward is linear in a subset of the hand-crafted features,
``R(s, a) = w . phi_S(s, a)`` with ``phi_S`` the columns :attr:`ApprenticeshipConfig.features` of
:func:`drive_il.features.reward_features` (each optionally multiplied by a fixed scale, see
:attr:`ApprenticeshipConfig.feature_scales`). A policy is summarized by its discounted feature
expectations ``mu(pi) = E[sum_t gamma^t phi_S(s_t, a_t)]``, estimated by Monte Carlo over
``episodes`` rollouts; the expert's ``mu_E`` comes from the demonstrations' ``features`` arrays
with the same discount (an episode that ends early, e.g. in a crash, contributes nothing after
its last step).

Loop (``i = 0, 1, ...``, at most ``iterations`` policies):

* ``pi_0`` is the planner with a random unit reward (seeded by ``train(seed=...)``).
* **max-margin**: ``(w_i, t_i) = argmax_{||w||_2 <= B, t} t`` subject to
  ``w . mu_E >= w . mu_j + t`` for all ``j < i`` -- solved as the equivalent hard-margin SVM QP
  with ``scipy.optimize.nnls`` (an exact active-set solver, via Lawson & Hanson's least-distance
  reduction; :func:`max_margin_weights`), then certified against its dual,
  ``t = B * dist(mu_E, hull{mu_j})``; any disagreement or solver failure raises. (SLSQP was
  tried first and failed on most degenerate instances the loop produces.)
* **projection**: ``mu_bar_i = mu_bar_{i-1} + c (mu_i - mu_bar_{i-1})`` with
  ``c = (mu_i - mu_bar_{i-1}) . (mu_E - mu_bar_{i-1}) / ||mu_i - mu_bar_{i-1}||^2`` (clipped to
  [0, 1] so ``mu_bar`` stays in the convex hull under Monte Carlo noise), ``w_{i+1} = mu_E -
  mu_bar_i``, ``t_{i+1} = ||w_{i+1}||`` (:func:`projection_step`).
* ``pi_i`` = :class:`~drive_il.planners.ttc_vi.TTCPlanner` (the expert's own mechanism) with the
  reward ``w_i`` rescaled to ``||w|| = weight_bound`` and mapped into the full
  :data:`~drive_il.features.REWARD_FEATURES` vector (zeros elsewhere). ``collision`` is always
  one of the features: the planner avoids crashes only through that weight (no crash veto).
* Stop when the margin ``t <= eps * ||mu_E||`` ("converged"), when the projection makes no
  progress (``c = 0``: the new policy does not move ``mu_bar``; the next reward would repeat), or
  at the iteration cap.

Outputs (:class:`ApprenticeshipResult`): per-iteration records, the **best single policy** (the
``pi_i`` whose ``mu_i`` is closest to ``mu_E``) and the **mixture**: ``lambda`` on the simplex
minimizing ``||sum_i lambda_i mu_i - mu_E||`` (:func:`mixture_weights`).

Mixture semantics: Abbeel & Ng's mixture draws one ``pi_i`` per *episode*; its feature
expectations are exactly ``sum_i lambda_i mu_i``, but its action distribution is not a function
of the state (it depends on the hidden draw), which off-policy evaluation cannot use.
:class:`MixturePolicy` is the **per-step** mixture instead: at every state it acts by sampling
from ``pi(a|s) = sum_i lambda_i pi_i(a|s)`` and ``action_probs`` returns exactly that
distribution, so OPE sees the probabilities the policy actually acts with. Its feature
expectations generally differ from ``sum_i lambda_i mu_i``; :func:`train` measures them with
one more rollout batch (``ApprenticeshipResult.mixture_mu``) when
``ApprenticeshipConfig.measure_mixture`` is set. Components with ``lambda_i < 1e-6`` are
dropped (and the rest renormalized). The components share one lookahead simulation per
candidate action (the simulated states do not depend on the reward), so a K-component mixture
costs about one planner call plus K small value iterations per decision.

Rollout seeds: with ``paired_seeds`` (the default) every ``mu`` estimate rolls out on the
demonstrations' own reset seeds (common random numbers: an apprentice that drives like the
expert gets exactly ``mu_E`` when ``episodes`` equals the number of demonstrations, as the CLI
arranges); otherwise on fresh seeds from ``seed_base``. All training seeds stay below
:data:`drive_il.eval.EVAL_SEED_BASE`.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import optimize

from drive_il.envs import get_preset
from drive_il.errors import DriveILError
from drive_il.features import ttc_grid
from drive_il.planners.ttc_vi import (
    LinearReward,
    PlannerConfig,
    TTCPlanner,
    candidate_groups,
    grid_features,
    grid_transitions,
    lookahead_rollouts,
    q_to_probs,
    value_iteration,
)
from drive_il.policies import plain
from drive_il.seeds import EVAL_SEED_BASE
from drive_il.spaces import FEATURE_INDEX, N_ACTIONS, N_FEATURES, REWARD_FEATURES
from drive_il.types import ProbsPolicy, Trajectory

KIND = "apprenticeship"
VARIANTS = ("projection", "max-margin")
DEFAULT_FEATURES: tuple[str, ...] = tuple(
    n for n in REWARD_FEATURES if n not in ("on_road", "ttc_risk_left", "ttc_risk_right")
)
"""Lane/speed subset of :data:`~drive_il.features.REWARD_FEATURES` (with ``collision``): all but
on-road (always 1 on a highway) and the adjacent lanes' TTC risks."""
MIN_LAMBDA = 1e-6
"""Mixture components with a smaller weight are dropped from :class:`MixturePolicy`."""


# -- configuration -------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class ApprenticeshipConfig:
    """Apprenticeship-learning hyperparameters."""

    variant: str = "projection"
    """``projection`` (closed-form update) or ``max-margin`` (QP over all previous policies)."""
    iterations: int = 20
    """Cap on the number of policies pi_0 (random reward), pi_1, ... (one mu estimate each)."""
    eps: float = 0.01
    """Stop when the margin t <= eps * ||mu_E|| (relative, so independent of feature scale)."""
    episodes: int = 10
    """Rollouts per feature-expectation estimate mu(pi_i)."""
    gamma: float = 0.99
    """Discount of the feature expectations (expert and apprentice alike)."""
    preset: str = "fast"
    """Environment preset of the rollouts (should be the demonstrations' preset)."""
    features: tuple[str, ...] = DEFAULT_FEATURES
    """Reward features (names from REWARD_FEATURES); must include ``collision``."""
    feature_scales: tuple[tuple[str, float], ...] = ()
    """(name, scale) pairs: phi_name is multiplied by scale before anything else (e.g. to weigh
    the once-per-episode collision indicator against per-step features); others scale 1."""
    weight_bound: float = 1.0
    """B in ||w||_2 <= B (max-margin); every planner reward is rescaled to norm B. At planner
    temperature 0 the policy does not depend on B; with a softmax it sets the reward scale."""
    planner: PlannerConfig = PlannerConfig(lookahead_radius=50.0)
    """The inner planner (the experts' settings by default; the CLI copies the expert's)."""
    paired_seeds: bool = True
    """Roll out on the demonstrations' reset seeds (common random numbers) if True."""
    seed_base: int = 500_000
    """First fresh rollout seed (paired_seeds=False, or more episodes than demo seeds)."""
    measure_mixture: bool = True
    """Roll the final per-step mixture policy out once more to measure its actual mu."""

    @classmethod
    def fast(cls) -> ApprenticeshipConfig:
        """Tiny preset for tests: 3 policies, 2 rollouts each, on ``tiny``, short lookahead."""
        return cls(
            iterations=3,
            episodes=2,
            preset="tiny",
            planner=PlannerConfig(lookahead_steps=1, lookahead_radius=50.0),
        )

    def validate(self) -> None:
        if self.variant not in VARIANTS:
            raise DriveILError(f"unknown variant {self.variant!r}; choose from {VARIANTS}")
        if self.iterations < 1:
            raise DriveILError(f"iterations must be >= 1, got {self.iterations}")
        if self.episodes < 1:
            raise DriveILError(f"episodes must be >= 1, got {self.episodes}")
        if not 0.0 < self.gamma <= 1.0:
            raise DriveILError(f"gamma must lie in (0, 1], got {self.gamma}")
        if not self.eps >= 0.0:
            raise DriveILError(f"eps must be >= 0, got {self.eps}")
        if not (self.weight_bound > 0.0 and math.isfinite(self.weight_bound)):
            raise DriveILError(f"weight_bound must be a positive number, got {self.weight_bound}")
        get_preset(self.preset)
        feature_columns(self.features)
        names = [n for n, _ in self.feature_scales]
        if len(set(names)) != len(names):
            raise DriveILError(f"feature_scales name a feature twice: {names}")
        scales = dict(self.feature_scales)
        unknown = set(scales) - set(self.features)
        if unknown:
            raise DriveILError(f"feature_scales for features not in use: {sorted(unknown)}")
        if any(not (s > 0 and math.isfinite(s)) for s in scales.values()):
            raise DriveILError("feature scales must be positive numbers")
        if not 0 <= self.seed_base < EVAL_SEED_BASE:
            raise DriveILError(f"seed_base must lie in [0, {EVAL_SEED_BASE}) (training range)")

    def scales(self) -> np.ndarray:
        """Per-feature multipliers, aligned with :attr:`features`."""
        s = dict(self.feature_scales)
        return np.array([float(s.get(n, 1.0)) for n in self.features])

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (lists, no tuples) that survives ``torch.load(weights_only=True)``."""
        d = dataclasses.asdict(self)
        d["features"] = list(self.features)
        d["feature_scales"] = [[str(n), float(s)] for n, s in self.feature_scales]
        d["planner"] = dataclasses.asdict(self.planner)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ApprenticeshipConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        if "features" in kw:
            kw["features"] = tuple(str(n) for n in kw["features"])
        if "feature_scales" in kw:
            kw["feature_scales"] = tuple((str(n), float(s)) for n, s in kw["feature_scales"])
        if "planner" in kw:
            kw["planner"] = planner_config_from_dict(kw["planner"])
        return cls(**kw)


def parse_feature_scales(text: str) -> tuple[tuple[str, float], ...]:
    """``"collision=26,speed=2"`` -> ``(("collision", 26.0), ("speed", 2.0))`` (empty: none).

    Abbeel & Ng's guarantee assumes features of one range (phi in [0, 1]^k); the collision
    indicator fires at most once an episode while per-step features sum over the horizon, so its
    share of ``||mu - mu_E||`` is tiny. ``collision=sum_{t<H} gamma^t`` (26.0 for gamma 0.99 and
    the fast preset's H = 30 decisions) gives every feature the same largest mu."""
    out: list[tuple[str, float]] = []
    for item in (x.strip() for x in text.split(",")):
        if not item:
            continue
        name, sep, value = item.partition("=")
        try:
            scale = float(value) if sep else float("nan")
        except ValueError:
            scale = float("nan")
        if not name.strip() or not (scale > 0 and math.isfinite(scale)):
            raise DriveILError(
                f"bad feature scale {item!r}: expected NAME=S with S a positive number"
            )
        out.append((name.strip(), scale))
    return tuple(out)  # a name given twice is rejected by ApprenticeshipConfig.validate


def planner_config_from_dict(d: dict[str, Any]) -> PlannerConfig:
    names = {f.name for f in dataclasses.fields(PlannerConfig)}
    return PlannerConfig(**{k: v for k, v in d.items() if k in names})


def feature_columns(features: Sequence[str]) -> np.ndarray:
    """Column indices of ``features`` in REWARD_FEATURES, after validating the names."""
    features = list(features)
    unknown = [n for n in features if n not in FEATURE_INDEX]
    if unknown:
        raise DriveILError(
            f"unknown reward feature(s) {unknown}; known: {', '.join(REWARD_FEATURES)}"
        )
    if len(set(features)) != len(features):
        raise DriveILError(f"duplicate reward features in {features}")
    if "collision" not in features:
        raise DriveILError(
            "the reward features must include 'collision': the planner avoids crashes only "
            "through its reward"
        )
    return np.array([FEATURE_INDEX[n] for n in features], dtype=int)


# -- pure math -----------------------------------------------------------------------------------
def discounted_sum(features: np.ndarray, gamma: float) -> np.ndarray:
    """``sum_t gamma^t phi_t`` of one episode's features (T, k) -> (k,)."""
    f = np.asarray(features, dtype=float)
    return (gamma ** np.arange(f.shape[0])) @ f


def feature_expectations(
    feature_arrays: Sequence[np.ndarray],
    gamma: float,
    columns: np.ndarray | None = None,
    scales: np.ndarray | None = None,
) -> np.ndarray:
    """Monte Carlo ``mu = mean_episodes sum_t gamma^t phi_t[columns] * scales``.

    Every array must be (T, N_FEATURES) -- features in REWARD_FEATURES order; a different
    width (e.g. a dataset written with another feature set) raises DriveILError.
    """
    arrays = list(feature_arrays)
    if not arrays:
        raise DriveILError("no episodes to estimate feature expectations from")
    sums = []
    for i, f in enumerate(arrays):
        f = np.asarray(f, dtype=float)
        if f.ndim != 2 or f.shape[1] != N_FEATURES:
            raise DriveILError(
                f"episode {i}: features have shape {f.shape}, expected (T, {N_FEATURES}) "
                f"(REWARD_FEATURES: {', '.join(REWARD_FEATURES)})"
            )
        if not np.isfinite(f).all():
            raise DriveILError(f"episode {i}: non-finite features")
        sums.append(discounted_sum(f, gamma))
    mu = np.mean(sums, axis=0)
    if columns is not None:
        mu = mu[columns]
    if scales is not None:
        mu = mu * scales
    return mu


def _check_vectors(mu_e: np.ndarray, mus: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mu_e = np.asarray(mu_e, dtype=float)
    mus = np.atleast_2d(np.asarray(mus, dtype=float))
    if mu_e.ndim != 1 or mus.ndim != 2 or mus.shape[0] == 0 or mus.shape[1] != mu_e.size:
        raise DriveILError(
            f"feature expectations must be mu_E (k,) and mus (n>=1, k); got {mu_e.shape}, "
            f"{mus.shape}"
        )
    if not (np.isfinite(mu_e).all() and np.isfinite(mus).all()):
        raise DriveILError("non-finite feature expectations")
    return mu_e, mus


def projection_step(
    mu_bar: np.ndarray, mu_new: np.ndarray, mu_e: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Abbeel & Ng's projection update: ``(mu_bar_i, w_{i+1}, t_{i+1}, c)``.

    ``mu_bar_i = mu_bar + c (mu_new - mu_bar)``, ``c = (mu_new - mu_bar) . (mu_E - mu_bar) /
    ||mu_new - mu_bar||^2`` clipped to [0, 1] (the orthogonal projection of ``mu_E`` onto the
    segment [mu_bar, mu_new]); ``w = mu_E - mu_bar_i``; ``t = ||w||``. ``c = 0`` when
    ``mu_new == mu_bar``.
    """
    mu_e, both = _check_vectors(mu_e, np.stack([np.asarray(mu_bar), np.asarray(mu_new)]))
    mu_bar, mu_new = both
    d = mu_new - mu_bar
    dd = float(d @ d)
    c = 0.0 if dd <= 1e-300 else float(np.clip(d @ (mu_e - mu_bar) / dd, 0.0, 1.0))
    mu_bar_new = mu_bar + c * d
    w = mu_e - mu_bar_new
    return mu_bar_new, w, float(np.linalg.norm(w)), c


def _ldp_nnls(
    mus: np.ndarray, mu_e: np.ndarray, maxiter: int | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Lawson & Hanson's least-distance program ``min ||v|| s.t. D v >= 1`` (rows of ``D`` the
    scaled ``mu_E - mu_j``) through one NNLS, ``u = argmin_{u >= 0} ||[D^T; 1^T] u - e_{k+1}||``.

    Returns ``(u, r, D, scale)``, ``r`` the NNLS residual: ``r = 0`` means the program is
    infeasible (mu_E in the hull, ``u`` is then the convex combination); otherwise
    ``v = -r[:k] / r[k]`` solves it and ``u / sum(u)`` are the weights of the hull point closest
    to mu_E (Lawson & Hanson 1974, ch. 23).
    """
    n, k = mus.shape
    d = mu_e[None, :] - mus
    scale = float(np.abs(d).max())
    if scale == 0.0:  # every mu_j equals mu_E
        return np.full(n, 1.0 / n), np.zeros(k + 1), d, 1.0
    ds = d / scale
    e = np.vstack([ds.T, np.ones((1, n))])
    f = np.zeros(k + 1)
    f[-1] = 1.0
    try:
        u, _ = optimize.nnls(e, f, maxiter=maxiter)
    except (RuntimeError, ValueError) as err:
        raise DriveILError(f"QP solver (scipy NNLS) failed: {err}") from None
    if not np.isfinite(u).all() or u.sum() <= 0:
        raise DriveILError("QP solver (scipy NNLS) returned a degenerate solution")
    return u, e @ u - f, ds, scale


def _check_simplex_optimal(lam: np.ndarray, ds: np.ndarray, tol: float) -> None:
    """First-order optimality of ``lam`` for ``min_{simplex} ||ds^T lam||^2`` (ds scaled)."""
    if lam.min() < -1e-12 or abs(lam.sum() - 1.0) > 1e-9:
        raise DriveILError(f"mixture-weight QP returned a point off the simplex: {lam}")
    g = 2.0 * ds @ (ds.T @ lam)
    if g.min() < float(lam @ g) - tol:
        raise DriveILError("mixture-weight QP stopped at a non-optimal point (KKT check failed)")


def mixture_weights(
    mus: np.ndarray, mu_e: np.ndarray, *, maxiter: int | None = None, tol: float = 1e-8
) -> tuple[np.ndarray, float]:
    """``lambda = argmin_{lambda in simplex} ||mus^T lambda - mu_E||`` and that distance.

    Solved exactly (active set) with ``scipy.optimize.nnls`` through the least-distance
    reduction of :func:`_ldp_nnls`, then checked: on the simplex and first-order optimal
    (``g_j >= lambda . g`` for every vertex j, ``g`` the gradient; tolerance ``tol`` on the
    problem scaled to max |entry| 1). DriveILError on solver failure or a failed check.
    (SLSQP, tried first, failed on most of the degenerate instances this loop produces, e.g.
    duplicate policies or the speed one-hots summing to a constant.)
    """
    mu_e, m = _check_vectors(mu_e, mus)
    if m.shape[0] == 1:
        return np.ones(1), float(np.linalg.norm(m[0] - mu_e))
    u, _, ds, _ = _ldp_nnls(m, mu_e, maxiter)
    lam = np.clip(u, 0.0, None) / u.sum()
    _check_simplex_optimal(lam, ds, tol)
    return lam, float(np.linalg.norm(m.T @ lam - mu_e))


def max_margin_weights(
    mu_e: np.ndarray,
    mus: np.ndarray,
    bound: float = 1.0,
    *,
    maxiter: int | None = None,
    tol: float = 1e-4,
    floor: float = 1e-6,
) -> tuple[np.ndarray, float]:
    """Abbeel & Ng's max-margin step: ``argmax_{||w||_2 <= bound, t} t`` s.t.
    ``w . mu_E >= w . mu_j + t`` for every row ``mu_j`` of ``mus``; returns ``(w, t)``.

    For ``t > 0`` this is the hard-margin SVM ``min ||v||^2`` s.t. ``v . (mu_E - mu_j) >= 1``
    (``w = bound v / ||v||``, ``t = bound / ||v||``), a quadratic program solved exactly with
    ``scipy.optimize.nnls`` (Lawson & Hanson's LDP reduction, :func:`_ldp_nnls`). The answer is
    certified, else DriveILError (never a silently wrong ``w``): the returned ``t`` is the
    margin ``w`` actually achieves, ``min_j w . (mu_E - mu_j)``, and it must equal
    ``bound * ||mu_E - mus^T lambda||`` for simplex weights ``lambda`` that pass the optimality
    check of :func:`mixture_weights` -- by weak duality no feasible ``w`` can beat that, so
    equality proves optimality (relative tolerance ``tol``). When ``mu_E`` lies
    in the convex hull of the ``mu_j`` no ``w`` separates it: the value is ``t = 0``, attained
    by ``w = 0``, which is returned; so is a hull distance below ``floor`` times the problem's
    scale (max |mu_E - mu_j| entry), where the SVM form is too ill-conditioned to certify.
    """
    mu_e, m = _check_vectors(mu_e, mus)
    if not (bound > 0 and math.isfinite(bound)):
        raise DriveILError(f"max-margin QP: the weight bound must be positive, got {bound}")
    k = mu_e.size
    u, r, ds, scale = _ldp_nnls(m, mu_e, maxiter)
    lam = np.clip(u, 0.0, None) / u.sum()
    _check_simplex_optimal(lam, ds, 1e-8)
    dist = float(np.linalg.norm(ds.T @ lam))  # scaled hull distance
    if dist <= floor:
        return np.zeros(k), 0.0  # mu_E (numerically) in the hull: no separating direction
    if not r[-1] < 0:
        raise DriveILError("max-margin QP: inconsistent NNLS residual (no separating w)")
    # v = -r[:k] / r[-1] solves the SVM form; only its direction matters (and dividing by the
    # tiny r[-1] of a nearly-inside mu_E would only add round-off to its length).
    v = r[:k]
    nv = float(np.linalg.norm(v))
    if not (np.isfinite(v).all() and nv > 0):
        raise DriveILError("max-margin QP returned degenerate weights")
    w = bound * v / nv
    t = float(((mu_e[None, :] - m) @ w).min())  # the margin w achieves (original units)
    if abs(t - bound * dist * scale) > tol * bound * dist * scale + 1e-9 * bound * scale:
        raise DriveILError(
            f"max-margin QP disagrees with its dual: t = {t:.6g}, bound * hull distance = "
            f"{bound * dist * scale:.6g}"
        )
    return w, t


def full_weights(
    w: np.ndarray, columns: np.ndarray, scales: np.ndarray, bound: float = 1.0
) -> np.ndarray:
    """The planner's weight vector over REWARD_FEATURES for subset weights ``w``: rescaled to
    ``||w|| = bound`` (zero stays zero), times the feature scales, zeros off the subset."""
    w = np.asarray(w, dtype=float)
    n = float(np.linalg.norm(w))
    w = w * (bound / n) if n > 0 else w
    out = np.zeros(N_FEATURES)
    out[columns] = w * scales
    return out


# -- policies ------------------------------------------------------------------------------------
def multi_q_values(env: Any, weights: np.ndarray, cfg: PlannerConfig) -> np.ndarray:
    """Q(s, .) of the TTC planner for K linear rewards at once: (K, N_ACTIONS).

    Same computation as :meth:`TTCPlanner.q_values` with ``LinearReward(weights[k])`` for each
    k, but the TTC grid, its features and the lookahead simulations (which do not depend on the
    reward) are computed once.
    """
    env = getattr(env, "unwrapped", env)
    wt = np.atleast_2d(np.asarray(weights, dtype=float))  # (K, F)
    n_k = wt.shape[0]
    grid = ttc_grid(env)
    shape = grid.shape
    nxt = grid_transitions(shape)
    phi = grid_features(env, grid, nxt).reshape(-1, N_ACTIONS, N_FEATURES)
    r = phi @ wt.T  # (S, A, K)
    n_v, n_l, n_t = shape
    t_idx = np.broadcast_to(np.arange(n_t), shape).reshape(-1)
    done = (grid.reshape(-1) >= 1.0) | (t_idx == n_t - 1)
    nxt2 = nxt.reshape(-1, N_ACTIONS)
    qs, vs = [], []
    for k in range(n_k):
        q, v = value_iteration(r[..., k], nxt2, done, cfg.gamma, n_t, soft=cfg.soft_vi)
        qs.append(q)
        vs.append(v)
    out = np.zeros((n_k, N_ACTIONS))
    if cfg.lookahead_steps <= 0:
        s0 = np.ravel_multi_index(
            (env.vehicle.speed_index, env.vehicle.target_lane_index[2], 0), shape
        )
        for k in range(n_k):
            out[k] = qs[k][s0]
        return out
    ro = lookahead_rollouts(env, cfg, shape, candidate_groups(env))
    for a in range(N_ACTIONS):
        total = np.zeros(n_k)
        disc = 1.0
        for f in ro.phi[a, : ro.steps[a]]:  # same summation order as TTCPlanner.lookahead_q
            total += disc * (wt @ f)
            disc *= cfg.gamma
        if not ro.crashed[a]:
            total += disc * np.array([v[ro.end[a]] for v in vs])
        out[:, a] = total
    return out


class MixturePolicy(ProbsPolicy):
    """Per-step mixture ``pi(a|s) = sum_k lambda_k pi_k(a|s)`` of TTC planners with linear
    rewards ``weights[k]`` (over REWARD_FEATURES); ``act`` samples from exactly that
    distribution (see the module doc on per-step vs per-episode mixtures)."""

    def __init__(
        self,
        weights: np.ndarray,
        lambdas: np.ndarray,
        cfg: PlannerConfig,
        name: str = "apprenticeship-mixture",
    ) -> None:
        w = np.atleast_2d(np.asarray(weights, dtype=float))
        lam = np.asarray(lambdas, dtype=float).reshape(-1)
        if w.shape != (lam.size, N_FEATURES):
            raise DriveILError(
                f"mixture: weights {w.shape} do not match {lam.size} components x {N_FEATURES}"
            )
        if lam.size == 0 or (lam < 0).any() or not np.isfinite(lam).all() or lam.sum() <= 0:
            raise DriveILError(f"mixture: invalid weights lambda = {lam}")
        keep = lam >= MIN_LAMBDA
        self.weights = w[keep]
        self.lambdas = lam[keep] / lam[keep].sum()
        self.cfg = cfg
        self.name = name

    def component_probs(self, env: Any) -> np.ndarray:
        """(K, N_ACTIONS) action distributions of the components."""
        q = multi_q_values(env, self.weights, self.cfg)
        return np.stack([q_to_probs(qk, self.cfg.temperature) for qk in q])

    def action_probs(self, obs: np.ndarray, env: Any) -> np.ndarray:
        p = self.lambdas @ self.component_probs(env)
        return p / p.sum()


def planner_policy(weights: np.ndarray, cfg: PlannerConfig, name: str) -> TTCPlanner:
    """The TTC planner with the linear reward ``weights`` (over REWARD_FEATURES)."""
    return TTCPlanner(LinearReward(tuple(float(x) for x in weights)), cfg, name=name)


# -- training ------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class IterationRecord:
    """One policy ``pi_i`` of the loop."""

    index: int
    w: list[float]
    """Subset weights (cfg.features order) whose planner is pi_i (random unit vector for i=0)."""
    planner_w: list[float]
    """The same as the planner's full REWARD_FEATURES vector (rescaled, feature scales applied)."""
    margin: float
    """t_i: the margin of w_i given pi_0..pi_{i-1} (NaN for pi_0)."""
    mu: list[float]
    """mu(pi_i) estimate."""
    distance: float
    """||mu_i - mu_E||."""
    rel_distance: float
    """||mu_i - mu_E|| / ||mu_E||."""
    margin_after: float
    """Margin after adding mu_i: the stopping statistic (hull distance for max-margin,
    ||mu_E - mu_bar_i|| for projection)."""
    hull_distance: float
    """Distance from mu_E to the convex hull of mu_0..mu_i (the best mixture so far)."""
    crash_rate: float
    mean_return: float
    wall_time_s: float
    projection_coef: float = float("nan")
    """c of the projection update (projection variant)."""


@dataclasses.dataclass
class ApprenticeshipResult:
    """What :func:`train` learned; :meth:`mixture_policy` / :meth:`best_policy` act."""

    config: ApprenticeshipConfig
    mu_expert: np.ndarray
    records: list[IterationRecord]
    stop_reason: str
    lambdas: np.ndarray
    """Mixture weights over all records (simplex)."""
    mixture_distance: float
    """||sum_i lambda_i mu_i - mu_E||: the per-episode mixture's distance."""
    rollout_seeds: list[int]
    n_demos: int
    wall_time_s: float
    seed: int
    mixture_mu: np.ndarray | None = None
    """Measured mu of the per-step :class:`MixturePolicy` (None when not measured)."""
    default_policy: str = "mixture"
    """What :func:`policy_from_checkpoint` returns: ``mixture`` or ``best``."""

    @property
    def best_index(self) -> int:
        return int(np.argmin([r.distance for r in self.records]))

    @property
    def mixture_measured_distance(self) -> float:
        if self.mixture_mu is None:
            return float("nan")
        return float(np.linalg.norm(self.mixture_mu - self.mu_expert))

    def best_policy(self, name: str = "apprenticeship-best") -> TTCPlanner:
        r = self.records[self.best_index]
        return planner_policy(np.asarray(r.planner_w), self.config.planner, name)

    def mixture_policy(self, name: str = "apprenticeship-mixture") -> MixturePolicy:
        w = np.array([r.planner_w for r in self.records])
        return MixturePolicy(w, self.lambdas, self.config.planner, name=name)

    def episode_mixture(self, name: str = "apprenticeship") -> list[tuple[float, TTCPlanner]]:
        """Abbeel & Ng's mixture as ``(lambda_k, pi_k)`` pairs: one ``pi_k`` is drawn per
        episode with probability ``lambda_k`` and followed throughout, so every per-episode
        expectation (mu, return, crash rate) is the lambda-weighted mean of the components'.
        The components and weights are those of :meth:`mixture_policy`."""
        mix = self.mixture_policy()
        return [
            (float(lam), planner_policy(w, self.config.planner, f"{name}-component{k}"))
            for k, (lam, w) in enumerate(zip(mix.lambdas, mix.weights))
        ]

    def policy(self, which: str | None = None, name: str | None = None) -> ProbsPolicy | TTCPlanner:
        which = which or self.default_policy
        if which == "mixture":
            return self.mixture_policy(name or "apprenticeship-mixture")
        if which == "best":
            return self.best_policy(name or "apprenticeship-best")
        raise DriveILError(f"unknown apprenticeship policy {which!r}; choose mixture or best")

    def summary(self) -> dict[str, Any]:
        norm_e = float(np.linalg.norm(self.mu_expert))
        b = self.records[self.best_index]
        return {
            "variant": self.config.variant,
            "iterations": len(self.records),
            "stop_reason": self.stop_reason,
            "final_margin": self.records[-1].margin_after,
            "best_iteration": b.index,
            "best_distance": b.distance,
            "best_rel_distance": b.rel_distance,
            "mixture_distance": self.mixture_distance,
            "mixture_rel_distance": self.mixture_distance / max(norm_e, 1e-12),
            "mixture_measured_rel_distance": self.mixture_measured_distance / max(norm_e, 1e-12),
            "mixture_components": int((self.lambdas >= MIN_LAMBDA).sum()),
            "best_w": dict(zip(self.config.features, b.w)),
            "demos": self.n_demos,
            "episodes_per_estimate": len(self.rollout_seeds),
            "wall_time_s": self.wall_time_s,
        }

    # -- persistence -----------------------------------------------------------------------
    def payload(self) -> dict[str, Any]:
        """Checkpoint content: plain str/int/float/list/dict/None only."""
        return {
            "name": f"apprenticeship-{self.config.variant}",
            "config": self.config.to_dict(),
            "reward_features": list(REWARD_FEATURES),
            "mu_expert": [float(x) for x in self.mu_expert],
            "records": [plain(dataclasses.asdict(r)) for r in self.records],
            "stop_reason": self.stop_reason,
            "lambdas": [float(x) for x in self.lambdas],
            "mixture_distance": float(self.mixture_distance),
            "mixture_mu": None if self.mixture_mu is None else [float(x) for x in self.mixture_mu],
            "rollout_seeds": [int(s) for s in self.rollout_seeds],
            "n_demos": int(self.n_demos),
            "wall_time_s": float(self.wall_time_s),
            "seed": int(self.seed),
            "default_policy": self.default_policy,
        }

    def save(self, path: str | Path, policy: str | None = None) -> Path:
        """Write a ``kind="apprenticeship"`` checkpoint; ``policy`` (mixture | best) sets what
        loading it returns."""
        from drive_il.policies import save_checkpoint

        which = policy or self.default_policy
        if which not in ("mixture", "best"):
            raise DriveILError(f"unknown apprenticeship policy {which!r}; choose mixture or best")
        return save_checkpoint(path, KIND, {**self.payload(), "default_policy": which})

    @classmethod
    def from_payload(cls, ckpt: dict[str, Any]) -> ApprenticeshipResult:
        try:
            if list(ckpt["reward_features"]) != list(REWARD_FEATURES):
                raise DriveILError(
                    "apprenticeship checkpoint was written with other reward features "
                    f"({len(ckpt['reward_features'])} vs {N_FEATURES})"
                )
            recs = [IterationRecord(**r) for r in ckpt["records"]]
            mm = ckpt.get("mixture_mu")
            return cls(
                config=ApprenticeshipConfig.from_dict(ckpt["config"]),
                mu_expert=np.asarray(ckpt["mu_expert"], dtype=float),
                records=recs,
                stop_reason=str(ckpt["stop_reason"]),
                lambdas=np.asarray(ckpt["lambdas"], dtype=float),
                mixture_distance=float(ckpt["mixture_distance"]),
                rollout_seeds=[int(s) for s in ckpt["rollout_seeds"]],
                n_demos=int(ckpt["n_demos"]),
                wall_time_s=float(ckpt["wall_time_s"]),
                seed=int(ckpt["seed"]),
                mixture_mu=None if mm is None else np.asarray(mm, dtype=float),
                default_policy=str(ckpt.get("default_policy", "mixture")),
            )
        except (KeyError, TypeError, ValueError) as e:
            if isinstance(e, DriveILError):
                raise
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise DriveILError(f"corrupt apprenticeship checkpoint: {first}") from None


def policy_from_checkpoint(
    ckpt: dict[str, Any], name: str | None = None
) -> ProbsPolicy | TTCPlanner:
    """Rebuild the saved policy (the mixture, or the best single planner if saved so)."""
    res = ApprenticeshipResult.from_payload(ckpt)
    label = name or str(ckpt.get("name", KIND))
    return res.policy(res.default_policy, name=label)


def rollout_seeds(cfg: ApprenticeshipConfig, demos: Sequence[Trajectory], seed: int) -> list[int]:
    """Seeds of every mu estimate: the demos' seeds (paired) then fresh ones, ``cfg.episodes``."""
    seeds: list[int] = []
    if cfg.paired_seeds:
        for tr in demos:
            s = int(tr.seed)
            if s >= EVAL_SEED_BASE:
                raise DriveILError(
                    f"demonstration seed {s} lies in the evaluation range (>= {EVAL_SEED_BASE})"
                )
            if s not in seeds:
                seeds.append(s)
        seeds = seeds[: cfg.episodes]
    base = cfg.seed_base + 10_000 * (seed % 40)
    j = 0
    while len(seeds) < cfg.episodes:
        if base + j not in seeds:
            seeds.append(base + j)
        j += 1
    if max(seeds) >= EVAL_SEED_BASE:
        raise DriveILError(f"rollout seeds must stay below {EVAL_SEED_BASE}")
    return seeds


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def train(
    cfg: ApprenticeshipConfig,
    demos: Sequence[Trajectory],
    *,
    seed: int,
    workers: int = 1,
    progress: bool = False,
) -> ApprenticeshipResult:
    """Run apprenticeship learning against the demonstrations (see the module doc)."""
    from drive_il.data.rollout import collect

    t_start = time.perf_counter()
    cfg.validate()
    demos = list(demos)
    if not demos or sum(len(tr.features) for tr in demos) == 0:
        raise DriveILError("empty dataset: no demonstration steps to learn from")
    cols = feature_columns(cfg.features)
    scales = cfg.scales()
    mu_e = feature_expectations([tr.features for tr in demos], cfg.gamma, cols, scales)
    norm_e = float(np.linalg.norm(mu_e))
    if norm_e <= 0:
        raise DriveILError("the expert's feature expectations are all zero")
    seeds = rollout_seeds(cfg, demos, seed)
    rng = np.random.default_rng(seed)
    k = len(cols)

    def estimate(planner_w: np.ndarray, i: int) -> tuple[np.ndarray, float, float]:
        pol = planner_policy(planner_w, cfg.planner, f"apprentice-{i}")
        eps = collect(
            pol, cfg.preset, seeds, workers=workers, progress=progress, desc=f"iteration {i}"
        )
        mu = feature_expectations([e.trajectory.features for e in eps], cfg.gamma, cols, scales)
        crash = float(np.mean([e.stats["crashed"] for e in eps]))
        ret = float(np.mean([e.stats["return"] for e in eps]))
        return mu, crash, ret

    w = rng.normal(size=k)
    w /= np.linalg.norm(w)
    margin = float("nan")
    mus: list[np.ndarray] = []
    records: list[IterationRecord] = []
    mu_bar: np.ndarray | None = None
    stop = "iteration cap"
    for i in range(cfg.iterations):
        t0 = time.perf_counter()
        pw = full_weights(w, cols, scales, cfg.weight_bound)
        mu, crash, ret = estimate(pw, i)
        mus.append(mu)
        coef = float("nan")
        if cfg.variant == "projection":
            if mu_bar is None:
                mu_bar = mu.copy()
                w_next = mu_e - mu_bar
                t_next = float(np.linalg.norm(w_next))
            else:
                mu_bar, w_next, t_next, coef = projection_step(mu_bar, mu, mu_e)
        else:
            w_next, t_next = max_margin_weights(mu_e, np.array(mus), cfg.weight_bound)
            t_next /= cfg.weight_bound  # a distance in mu units, comparable with projection
        _, hull = mixture_weights(np.array(mus), mu_e)
        dist = float(np.linalg.norm(mu - mu_e))
        rec = IterationRecord(
            index=i,
            w=[float(x) for x in w],
            planner_w=[float(x) for x in pw],
            margin=margin,
            mu=[float(x) for x in mu],
            distance=dist,
            rel_distance=dist / norm_e,
            margin_after=float(t_next),
            hull_distance=float(hull),
            crash_rate=crash,
            mean_return=ret,
            wall_time_s=time.perf_counter() - t0,
            projection_coef=coef,
        )
        records.append(rec)
        if progress:
            _log(
                f"[apprenticeship {cfg.variant}] iter {i}: margin {margin:.4g} -> "
                f"{t_next:.4g}, ||mu_i - mu_E|| {dist:.4g} (rel {dist / norm_e:.3f}), "
                f"hull rel {hull / norm_e:.3f}, crash {crash:.2f}"
            )
        if t_next <= cfg.eps * norm_e:
            stop = "converged"
            break
        if cfg.variant == "projection" and i > 0 and coef <= 0.0:
            stop = "no progress"  # mu_bar did not move: the next reward would repeat w_i
            break
        if cfg.variant == "max-margin" and any(np.array_equal(mu, m) for m in mus[:-1]):
            stop = "no progress"  # a repeated mu gives the same QP, hence the same policy
            break
        if not np.isfinite(w_next).all() or float(np.linalg.norm(w_next)) == 0.0:
            stop = "converged"
            break
        w, margin = np.asarray(w_next, dtype=float), float(t_next)
    lam, mix_dist = mixture_weights(np.array(mus), mu_e)
    result = ApprenticeshipResult(
        config=cfg,
        mu_expert=mu_e,
        records=records,
        stop_reason=stop,
        lambdas=lam,
        mixture_distance=mix_dist,
        rollout_seeds=seeds,
        n_demos=len(demos),
        wall_time_s=0.0,
        seed=int(seed),
    )
    if cfg.measure_mixture:
        mix = result.mixture_policy()
        if len(mix.lambdas) == 1:  # one component: the mixture is that planner
            j = int(np.argmax(lam))
            result.mixture_mu = np.asarray(records[j].mu)
        else:
            eps = collect(
                mix, cfg.preset, seeds, workers=workers, progress=progress, desc="mixture"
            )
            result.mixture_mu = feature_expectations(
                [e.trajectory.features for e in eps], cfg.gamma, cols, scales
            )
    result.wall_time_s = time.perf_counter() - t_start
    if progress:
        s = result.summary()
        _log(
            f"[apprenticeship {cfg.variant}] stop: {stop}; best iter {s['best_iteration']} rel "
            f"{s['best_rel_distance']:.3f}; mixture rel {s['mixture_rel_distance']:.3f} "
            f"(per-step mixture measured {s['mixture_measured_rel_distance']:.3f})"
        )
    return result


# -- CLI glue ------------------------------------------------------------------------------------
def _add(parser: argparse.ArgumentParser, *flags: str, **kw: Any) -> None:
    """Add an option unless the caller's parser already has it (shared flags)."""
    if any(f in parser._option_string_actions for f in flags):
        return
    parser.add_argument(*flags, **kw)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``drive-il train apprenticeship``."""
    d = ApprenticeshipConfig()
    _add(parser, "--expert", default="fast", help="expert style (experts/NAME.toml)")
    _add(
        parser,
        "--demos",
        default=None,
        help="dataset directory of demonstrations; default: "
        "collect --episodes greedy expert episodes on seeds --seed ...",
    )
    _add(parser, "--variant", default=d.variant, choices=VARIANTS, help="algorithm variant")
    _add(parser, "--iterations", type=int, default=d.iterations, help="cap on policies pi_i")
    _add(
        parser,
        "--episodes",
        type=int,
        default=d.episodes,
        help="rollouts per feature-expectation estimate (and demos collected)",
    )
    _add(parser, "--eps", type=float, default=d.eps, help="stop when margin <= eps * ||mu_E||")
    _add(parser, "--gamma", type=float, default=d.gamma, help="feature-expectation discount")
    _add(
        parser,
        "--features",
        default=",".join(d.features),
        help="comma-separated reward features (must include collision)",
    )
    _add(
        parser,
        "--feature-scales",
        default="",
        help="NAME=S,...: multiply feature NAME by S in mu and in the planner reward "
        "(e.g. collision=26: the collision indicator as large as a per-step feature)",
    )
    _add(parser, "--preset", default="fast", help="environment preset")
    _add(parser, "--seed", type=int, default=0, help="first demo seed and the algorithm's seed")
    _add(parser, "--workers", type=int, default=1, help="rollout worker processes")
    _add(
        parser,
        "--policy",
        default="mixture",
        choices=("mixture", "best"),
        help="what the saved model acts as",
    )
    _add(parser, "--out", required=True, help="model file to write")
    _add(parser, "--quiet", action="store_true", help="no per-iteration output")


def config_from_args(args: argparse.Namespace, **fields: Any) -> ApprenticeshipConfig:
    """The validated config of the flags ``drive-il train apprenticeship`` and
    ``scripts/bench_apprenticeship.py`` share (``--iterations --eps --episodes --gamma --preset
    --feature-scales``), plus ``fields``."""
    cfg = ApprenticeshipConfig(
        iterations=args.iterations,
        eps=args.eps,
        episodes=args.episodes,
        gamma=args.gamma,
        preset=args.preset,
        feature_scales=parse_feature_scales(str(getattr(args, "feature_scales", ""))),
        **fields,
    )
    cfg.validate()
    return cfg


def run(args: argparse.Namespace) -> dict[str, Any]:
    """``drive-il train apprenticeship``: demos -> train -> save; returns the summary."""
    from drive_il.experts import load_spec

    spec = load_spec(args.expert)
    get_preset(args.preset)
    if args.episodes < 1:
        raise DriveILError(f"--episodes must be >= 1, got {args.episodes}")
    if args.iterations < 1:
        raise DriveILError(f"--iterations must be >= 1, got {args.iterations}")
    features = tuple(f.strip() for f in str(args.features).split(",") if f.strip())
    cfg = config_from_args(
        args,
        variant=args.variant,
        features=features,
        planner=dataclasses.replace(spec.planner_config, temperature=0.0),
    )
    quiet = bool(getattr(args, "quiet", False))
    workers = int(getattr(args, "workers", 1))
    if args.demos:
        from drive_il.data import load_dataset

        demos, meta = load_dataset(args.demos)
        if meta.get("preset") not in (None, args.preset):
            raise DriveILError(
                f"{args.demos} was collected on preset {meta.get('preset')!r}, not {args.preset!r}"
            )
    else:
        from drive_il.data.rollout import collect
        from drive_il.experts import load_expert

        seeds = list(range(args.seed, args.seed + args.episodes))
        if seeds[0] < 0 or seeds[-1] >= EVAL_SEED_BASE:
            raise DriveILError(f"demonstration seeds must lie in [0, {EVAL_SEED_BASE})")
        expert = load_expert(args.expert)
        demos = [
            e.trajectory
            for e in collect(
                expert, args.preset, seeds, workers=workers, progress=not quiet, desc="demos"
            )
        ]
    res = train(cfg, demos, seed=args.seed, workers=workers, progress=not quiet)
    path = res.save(args.out, policy=args.policy)
    out = {"out": str(path), "expert": spec.name, "policy": args.policy, **res.summary()}
    out["best_w"] = {k: round(v, 4) for k, v in out["best_w"].items()}
    return out
