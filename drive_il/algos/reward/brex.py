"""Bayesian REX (Brown, Coleman, Srinivasan & Niekum 2020, "Safe imitation learning via fast
Bayesian reward inference from preferences") over a linear reward on the hand-crafted features,
sampled by Metropolis-Hastings on the unit sphere (:mod:`~drive_il.algos.reward.mcmc`).

Preferences
-----------
The input is a ranking: trajectories, each with a score, better scores preferred
(:class:`Ranked`). Every pair whose scores differ by more than ``margin`` is one preference
``tau_i > tau_j``. A ranked ladder of demonstrators (a list of trajectory groups, best last)
plugs in as scores = the group index (:func:`ladder`). :func:`train` builds one from the
demonstrations plus rollouts of noisy versions of the demonstrating expert
(``expert:NAME+eps=E`` for every ``E`` in :attr:`BREXConfig.noise`, on the demonstrations' own
reset seeds), scored by the environment's return (``rank_by="return"``) or by the noise level
(``rank_by="noise"``: the demonstrations best, then increasing epsilon, as D-REX ranks).

Likelihood
----------
Bradley-Terry over all pairs with the trajectories' feature counts ``Phi_i = sum_t s_F *
phi_F(s_t, a_t)`` (discount ``value_gamma``), precomputed once, so one evaluation for C chains is
a (M, k) x (k, C) product::

    log P(P | w) = sum_{(i > j)} beta w . Phi_i - log(exp(beta w . Phi_i) + exp(beta w . Phi_j))

with ``||w|| = 1`` and a uniform prior on the sphere (Brown's ``bayesianrex`` code).

The paper's second variant samples the last-layer weights of a trained T-REX network over its
frozen penultimate-layer embedding: ``feature_source="trex"`` is the hook for it and is refused
until the T-REX learner exists (the ranking issue).

Light to import: torch and the simulator load when rollouts run or a policy acts.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from drive_il.algos.base import Demos, Result, require
from drive_il.algos.reward.apprenticeship import DEFAULT_FEATURES
from drive_il.algos.reward.model import subset_scales
from drive_il.algos.reward.posterior import (
    SamplerConfig,
    bench_curves,
    bench_tables,
    chains_posterior,
    describe,
    posterior_policy,
    posterior_result,
    random_feature_expectations,
    run_sampler,
    validate_posterior_fields,
)
from drive_il.errors import DriveILError
from drive_il.planners.config import PlannerConfig, planner_field

__all__ = ["bench_curves", "bench_tables", "describe", "load_policy", "train"]

if TYPE_CHECKING:
    from drive_il.planners.ttc_vi import TTCPlanner
    from drive_il.types import Trajectory

RANK_BY = ("return", "noise")
FEATURE_SOURCES = ("hand", "trex")


@dataclasses.dataclass(frozen=True)
class BREXConfig:
    """Bayesian REX hyperparameters."""

    beta: float = 1.0
    """Bradley-Terry confidence: P(i > j) = sigmoid(beta w . (Phi_i - Phi_j)), ||w|| = 1."""
    noise: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0)
    """Epsilons of the noisy expert variants whose rollouts join the demonstrations' ranking."""
    noise_episodes: int = 0
    """Rollouts per noise level (0: as many as demonstrations), on the demonstrations' seeds."""
    rank_by: Literal["return", "noise"] = "return"
    """Score of a trajectory: its environment ``return``, or its ``noise`` level (D-REX)."""
    margin: float = 0.0
    """Pairs whose scores differ by this much or less are not preferences."""
    feature_source: Literal["hand", "trex"] = "hand"
    """Feature counts: the ``hand``-crafted features, or a T-REX network's last-layer embedding
    (``trex``: pending the T-REX learner)."""
    features: tuple[str, ...] = DEFAULT_FEATURES
    """Reward features (names from REWARD_FEATURES); must include ``collision``."""
    feature_scales: tuple[tuple[str, float], ...] = (("collision", 10.0),)
    """(name, scale) pairs: phi_name is multiplied by scale (others 1; see birl)."""
    policy: Literal["mean", "map"] = "mean"
    """What the model drives with: the posterior ``mean`` direction or the ``map`` sample."""
    sampler: SamplerConfig = dataclasses.field(
        default_factory=lambda: SamplerConfig(chains=4, samples=25_000, burn_in=2_000),
        metadata={"flag_prefix": "mcmc-"},
    )
    """The Metropolis-Hastings sampler."""
    planner: PlannerConfig = planner_field()
    """The planner of the policy and of the noisy expert variants' rollouts."""
    value_gamma: float = 1.0
    """Discount of the feature counts (1: undiscounted episode sums, like the return)."""
    random_episodes: int = 5
    """Random-policy rollouts whose feature expectations normalize the EVD (0: none)."""

    @classmethod
    def fast(cls) -> BREXConfig:
        """Tiny setting for tests."""
        return cls(
            noise=(0.5, 1.0),
            noise_episodes=1,
            sampler=SamplerConfig(chains=2, samples=300, burn_in=100),
            planner=PlannerConfig.tiny(),
            random_episodes=1,
        )

    def validate(self) -> None:
        validate_posterior_fields(self)
        require(self.rank_by in RANK_BY, f"unknown rank_by {self.rank_by!r}; choose {RANK_BY}")
        require(
            self.feature_source in FEATURE_SOURCES,
            f"unknown feature_source {self.feature_source!r}; choose from {FEATURE_SOURCES}",
        )
        require(
            self.feature_source == "hand",
            "feature_source trex (the T-REX network's embedding) is pending the T-REX learner",
        )
        require(len(self.noise) > 0, "noise needs at least one epsilon level")
        bad = [e for e in self.noise if not 0.0 < e <= 1.0]
        require(not bad, f"noise levels must lie in (0, 1], got {bad}")
        require(len(set(self.noise)) == len(self.noise), f"noise levels repeat: {self.noise}")
        require(self.noise_episodes >= 0, f"noise_episodes must be >= 0, got {self.noise_episodes}")
        require(self.margin >= 0, f"margin must be >= 0, got {self.margin}")


