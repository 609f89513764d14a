"""Apprenticeship learning via inverse reinforcement learning (Abbeel & Ng 2004).

The reward is linear in a subset of the hand-crafted features,
``R(s, a) = w . phi_S(s, a)`` with ``phi_S`` the columns :attr:`ApprenticeshipConfig.features` of
the per-step features (each optionally multiplied by a fixed scale,
:attr:`ApprenticeshipConfig.feature_scales`). A policy is summarized by its discounted feature
expectations ``mu(pi) = E[sum_t gamma^t phi_S(s_t, a_t)]``, estimated by Monte Carlo over
``episodes`` rollouts; the expert's ``mu_E`` comes from the demonstrations' ``features`` arrays
with the same discount (:mod:`drive_il.algos.reward.planner_policy`).

Loop (``i = 0, 1, ...``, at most ``iterations`` policies):

* ``pi_0`` is the planner with a random unit reward (seeded by ``train(seed=...)``).
* **max-margin**: ``(w_i, t_i) = argmax_{||w||_2 <= B, t} t`` subject to
  ``w . mu_E >= w . mu_j + t`` for all ``j < i`` (an exactly solved, certified QP:
  :func:`~drive_il.algos.reward.feature_matching.max_margin_weights`).
* **projection**: ``mu_bar_i = mu_bar_{i-1} + c (mu_i - mu_bar_{i-1})`` with
  ``c = (mu_i - mu_bar_{i-1}) . (mu_E - mu_bar_{i-1}) / ||mu_i - mu_bar_{i-1}||^2`` (clipped to
  [0, 1] so ``mu_bar`` stays in the convex hull under Monte Carlo noise), ``w_{i+1} = mu_E -
  mu_bar_i``, ``t_{i+1} = ||w_{i+1}||``
  (:func:`~drive_il.algos.reward.feature_matching.projection_step`).
* ``pi_i`` = the expert's planner (:class:`~drive_il.planners.ttc_vi.TTCPlanner`) with the reward
  ``w_i`` rescaled to ``||w|| = weight_bound`` and mapped into the full feature vector (zeros
  elsewhere). ``collision`` is always one of the features: the planner avoids crashes only
  through that weight (no crash veto).
* Stop when the margin ``t <= eps * ||mu_E||`` ("converged"), when the projection makes no
  progress (``c = 0``: the new policy does not move ``mu_bar``; the next reward would repeat), or
  at the iteration cap.

Outputs: per-iteration records, the **best single policy** (the ``pi_i`` whose ``mu_i`` is
closest to ``mu_E``) and the **mixture**: ``lambda`` on the simplex minimizing
``||sum_i lambda_i mu_i - mu_E||``
(:func:`~drive_il.algos.reward.feature_matching.mixture_weights`), acted as the per-step mixture
:class:`~drive_il.algos.reward.planner_policy.PlannerMixture` (what off-policy evaluation can
use; Abbeel & Ng draw one ``pi_i`` per episode, :meth:`Apprentice.episode_mixture`). Its actual
feature expectations generally differ from ``sum_i lambda_i mu_i``; with ``measure_mixture`` one
more rollout batch measures them. :attr:`ApprenticeshipConfig.policy` says which of the two the
model acts as.

Rollout seeds: with ``paired_seeds`` (the default) every ``mu`` estimate rolls out on the
demonstrations' own reset seeds (common random numbers: an apprentice that drives like the expert
gets exactly ``mu_E`` when ``episodes`` equals the number of demonstrations); otherwise on fresh
seeds from ``seed_base``, in the rollout band (:mod:`drive_il.seeds`).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from drive_il.algos.base import Demos, Result, at_least, check_finite_fields, records_curve, require
from drive_il.algos.reward.model import feature_columns, full_weights
from drive_il.errors import DriveILError, one_of
from drive_il.planners.config import PlannerConfig, planner_field
from drive_il.seeds import EVAL_SEED_BASE
from drive_il.spaces import N_FEATURES, REWARD_FEATURES

if TYPE_CHECKING:
    from drive_il.algos.reward.planner_policy import PlannerMixture
    from drive_il.data.rollout import Episode
    from drive_il.planners.ttc_vi import TTCPlanner
    from drive_il.types import Policy

NAME = "apprenticeship"
VARIANTS = ("projection", "max-margin")
POLICIES = ("mixture", "best")
DEFAULT_FEATURES: tuple[str, ...] = tuple(
    n for n in REWARD_FEATURES if n not in ("on_road", "ttc_risk_left", "ttc_risk_right")
)
"""Lane/speed subset of the reward features (with ``collision``): all but on-road (always 1 on a
highway) and the adjacent lanes' TTC risks."""


