"""The policy of every reward learner: the expert's planner (TTC-grid value iteration plus
lookahead on simulator copies, :class:`~drive_il.planners.ttc_vi.TTCPlanner`) scoring with a
learned reward; a per-step mixture of such planners; and the feature expectations that compare
a policy with the demonstrator.

**Feature expectations** (Abbeel & Ng 2004): ``mu(pi) = E[sum_t gamma^t phi_S(s_t, a_t)]`` over
a feature subset ``S`` (optionally scaled), estimated by Monte Carlo over episodes
(:func:`feature_expectations`; an episode that ends early, e.g. in a crash, contributes nothing
after its last step). The demonstrator's ``mu_E`` comes from the demonstrations' stored
``features``; a policy's from rollouts (:func:`rollout_mu`) on seeds from :func:`rollout_seeds`,
by default the demonstrations' own reset seeds (common random numbers: a policy that drives like
the demonstrator gets exactly ``mu_E``).

**Per-step mixture** (:class:`PlannerMixture`): ``pi(a|s) = sum_k lambda_k pi_k(a|s)`` over
planners with linear rewards ``w_k``. ``act`` samples from exactly that distribution, so
off-policy evaluation sees the probabilities the policy acts with. (Abbeel & Ng's mixture draws
one ``pi_k`` per *episode* instead; its feature expectations are exactly ``sum_k lambda_k mu_k``
but its action distribution is not a function of the state.) The components share one lookahead
simulation per candidate action (:func:`multi_q_values`: the simulated states do not depend on the
reward), so K components cost about one planner call plus K small value iterations a decision.

Light to import: the planner (highway-env) is imported when a policy is built or acts.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from drive_il.errors import DriveILError
from drive_il.planners.config import LinearReward, PlannerConfig, q_to_probs
from drive_il.seeds import EVAL_SEED_BASE
from drive_il.spaces import N_ACTIONS, N_FEATURES, REWARD_FEATURES
from drive_il.types import Policy, ProbsPolicy

if TYPE_CHECKING:
    from drive_il.data.rollout import Episode
    from drive_il.planners.ttc_vi import RewardFn, TTCPlanner

FeatureMap = Callable[[np.ndarray], np.ndarray]
"""Per-step features (T, N_FEATURES) -> per-step values (T, d) that feature expectations sum
instead of the features themselves (e.g. a reward network's last hidden layer)."""

MIN_LAMBDA = 1e-6
"""Mixture components with a smaller weight are dropped from :class:`PlannerMixture`."""


# -- policies ------------------------------------------------------------------------------------
def planner_policy(reward: RewardFn | np.ndarray, cfg: PlannerConfig, name: str) -> TTCPlanner:
    """The TTC planner scoring with ``reward``: a reward function (features (..., k) ->
    rewards (...)), or a weight vector over REWARD_FEATURES (the linear reward)."""
    from drive_il.planners.ttc_vi import TTCPlanner

    if not callable(reward):
        reward = LinearReward(tuple(float(x) for x in np.asarray(reward).reshape(-1)))
    return TTCPlanner(reward, cfg, name=name)


def multi_q_values(env: Any, weights: np.ndarray, cfg: PlannerConfig) -> np.ndarray:
    """Q(s, .) of the TTC planner for K linear rewards at once: (K, N_ACTIONS).

    Same computation as :meth:`TTCPlanner.q_values` with ``LinearReward(weights[k])`` for each
    k, but the TTC grid, its features and the lookahead simulations (which do not depend on the
    reward) are computed once.
    """
    from drive_il.features import grid_features, ttc_grid
    from drive_il.planners.ttc_vi import (
        candidate_groups,
        grid_transitions,
        lookahead_rollouts,
    )
    from drive_il.planners.vi import value_iteration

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


class PlannerMixture(ProbsPolicy):
    """Per-step mixture ``pi(a|s) = sum_k lambda_k pi_k(a|s)`` of TTC planners with linear
    rewards ``weights[k]`` (over REWARD_FEATURES); ``act`` samples from exactly that
    distribution (see the module doc on per-step and per-episode mixtures). Components with
    ``lambda_k <`` :data:`MIN_LAMBDA` are dropped and the rest renormalized."""

    def __init__(
        self,
        weights: np.ndarray,
        lambdas: np.ndarray,
        cfg: PlannerConfig,
        name: str = "planner-mixture",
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

    def components(self, name: str) -> list[tuple[float, TTCPlanner]]:
        """The mixture as ``(lambda_k, pi_k)`` pairs, the planners named ``NAME-componentK``."""
        return [
            (float(lam), planner_policy(w, self.cfg, f"{name}-component{k}"))
            for k, (lam, w) in enumerate(zip(self.lambdas, self.weights))
        ]


# -- feature expectations ------------------------------------------------------------------------
def discounted_sum(features: np.ndarray, gamma: float) -> np.ndarray:
    """``sum_t gamma^t phi_t`` of one episode's features (T, k) -> (k,)."""
    f = np.asarray(features, dtype=float)
    return (gamma ** np.arange(f.shape[0])) @ f


def feature_expectations(
    feature_arrays: Sequence[np.ndarray],
    gamma: float,
    columns: np.ndarray | None = None,
    scales: np.ndarray | None = None,
    *,
    feature_map: FeatureMap | None = None,
) -> np.ndarray:
    """Monte Carlo ``mu = mean_episodes sum_t gamma^t phi_t[columns] * scales``, or with a
    ``feature_map`` ``g`` (per-step features (T, N_FEATURES) -> (T, d), e.g. a reward network's
    embedding) ``mean_episodes sum_t gamma^t g(phi)_t`` (``columns`` and ``scales`` then index
    and scale ``g``'s output).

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
        sums.append(discounted_sum(f if feature_map is None else feature_map(f), gamma))
    mu = np.mean(sums, axis=0)
    if columns is not None:
        mu = mu[columns]
    if scales is not None:
        mu = mu * scales
    return mu


def rollout_seeds(
    demo_seeds: Sequence[int], n: int, *, seed: int, paired: bool = True, seed_base: int = 500_000
) -> list[int]:
    """``n`` reset seeds for a policy's mu estimates: the demonstrations' own seeds first (when
    ``paired``; common random numbers), then fresh ones from ``seed_base + 10000 (seed % 40)``
    (``seed`` the training seed). All stay below the evaluation seeds."""
    seeds: list[int] = []
    if paired:
        for s in (int(x) for x in demo_seeds):
            if s >= EVAL_SEED_BASE:
                raise DriveILError(
                    f"demonstration seed {s} lies in the evaluation range (>= {EVAL_SEED_BASE})"
                )
            if s not in seeds:
                seeds.append(s)
        seeds = seeds[:n]
    base = seed_base + 10_000 * (seed % 40)
    j = 0
    while len(seeds) < n:
        if base + j not in seeds:
            seeds.append(base + j)
        j += 1
    if max(seeds) >= EVAL_SEED_BASE:
        raise DriveILError(f"rollout seeds must stay below {EVAL_SEED_BASE}")
    return seeds


def rollout_mu(
    policy: Policy,
    preset: str,
    seeds: Sequence[int],
    gamma: float,
    columns: np.ndarray | None = None,
    scales: np.ndarray | None = None,
    *,
    workers: int = 1,
    progress: bool = False,
    desc: str | None = None,
    feature_map: FeatureMap | None = None,
) -> tuple[np.ndarray, list[Episode]]:
    """A policy's feature expectations from one rollout per seed (see
    :func:`feature_expectations`), and the episodes."""
    from drive_il.data.rollout import collect

    eps = collect(policy, preset, seeds, workers=workers, progress=progress, desc=desc)
    arrays = [e.trajectory.features for e in eps]
    mu = feature_expectations(arrays, gamma, columns, scales, feature_map=feature_map)
    return mu, eps
