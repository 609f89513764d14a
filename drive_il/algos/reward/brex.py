"""Bayesian REX (Brown, Coleman, Srinivasan & Niekum 2020, "Safe imitation learning via fast
Bayesian reward inference from preferences") over a linear reward on the hand-crafted features
or on the frozen last-layer embedding of a trained T-REX network, sampled by Metropolis-Hastings
on the unit sphere (:mod:`~drive_il.algos.reward.mcmc`).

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

Features
--------
``feature_source="hand"``: the scaled hand-crafted subset, ``x(s, a) = s_F * phi_F(s, a)``.
``feature_source="trex"`` (the paper's form): a reward network trained by T-REX
(:mod:`~drive_il.algos.reward.trex`, saved by ``drive-il train trex --hidden-sizes ...``; a
``drex`` model's network is the same kind) is frozen and its last hidden layer's activations
are the features, ``x(s, a) = e(phi(s, a)) = relu(... relu(z W_1 + b_1) ...)`` with ``z =
(phi - m) / sd`` the network's own standardization
(:func:`~drive_il.algos.reward.model.embedding`); the sampler replaces the network's last linear
layer. The embedding is one ensemble member's network, member ``trex_member`` (0 by default: the
paper samples over one network), or with ``trex_member=-1`` every member's last hidden layer
side by side (the ensemble reward's). A T-REX model without hidden layers is refused: its
"embedding" would be the standardized features themselves, the hand source up to an affine map.
The network is read from ``trex_model`` (the one file :func:`train` reads); the saved Bayesian
REX model holds the network, so it loads without that file.

Likelihood
----------
Bradley-Terry over all pairs with the trajectories' feature counts ``Phi_i = sum_t gamma^t
x(s_t, a_t)`` (discount ``value_gamma``), precomputed once, so one evaluation for C chains is
a (M, k) x (k, C) product::

    log P(P | w) = sum_{(i > j)} beta w . Phi_i - log(exp(beta w . Phi_i) + exp(beta w . Phi_j))

with ``||w|| = 1`` and a uniform prior on the sphere (Brown's ``bayesianrex`` code).

Policy
------
The planner drives with the posterior ``mean`` direction or the ``map`` sample ``w``: on the
hand features its weight vector, on the embedding the composite reward ``r(phi) = w . e(phi) + c``
(one :class:`~drive_il.algos.reward.model.LearnedReward`: the frozen hidden layers, then ``w``;
saved with the model). The planner values the end of an episode (a crash) at 0, so the constant
``c`` decides whether driving on pays: ``trex_level="demo-min"`` puts the reward's smallest
value over the demonstrated steps at 0 (as T-REX's ``level``), ``"none"`` keeps ``c = 0``. The
likelihood and the posterior's values ``w . mu`` carry no constant. A policy's feature
expectations under an embedding posterior (``drive-il posterior``) are its rollouts' mean
embedding counts (:meth:`~drive_il.algos.reward.posterior.RewardPosterior.policy_mu`).

Light to import: torch and the simulator load when rollouts run, a model file is read or a
policy acts.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from drive_il.algos.base import Demos, Result, at_least, require
from drive_il.algos.reward.apprenticeship import DEFAULT_FEATURES
from drive_il.algos.reward.model import (
    demo_min_offset,
    embedding,
    embedding_reward,
    subset_scales,
)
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
from drive_il.algos.reward.trex import LEVELS
from drive_il.errors import DriveILError, one_of
from drive_il.planners.config import PlannerConfig, planner_field

__all__ = ["bench_curves", "bench_tables", "describe", "load_policy", "train"]

if TYPE_CHECKING:
    from drive_il.algos.reward.model import LearnedReward
    from drive_il.planners.ttc_vi import TTCPlanner
    from drive_il.types import Trajectory

RANK_BY = ("return", "noise")
FEATURE_SOURCES = ("hand", "trex")
TREX_KINDS = ("trex", "drex")
"""Saved models whose reward network is a T-REX network (``feature_source="trex"``)."""
DEFAULT_SCALES: tuple[tuple[str, float], ...] = (("collision", 10.0),)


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
    """Feature counts: the ``hand``-crafted ``features``, or ``trex``: the last hidden layer's
    activations e(phi) of the T-REX network in ``trex_model``, frozen; the reward is w . e(phi)
    (Brown et al. 2020)."""
    trex_model: str = dataclasses.field(default="", metadata={"metavar": "PATH"})
    """feature_source trex: a model saved by ``drive-il train trex`` (or ``drex``) with hidden
    layers (``--hidden-sizes``), whose network gives the embedding."""
    trex_member: int = 0
    """feature_source trex: the ensemble member whose network gives the embedding (the paper
    samples over one network); -1: every member's last hidden layer side by side."""
    trex_level: Literal["demo-min", "none"] = "demo-min"
    """feature_source trex: the constant c of the planner's reward w . e(phi) + c: ``demo-min``
    puts its smallest value over the demonstrated steps at 0 (T-REX's level), ``none``: c = 0."""
    features: tuple[str, ...] = DEFAULT_FEATURES
    """feature_source hand: reward features (names from REWARD_FEATURES); must include
    ``collision``."""
    feature_scales: tuple[tuple[str, float], ...] = DEFAULT_SCALES
    """feature_source hand: (name, scale) pairs: phi_name is multiplied by scale (others 1; see
    birl)."""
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
        one_of(self.rank_by, RANK_BY, "rank_by")
        one_of(self.feature_source, FEATURE_SOURCES, "feature_source")
        if self.feature_source == "trex":
            require(
                self.features == DEFAULT_FEATURES and self.feature_scales == DEFAULT_SCALES,
                "features and feature_scales apply to feature_source hand (the T-REX network "
                "reads every feature)",
            )
            require(
                bool(self.trex_model),
                "feature_source trex needs trex_model: a saved T-REX model with hidden layers "
                "(drive-il train trex --hidden-sizes ...)",
            )
            require(self.trex_member >= -1, f"trex_member must be >= -1, got {self.trex_member}")
            one_of(self.trex_level, LEVELS, "trex_level")
        else:
            require(
                not self.trex_model and self.trex_member == 0 and self.trex_level == "demo-min",
                "trex_model, trex_member and trex_level apply to feature_source trex",
            )
        require(len(self.noise) > 0, "noise needs at least one epsilon level")
        bad = [e for e in self.noise if not 0.0 < e <= 1.0]
        require(not bad, f"noise levels must lie in (0, 1], got {bad}")
        require(len(set(self.noise)) == len(self.noise), f"noise levels repeat: {self.noise}")
        at_least(self, 0, "noise_episodes", "margin")
        if self.feature_source == "trex":  # last: it reads the file
            load_trex_network(self.trex_model, self.trex_member)