# -- preferences ---------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class Ranked:
    """Trajectories with scores (higher preferred): ``counts`` (M, k) their feature counts on
    the scaled subset, ``scores`` (M,), ``labels`` (M,) where each came from."""

    counts: np.ndarray
    scores: np.ndarray
    labels: tuple[str, ...]

    def __post_init__(self) -> None:
        m = len(self.labels)
        if self.counts.ndim != 2 or self.counts.shape[0] != m or self.scores.shape != (m,):
            raise DriveILError(f"inconsistent ranking arrays for {m} trajectories")
        if not (np.isfinite(self.counts).all() and np.isfinite(self.scores).all()):
            raise DriveILError("ranking feature counts or scores are not finite")

    def pairs(self, margin: float = 0.0) -> np.ndarray:
        """(P, 2) index pairs (better, worse) of every two trajectories whose scores differ by
        more than ``margin``."""
        i, j = np.nonzero(self.scores[:, None] - self.scores[None, :] > margin)
        return np.stack([i, j], axis=1)


def ladder(
    groups: Sequence[Sequence[Trajectory]],
    columns: np.ndarray,
    scales: np.ndarray,
    gamma: float,
    labels: Sequence[str] | None = None,
) -> Ranked:
    """A strict ranking of trajectory groups, worst first (a ranked ladder of demonstrators):
    every trajectory scored by its group's index."""
    from drive_il.algos.reward.planner_policy import feature_expectations

    counts, scores, names = [], [], []
    for g, trajs in enumerate(groups):
        for tr in trajs:
            counts.append(feature_expectations([tr.features], gamma, columns, scales))
            scores.append(float(g))
            names.append(labels[g] if labels else f"rank{g}")
    if len(set(scores)) < 2:
        raise DriveILError("a ranking needs trajectories of at least two ranks")
    return Ranked(np.array(counts), np.array(scores), tuple(names))


def scored(
    trajs: Sequence[Trajectory], scores: Sequence[float], labels: Sequence[str], columns: Any,
    scales: np.ndarray, gamma: float,
) -> Ranked:  # fmt: skip
    """Trajectories with their own scores (e.g. their returns)."""
    from drive_il.algos.reward.planner_policy import feature_expectations

    counts = [feature_expectations([tr.features], gamma, columns, scales) for tr in trajs]
    return Ranked(np.array(counts), np.asarray(scores, dtype=float), tuple(labels))