# -- configuration -------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class ApprenticeshipConfig:
    """Apprenticeship-learning hyperparameters."""

    variant: Literal["projection", "max-margin"] = "projection"
    """``projection`` (closed-form update) or ``max-margin`` (QP over all previous policies)."""
    iterations: int = 12
    """Cap on the number of policies pi_0 (random reward), pi_1, ... (one mu estimate each)."""
    eps: float = 0.01
    """Stop when the margin t <= eps * ||mu_E|| (relative, so independent of feature scale)."""
    episodes: int = dataclasses.field(default=12, metadata={"flags": ("--mu-episodes",)})
    """Rollouts per feature-expectation estimate mu(pi_i), on the demonstrations' seeds first
    (the bench caps it at the demonstration budget)."""
    gamma: float = 0.99
    """Discount of the feature expectations (expert and apprentice alike)."""
    features: tuple[str, ...] = DEFAULT_FEATURES
    """Reward features (names from REWARD_FEATURES); must include ``collision``."""
    feature_scales: tuple[tuple[str, float], ...] = (("collision", 26.0),)
    """(name, scale) pairs: phi_name is multiplied by scale in mu and in the planner reward;
    others scale 1. Abbeel & Ng's guarantee assumes features of one range, but the collision
    indicator fires at most once an episode while per-step features sum over the horizon H:
    ``collision = sum_{t<H} gamma^t`` gives every feature the same largest mu (26 for gamma 0.99
    and the fast preset's 30 decisions; see ``reports/apprenticeship-fast-collision26-12``)."""
    weight_bound: float = 1.0
    """B in ||w||_2 <= B (max-margin); every planner reward is rescaled to norm B. At planner
    temperature 0 the policy does not depend on B; with a softmax it sets the reward scale."""
    planner: PlannerConfig = planner_field()
    """The inner planner (the experts' settings)."""
    paired_seeds: bool = True
    """Roll out on the demonstrations' reset seeds (common random numbers) if True."""
    seed_base: int = 500_000
    """First fresh rollout seed (paired_seeds=False, or more episodes than demo seeds)."""
    measure_mixture: bool = True
    """Roll the final per-step mixture policy out once more to measure its actual mu."""
    policy: Literal["mixture", "best"] = "mixture"
    """What the trained model acts as: the per-step ``mixture`` or the ``best`` single policy."""

    @classmethod
    def fast(cls) -> ApprenticeshipConfig:
        """Tiny setting for tests: 3 policies, 2 rollouts each, a short lookahead."""
        return cls(
            iterations=3,
            episodes=2,
            planner=PlannerConfig.tiny(),
        )

    def validate(self) -> None:
        check_finite_fields(self)
        one_of(self.variant, VARIANTS, "variant")
        one_of(self.policy, POLICIES, "apprenticeship policy")
        at_least(self, 1, "iterations", "episodes")
        require(0.0 < self.gamma <= 1.0, f"gamma must lie in (0, 1], got {self.gamma}")
        require(self.eps >= 0.0, f"eps must be >= 0, got {self.eps}")
        require(self.weight_bound > 0.0, f"weight_bound must be > 0, got {self.weight_bound}")
        self.planner.validate()
        feature_columns(self.features)
        names = [n for n, _ in self.feature_scales]
        require(len(set(names)) == len(names), f"feature_scales name a feature twice: {names}")
        unknown = set(names) - set(self.features)
        require(not unknown, f"feature_scales for features not in use: {sorted(unknown)}")
        require(
            all(s > 0 for _, s in self.feature_scales),
            f"feature scales must be positive numbers, got {list(self.feature_scales)}",
        )
        require(
            0 <= self.seed_base < EVAL_SEED_BASE,
            f"seed_base must lie in [0, {EVAL_SEED_BASE}) (training range)",
        )

    def scales(self) -> np.ndarray:
        """Per-feature multipliers, aligned with :attr:`features`."""
        s = dict(self.feature_scales)
        return np.array([float(s.get(n, 1.0)) for n in self.features])


def for_budget(cfg: ApprenticeshipConfig, budget: int) -> ApprenticeshipConfig:
    """The bench's sizing: no more rollouts per mu estimate than demonstrations (paired)."""
    return dataclasses.replace(cfg, episodes=min(budget, cfg.episodes))