# -- the T-REX embedding -------------------------------------------------------------------------
def load_trex_network(path: str, member: int) -> tuple[LearnedReward, str]:
    """The reward network of ensemble member ``member`` (-1: the ensemble's, every member's
    hidden layers side by side) of the T-REX model saved at ``path``, and a description of it;
    one-line errors for a missing or foreign file, another kind of model, a member out of range
    and a network without hidden layers."""
    from drive_il.algos.base import first_non_finite
    from drive_il.algos.reward.model import (
        LearnedReward,
        check_embedding_network,
        reward_from_state,
    )
    from drive_il.checkpoints import load_checkpoint

    try:
        ckpt = load_checkpoint(path)
    except DriveILError as e:
        raise DriveILError(f"trex_model: {e}") from None
    kind, model = ckpt["kind"], ckpt.get("model")
    if kind not in TREX_KINDS or not isinstance(model, dict):
        raise DriveILError(
            f"trex_model {path} is a {kind} model, not a T-REX model (drive-il train trex)"
        )
    try:
        n = len(model["members"])
        net = None
        if -1 <= member < n:
            net = reward_from_state(model["reward"] if member == -1 else model["members"][member])
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise DriveILError(f"trex_model {path}: corrupt {kind} model ({e})") from None
    if not -1 <= member < n:
        raise DriveILError(
            f"trex_member {member} is out of range: {path} holds {n} ensemble members "
            f"(0 .. {n - 1}, or -1 for all)"
        )
    if not isinstance(net, LearnedReward) or first_non_finite(net.layers) is not None:
        raise DriveILError(f"trex_model {path}: corrupt {kind} model (no finite reward network)")
    if len(net.layers) < 2:
        raise DriveILError(
            f"trex_model {path} is a T-REX model without hidden layers: its embedding would be "
            "the standardized features themselves (use feature_source hand, or train trex with "
            "--hidden-sizes)"
        )
    try:
        check_embedding_network(net)
    except DriveILError as e:
        raise DriveILError(f"trex_model {path}: {e}") from None
    which = f"all {n} members" if member == -1 else f"member {member} of {n}"
    return net, f"{kind} model {path}, {which}"


# -- preferences ---------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class Ranked:
    """Trajectories with scores (higher preferred): ``counts`` (M, k) their feature counts on
    the scaled subset, ``scores`` (M,), ``labels`` (M,) where each came from, and optionally
    ``steps``, each trajectory's per-step features (T_i, N_FEATURES), from which
    :meth:`recounted` computes counts on other features (a T-REX embedding)."""

    counts: np.ndarray
    scores: np.ndarray
    labels: tuple[str, ...]
    steps: tuple[np.ndarray, ...] | None = None

    def __post_init__(self) -> None:
        m = len(self.labels)
        if self.counts.ndim != 2 or self.counts.shape[0] != m or self.scores.shape != (m,):
            raise DriveILError(f"inconsistent ranking arrays for {m} trajectories")
        if self.steps is not None and len(self.steps) != m:
            raise DriveILError(f"{len(self.steps)} per-step feature arrays for {m} trajectories")
        if not (np.isfinite(self.counts).all() and np.isfinite(self.scores).all()):
            raise DriveILError("ranking feature counts or scores are not finite")

    def recounted(self, feature_map: Any, gamma: float) -> Ranked:
        """The same ranking with counts ``sum_t gamma^t feature_map(phi)_t`` of the per-step
        features ``steps``."""
        from drive_il.algos.reward.planner_policy import feature_expectations

        if self.steps is None:
            raise DriveILError(
                "the ranking holds no per-step features to count other features on (ladder and "
                "scored keep them)"
            )
        counts = [feature_expectations([f], gamma, feature_map=feature_map) for f in self.steps]
        return dataclasses.replace(self, counts=np.array(counts))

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

    counts, scores, names, steps = [], [], [], []
    for g, trajs in enumerate(groups):
        for tr in trajs:
            counts.append(feature_expectations([tr.features], gamma, columns, scales))
            scores.append(float(g))
            names.append(labels[g] if labels else f"rank{g}")
            steps.append(np.asarray(tr.features, dtype=float))
    if len(set(scores)) < 2:
        raise DriveILError("a ranking needs trajectories of at least two ranks")
    return Ranked(np.array(counts), np.array(scores), tuple(names), tuple(steps))