def bradley_terry_log_likelihood(counts: np.ndarray, pairs: np.ndarray, beta: float):  # noqa: ANN201
    """``log_density(W (C, k)) -> (C,)`` of the Bradley-Terry likelihood of ``pairs`` (P, 2)
    over feature counts ``counts`` (M, k) (uniform prior on the sphere)."""
    if len(pairs) == 0:
        raise DriveILError("no preferences: every trajectory has the same score")
    diff = counts[pairs[:, 0]] - counts[pairs[:, 1]]  # (P, k)

    def log_density(w: np.ndarray) -> np.ndarray:
        z = beta * (diff @ np.atleast_2d(w).T)  # (P, C)
        return -np.logaddexp(0.0, -z).sum(0)

    return log_density


def noisy_rollouts(
    expert: str, demos: Demos, cfg: BREXConfig, progress: bool, workers: int
) -> list[tuple[float, Any]]:
    """(epsilon, episode) of the noisy expert variants on the demonstrations' reset seeds."""
    from drive_il.data.rollout import collect
    from drive_il.policies import load_policy as load_spec

    seeds = [int(tr.seed) for tr in demos.trajectories]
    n = cfg.noise_episodes or len(seeds)
    seeds = (seeds * (n // max(len(seeds), 1) + 1))[:n]
    out: list[tuple[float, Any]] = []
    for eps in cfg.noise:
        policy = load_spec(f"expert:{expert}+eps={eps:g}")
        got = collect(policy, demos.preset, seeds, workers=workers, progress=progress)
        out.extend((float(eps), e) for e in got)
    return out


def preferences(
    demos: Demos, cfg: BREXConfig, columns: np.ndarray, scales: np.ndarray, *,
    seed: int, progress: bool = False, workers: int = 1,
) -> tuple[Ranked, int]:  # fmt: skip
    """The ranking :func:`train` learns from (see the module doc) and the environment steps
    its rollouts took."""
    expert = demos.require_expert("brex")
    rolled = noisy_rollouts(expert, demos, cfg, progress, workers)
    trajs = list(demos.trajectories) + [e.trajectory for _, e in rolled]
    labels = ["demo"] * len(demos) + [f"eps={eps:g}" for eps, _ in rolled]
    if cfg.rank_by == "return":
        scores = [float(np.sum(tr.rews)) for tr in trajs]
    else:
        scores = [2.0] * len(demos) + [1.0 - eps for eps, _ in rolled]
    ranked = scored(trajs, scores, labels, columns, scales, cfg.value_gamma)
    return ranked, sum(len(e.trajectory) for _, e in rolled)


# -- training ------------------------------------------------------------------------------------
def train(
    cfg: BREXConfig,
    demos: Demos,
    *,
    seed: int,
    progress: bool = False,
    workers: int = 1,
    ranked: Ranked | None = None,
) -> Result:
    """Bayesian REX on the ranking built from ``demos`` (or on ``ranked``, e.g. a ladder)."""
    t0 = time.perf_counter()
    cfg.validate()
    columns, scales = subset_scales(cfg.features, cfg.feature_scales)
    demos.require(1, "brex")
    env_steps = 0
    if ranked is None:
        ranked, env_steps = preferences(
            demos, cfg, columns, scales, seed=seed, progress=progress, workers=workers
        )
    pairs = ranked.pairs(cfg.margin)
    log_density = bradley_terry_log_likelihood(ranked.counts, pairs, cfg.beta)
    rng = np.random.default_rng(seed)
    chains = run_sampler(log_density, len(columns), cfg.sampler, rng, progress, "brex")
    mu_r, steps = random_feature_expectations(
        demos.preset, cfg.random_episodes, columns, scales, cfg.value_gamma, seed
    )
    post = chains_posterior(cfg, chains, demos, columns, scales, mu_r)
    diff = ranked.counts[pairs[:, 0]] - ranked.counts[pairs[:, 1]]
    stats = {
        "trajectories": len(ranked.labels),
        "pairs": int(len(pairs)),
        "pair_accuracy_mean": float(np.mean(diff @ post.mean_direction() > 0)),
        "pair_accuracy_map": float(np.mean(diff @ post.map_sample() > 0)),
    }
    return posterior_result(
        "brex", cfg, post, chains, demos, t0=t0, env_steps=env_steps + steps, stats=stats
    )


def load_policy(model: dict[str, Any], name: str) -> TTCPlanner:
    """The planner with the saved posterior's mean or MAP reward."""
    return posterior_policy(model, name)