# -- what is learned -----------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class IterationRecord:
    """One policy ``pi_i`` of the loop (saved as a plain dict in ``Result.records``)."""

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


@dataclasses.dataclass(frozen=True, eq=False)
class Apprentice:
    """The policies apprenticeship learning yields: one planner reward per iteration
    (``planner_w`` (K, N_FEATURES)), the mixture weights ``lambdas`` (K,) and the ``best``
    iteration; ``planner`` is their planner configuration."""

    planner_w: np.ndarray
    lambdas: np.ndarray
    best: int
    planner: PlannerConfig

    def __post_init__(self) -> None:
        k = len(self.lambdas)
        if self.planner_w.shape != (k, N_FEATURES) or not 0 <= self.best < max(k, 1):
            raise DriveILError(
                f"apprenticeship model: {self.planner_w.shape} rewards, {k} mixture weights, "
                f"best iteration {self.best}"
            )

    def best_policy(self, name: str = "apprenticeship-best") -> TTCPlanner:
        from drive_il.algos.reward.planner_policy import planner_policy

        return planner_policy(self.planner_w[self.best], self.planner, name)

    def mixture_policy(self, name: str = "apprenticeship-mixture") -> PlannerMixture:
        from drive_il.algos.reward.planner_policy import PlannerMixture

        return PlannerMixture(self.planner_w, self.lambdas, self.planner, name=name)

    def episode_mixture(self, name: str = NAME) -> list[tuple[float, TTCPlanner]]:
        """Abbeel & Ng's mixture as ``(lambda_k, pi_k)`` pairs: one ``pi_k`` is drawn per
        episode with probability ``lambda_k`` and followed throughout, so every per-episode
        expectation (mu, return, crash rate) is the lambda-weighted mean of the components'.
        The components and weights are those of :meth:`mixture_policy`."""
        return self.mixture_policy().components(name)

    def policy(self, which: str, name: str | None = None) -> Policy:
        one_of(which, POLICIES, "apprenticeship policy")
        if which == "mixture":
            return self.mixture_policy(name or "apprenticeship-mixture")
        return self.best_policy(name or "apprenticeship-best")

    def model(self) -> dict[str, Any]:
        """Plain data: the rewards (:func:`~drive_il.algos.reward.model.reward_state`), the
        weights, the best iteration and the planner."""
        from drive_il.algos.reward.model import reward_state
        from drive_il.checkpoints import plain
        from drive_il.planners.config import LinearReward

        return {
            "rewards": [reward_state(LinearReward(tuple(map(float, w)))) for w in self.planner_w],
            "lambdas": [float(x) for x in self.lambdas],
            "best": int(self.best),
            "planner": plain(dataclasses.asdict(self.planner)),
        }

    @classmethod
    def from_model(cls, model: dict[str, Any]) -> Apprentice:
        from drive_il.algos.base import config_from_dict
        from drive_il.algos.reward.model import reward_from_state
        from drive_il.planners.config import LinearReward

        rewards = [reward_from_state(d) for d in model["rewards"]]
        if not all(isinstance(r, LinearReward) for r in rewards):
            raise DriveILError("apprenticeship model: its rewards must be linear")
        return cls(
            planner_w=np.array([r.w for r in rewards if isinstance(r, LinearReward)]).reshape(
                -1, N_FEATURES
            ),
            lambdas=np.asarray(model["lambdas"], dtype=float).reshape(-1),
            best=int(model["best"]),
            planner=config_from_dict(PlannerConfig, model["planner"]),
        )