def scored(
    trajs: Sequence[Trajectory], scores: Sequence[float], labels: Sequence[str], columns: Any,
    scales: np.ndarray, gamma: float,
) -> Ranked:  # fmt: skip
    """Trajectories with their own scores (e.g. their returns)."""
    from drive_il.algos.reward.planner_policy import feature_expectations

    counts = [feature_expectations([tr.features], gamma, columns, scales) for tr in trajs]
    steps = tuple(np.asarray(tr.features, dtype=float) for tr in trajs)
    return Ranked(np.array(counts), np.asarray(scores, dtype=float), tuple(labels), steps)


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
    """Bayesian REX on the ranking built from ``demos`` (or on ``ranked``, e.g. a ladder), over
    the hand-crafted features or the embedding of the T-REX network in ``cfg.trex_model`` (the
    one file it reads; see the module doc)."""
    t0 = time.perf_counter()
    cfg.validate()
    columns, scales = subset_scales(cfg.features, cfg.feature_scales)
    demos.require(1, "brex")
    net, net_of = None, ""
    if cfg.feature_source == "trex":
        net, net_of = load_trex_network(cfg.trex_model, cfg.trex_member)
    env_steps = 0
    if ranked is None:
        ranked, env_steps = preferences(
            demos, cfg, columns, scales, seed=seed, progress=progress, workers=workers
        )
    fmap = None if net is None else functools.partial(embedding, net)
    if fmap is not None:  # the counts once, on the frozen embedding
        ranked = ranked.recounted(fmap, cfg.value_gamma)
    pairs = ranked.pairs(cfg.margin)
    log_density = bradley_terry_log_likelihood(ranked.counts, pairs, cfg.beta)
    rng = np.random.default_rng(seed)
    k = ranked.counts.shape[1]
    chains = run_sampler(log_density, k, cfg.sampler, rng, progress, "brex")
    mu_r, steps = random_feature_expectations(
        demos.preset,
        cfg.random_episodes,
        None if net else columns,
        None if net else scales,
        cfg.value_gamma,
        seed,
        feature_map=fmap,
    )
    post = chains_posterior(cfg, chains, demos, columns, scales, mu_r, embedding=net)
    diff = ranked.counts[pairs[:, 0]] - ranked.counts[pairs[:, 1]]
    stats: dict[str, Any] = {
        "trajectories": len(ranked.labels),
        "pairs": int(len(pairs)),
        "pair_accuracy_mean": float(np.mean(diff @ post.mean_direction() > 0)),
        "pair_accuracy_map": float(np.mean(diff @ post.map_sample() > 0)),
        "feature_source": cfg.feature_source,
    }
    reward = None
    if net is not None:
        bias = 0.0
        if cfg.trex_level == "demo-min":
            bias = demo_min_bias(post, cfg.policy, demos)
        reward = embedding_reward(net, post.direction(cfg.policy), bias)
        assert ranked.steps is not None  # recounted above
        live = np.concatenate([embedding(net, f) for f in ranked.steps if len(f)]).max(0) > 0
        stats |= {
            "embedding_dim": k,
            "embedding_of": net_of,
            "embedding_dead": int(k - live.sum()),
            "reward_bias": bias,
        }
    return posterior_result(
        "brex",
        cfg,
        post,
        chains,
        demos,
        t0=t0,
        env_steps=env_steps + steps,
        stats=stats,
        reward=reward,
    )


def demo_min_bias(post: Any, which: str, demos: Demos) -> float:
    """The constant ``c`` that puts the smallest value of ``w . e(phi) + c`` over the
    demonstrated steps at 0 (``w`` the ``mean`` or ``map`` sample; ``trex_level="demo-min"``)."""
    w = post.direction(which)
    steps = [np.asarray(tr.features, dtype=float) for tr in demos.trajectories]
    return demo_min_offset(lambda f: post.feature_map(f) @ w, steps)


def load_policy(model: dict[str, Any], name: str) -> TTCPlanner:
    """The planner with the saved posterior's mean or MAP reward."""
    return posterior_policy(model, name)