# -- training ------------------------------------------------------------------------------------
def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def train(
    cfg: ApprenticeshipConfig,
    demos: Demos,
    *,
    seed: int,
    progress: bool = False,
    workers: int = 1,
) -> Result:
    """Run apprenticeship learning against the demonstrations (see the module doc); rollouts on
    ``demos.preset``."""
    from drive_il.algos.reward.feature_matching import (
        max_margin_weights,
        mixture_weights,
        projection_step,
    )
    from drive_il.algos.reward.planner_policy import (
        feature_expectations,
        planner_policy,
        rollout_mu,
        rollout_seeds,
    )
    from drive_il.checkpoints import plain

    t_start = time.perf_counter()
    cfg.validate()
    trajs = demos.trajectories
    if not trajs or sum(len(tr.features) for tr in trajs) == 0:
        raise DriveILError("empty dataset: no demonstration steps to learn from")
    cols = feature_columns(cfg.features)
    scales = cfg.scales()
    mu_e = feature_expectations([tr.features for tr in trajs], cfg.gamma, cols, scales)
    norm_e = float(np.linalg.norm(mu_e))
    if norm_e <= 0:
        raise DriveILError("the expert's feature expectations are all zero")
    seeds = rollout_seeds(
        [tr.seed for tr in trajs] if cfg.paired_seeds else [],
        cfg.episodes,
        seed=seed,
        paired=cfg.paired_seeds,
        seed_base=cfg.seed_base,
    )
    rng = np.random.default_rng(seed)
    k = len(cols)
    env_steps = 0

    def measure(policy: Policy, desc: str) -> tuple[np.ndarray, list[Episode]]:
        nonlocal env_steps
        mu, eps = rollout_mu(
            policy,
            demos.preset,
            seeds,
            cfg.gamma,
            cols,
            scales,
            workers=workers,
            progress=progress,
            desc=desc,
        )
        env_steps += sum(len(e.trajectory) for e in eps)
        return mu, eps

    def estimate(planner_w: np.ndarray, i: int) -> tuple[np.ndarray, float, float]:
        pol = planner_policy(planner_w, cfg.planner, f"apprentice-{i}")
        mu, eps = measure(pol, f"iteration {i}")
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
    best = int(np.argmin([r.distance for r in records]))
    app = Apprentice(np.array([r.planner_w for r in records]), lam, best, cfg.planner)
    mixture_mu: np.ndarray | None = None
    if cfg.measure_mixture:
        mix = app.mixture_policy()
        if len(mix.lambdas) == 1:  # one component: the mixture is that planner
            mixture_mu = np.asarray(records[int(np.argmax(lam))].mu)
        else:
            mixture_mu, _ = measure(mix, "mixture")
    measured = float("nan") if mixture_mu is None else float(np.linalg.norm(mixture_mu - mu_e))
    b = records[best]
    stats = {
        "variant": cfg.variant,
        "iterations": len(records),
        "stop_reason": stop,
        "final_margin": records[-1].margin_after,
        "best_iteration": b.index,
        "best_distance": b.distance,
        "best_rel_distance": b.rel_distance,
        "mixture_distance": mix_dist,
        "mixture_rel_distance": mix_dist / max(norm_e, 1e-12),
        "mixture_measured_rel_distance": measured / max(norm_e, 1e-12),
        "mixture_components": int(len(app.mixture_policy().lambdas)),
        "best_w": dict(zip(cfg.features, b.w)),
        "episodes_per_estimate": len(seeds),
    }
    if progress:
        _log(
            f"[apprenticeship {cfg.variant}] stop: {stop}; best iter {b.index} rel "
            f"{b.rel_distance:.3f}; mixture rel {stats['mixture_rel_distance']:.3f} "
            f"(per-step mixture measured {stats['mixture_measured_rel_distance']:.3f})"
        )
    model = {
        **app.model(),
        "policy": cfg.policy,
        "mu_expert": [float(x) for x in mu_e],
        "mixture_mu": None if mixture_mu is None else [float(x) for x in mixture_mu],
        "rollout_seeds": [int(s) for s in seeds],
    }
    return Result(
        algo=NAME,
        policy=app.policy(cfg.policy),
        config=cfg,
        model=model,
        train_time_s=time.perf_counter() - t_start,
        demos=len(trajs),
        demo_steps=demos.steps,
        expert_labels=demos.steps,
        env_steps=env_steps,
        stats=stats,
        records=[plain(dataclasses.asdict(r)) for r in records],
    )


def load_policy(model: dict[str, Any], name: str) -> Policy:
    """The saved mixture, or the best single planner (the model's ``policy``)."""
    which = str(model["policy"])
    one_of(which, POLICIES, "apprenticeship policy")
    return Apprentice.from_model(model).policy(which, name)


# -- the bench's hooks ---------------------------------------------------------------------------
def bench_curves(res: Result) -> list[dict[str, Any]]:
    """Convergence: each iteration's relative distance ||mu_i - mu_E|| / ||mu_E||."""
    return records_curve(
        res,
        "apprenticeship_convergence",
        "index",
        "rel_distance",
        xlabel="iteration",
        ylabel="||mu_i - mu_E|| / ||mu_E||",
        label=res.config.variant,
    )


def bench_tables(res: Result) -> dict[str, list[dict[str, Any]]]:
    """The best iteration's recovered weights (cfg.features order, rounded)."""
    b = res.records[int(res.model["best"])]
    weights = dict(zip(res.config.features, np.round(b["w"], 3)))
    return {"apprenticeship_weights": [{"iteration": b["index"], **weights}]}
