"""Reward posteriors over a linear reward on the hand-crafted features (or, for Bayesian REX,
on a frozen reward network's last-layer embedding), and their uses: what Bayesian IRL
(:mod:`~drive_il.algos.reward.birl`) and Bayesian REX (:mod:`~drive_il.algos.reward.brex`)
share.

A posterior is a set of samples ``w_j`` (unit vectors on a scaled feature subset, the sampler's
space, :mod:`~drive_il.algos.reward.mcmc`). A policy with feature expectations ``mu(pi)`` has
value ``v_j = w_j . mu(pi)`` under sample j; :meth:`RewardPosterior.evaluate` gives their mean,
the high-confidence lower bound on their ``alpha``-quantile, and the expected value difference to
the demonstrations ``EVD_j = w_j . (mu_E - mu_pi)``, normalized by ``w_j . (mu_E - mu_random)``,
with its ``1 - alpha`` VaR (Brown & Niekum 2018, "Efficient probabilistic performance bounds for
inverse reinforcement learning"; :func:`~drive_il.algos.reward.mcmc.var_bound`). The planner
drives with the posterior mean direction ``normalize(mean_j w_j)`` or the MAP sample.

**Embedding posteriors.** With ``embedding`` set (a reward network with hidden layers,
:func:`~drive_il.algos.reward.model.embedding`), the posterior's features are that network's
last hidden layer ``e(phi)`` (named ``emb0``, ``emb1``, ...; scales 1), the reward of sample j is
``w_j . e(phi)`` and a policy's feature expectations are ``mu(pi) = E[sum_t gamma^t e(phi_t)]``
(:meth:`RewardPosterior.policy_mu`, from its rollouts' per-step features). Values, bounds and
EVDs are then computed exactly as above; what has no meaning there are per-feature weights on
the hand-crafted features (:meth:`RewardPosterior.weights`, ``sphere_weights``).

Light to import: torch and the simulator load when a policy runs or rolls out.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from drive_il.algos.base import Demos, Result, check_finite_fields, in_range, require
from drive_il.algos.reward.mcmc import Chains, check_sampler_args, lower_bound, var_bound
from drive_il.algos.reward.model import (
    LearnedReward,
    check_embedding_network,
    embedding_width,
    full_weights,
    reward_from_state,
    reward_state,
    subset_scales,
)
from drive_il.algos.reward.model import embedding as embedding_of
from drive_il.errors import DriveILError, one_of
from drive_il.planners.config import PlannerConfig
from drive_il.spaces import N_FEATURES, REWARD_FEATURES

if TYPE_CHECKING:
    from drive_il.planners.ttc_vi import TTCPlanner

POLICIES = ("mean", "map")
PROPOSALS = ("sphere", "adaptive")
POSTERIOR_KINDS = ("birl", "birl-active", "birl-sufficient", "brex")
"""Learners whose saved model holds a reward posterior (``drive-il posterior`` reads them)."""


# -- the sampler's settings (shared with Bayesian REX) -------------------------------------------
@dataclasses.dataclass(frozen=True)
class SamplerConfig:
    """Metropolis-Hastings settings (see :mod:`~drive_il.algos.reward.mcmc`)."""

    chains: int = 4
    """Independent chains, each started from a different random unit vector."""
    init_candidates: int = 0
    """Random unit vectors drawn for the starts (0: one per chain); the chains start from the
    ``chains`` of highest log-density (dispersed starts in the posterior's bulk: a shorter
    burn-in for a sharp likelihood). One batched likelihood call."""
    samples: int = 6000
    """Steps per chain, burn-in included."""
    burn_in: int = 1000
    """Steps per chain discarded (the proposal step adapts during them)."""
    thin: int = 1
    """Keep every thin-th state after burn-in."""
    step: float = 0.05
    """Initial proposal step sigma on the unit sphere: w' = normalize(w + sigma N(0, I))."""
    adapt: bool = True
    """Adapt the step towards target_accept during burn-in (fixed afterwards)."""
    proposal: Literal["sphere", "adaptive"] = "sphere"
    """``sphere``: the random walk w' = normalize(w + sigma eps) on the unit sphere (Brown's
    samplers). ``adaptive``: unnormalized weights u in R^d with a standard normal prior (so
    u / ||u|| is uniform on the sphere, the same prior) and the likelihood at u / ||u||, a
    Gaussian random walk whose covariance is learned during burn-in (Haario et al. 2001); the
    kept samples are the directions u / ||u||."""
    target_accept: float = 0.45
    """Acceptance rate the step adapts to (Brown's samplers run at about 40-50 %)."""

    def validate(self) -> None:
        check_sampler_args(self.chains, self.samples, self.burn_in, self.thin, self.step)
        one_of(self.proposal, PROPOSALS, "proposal")
        require(
            self.init_candidates == 0 or self.init_candidates >= self.chains,
            f"init_candidates must be 0 or >= chains ({self.chains}), got {self.init_candidates}",
        )
        in_range("target_accept", self.target_accept, 0.0, 1.0, lo_open=True, hi_open=True)


def validate_posterior_fields(cfg: Any) -> tuple[np.ndarray, np.ndarray]:
    """The checks Bayesian IRL and REX share (beta, features, scales, sampler, policy, planner);
    returns the feature columns and scales."""
    check_finite_fields(cfg)
    require(cfg.beta > 0, f"beta must be finite and > 0, got {cfg.beta}")
    one_of(cfg.policy, POLICIES, "policy")
    in_range("value_gamma", cfg.value_gamma, 0.0, 1.0, lo_open=True)
    require(cfg.random_episodes >= 0, f"random_episodes must be >= 0, got {cfg.random_episodes}")
    cfg.sampler.validate()
    cfg.planner.validate()
    return subset_scales(cfg.features, cfg.feature_scales)


# -- the posterior and its uses (shared with Bayesian REX) ---------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class RewardPosterior:
    """Samples ``samples`` (M, k) of unit weights on the scaled feature subset ``features``
    (scales ``scales``), their log-posteriors, the demonstrations' feature expectations ``mu_demo``
    (k,) and optionally a random policy's ``mu_random`` (k,), discounted by ``value_gamma``.
    With ``embedding`` (see the module doc) the k features are that network's last hidden
    layer, named by :func:`embedding_names`."""

    features: tuple[str, ...]
    scales: np.ndarray
    samples: np.ndarray
    log_post: np.ndarray
    mu_demo: np.ndarray
    value_gamma: float
    mu_random: np.ndarray | None = None
    embedding: LearnedReward | None = None
    """The frozen network whose last hidden layer gives the features (None: the hand-crafted
    subset ``features``)."""

    def __post_init__(self) -> None:
        k = len(self.features)
        ok = self.samples.ndim == 2 and self.samples.shape[1] == k and len(self.samples) > 0
        ok = ok and self.log_post.shape == (len(self.samples),) and self.scales.shape == (k,)
        ok = ok and self.mu_demo.shape == (k,)
        ok = ok and (self.mu_random is None or self.mu_random.shape == (k,))
        if self.embedding is not None:
            check_embedding_network(self.embedding)
            ok = ok and self.features == embedding_names(embedding_width(self.embedding))
        if not ok:
            raise DriveILError(f"inconsistent posterior arrays for {k} features")

    def _hand_only(self, what: str) -> None:
        if self.embedding is not None:
            raise DriveILError(
                f"{what}: the posterior is over a reward network's embedding, not over the "
                "hand-crafted features"
            )

    @property
    def columns(self) -> np.ndarray:
        self._hand_only("feature columns")
        return subset_scales(self.features, [])[0]

    def feature_map(self, phi: np.ndarray) -> np.ndarray:
        """The posterior's per-step features of hand-crafted features ``phi`` (..., N_FEATURES):
        the scaled subset, or the embedding."""
        if self.embedding is not None:
            return embedding_of(self.embedding, phi)
        return np.asarray(phi, dtype=float)[..., self.columns] * self.scales

    def policy_mu(self, feature_arrays: Sequence[np.ndarray]) -> np.ndarray:
        """Feature expectations (k,) on the posterior's features of episodes given by their
        per-step hand-crafted features (T, N_FEATURES) each, discounted by ``value_gamma``."""
        from drive_il.algos.reward.planner_policy import feature_expectations

        if self.embedding is None:
            return self.subset_mu(feature_expectations(feature_arrays, self.value_gamma))
        return feature_expectations(feature_arrays, self.value_gamma, feature_map=self.feature_map)

    def mean_direction(self) -> np.ndarray:
        m = self.samples.mean(0)
        n = float(np.linalg.norm(m))
        if n <= 0:
            raise DriveILError("the posterior mean is zero: no direction to drive with")
        return m / n

    def map_sample(self) -> np.ndarray:
        return self.samples[int(np.argmax(self.log_post))]

    def direction(self, which: str) -> np.ndarray:
        """The ``mean`` direction or the ``map`` sample (k,)."""
        return self.mean_direction() if which == "mean" else self.map_sample()

    def weights(self, which: str) -> np.ndarray:
        """The planner's weight vector over REWARD_FEATURES of the ``mean`` or ``map`` reward."""
        self._hand_only("planner weights")
        return full_weights(self.direction(which), self.columns, self.scales)

    def subset_mu(self, mu_full: np.ndarray) -> np.ndarray:
        """A feature-expectation vector over REWARD_FEATURES on the scaled subset."""
        self._hand_only("hand-crafted feature expectations")
        return np.asarray(mu_full, dtype=float)[self.columns] * self.scales

    def credible_intervals(self, level: float = 0.95) -> dict[str, tuple[float, float, float]]:
        """Per feature: (posterior mean, lower, upper) of the equal-tailed interval."""
        lo, hi = np.quantile(self.samples, [(1 - level) / 2, (1 + level) / 2], axis=0)
        mean = self.samples.mean(0)
        return {
            n: (float(m), float(a), float(b)) for n, m, a, b in zip(self.features, mean, lo, hi)
        }

    def evaluate(self, mu: np.ndarray, alpha: float = 0.05, delta: float = 0.05) -> dict[str, Any]:
        """A policy with subset feature expectations ``mu`` (k,) under the posterior: the mean
        and high-confidence lower ``alpha``-quantile of its value ``w . mu``, the value under the
        MAP and mean rewards, and the EVD to the demonstrations (mean and ``1 - alpha`` VaR;
        normalized by ``w . (mu_E - mu_random)`` when there is a random reference)."""
        v = self.samples @ mu
        evd = self.samples @ (self.mu_demo - mu)
        out: dict[str, Any] = {
            "value_mean": float(v.mean()),
            "value_lower": lower_bound(v, alpha, delta),
            "value_map": float(self.map_sample() @ mu),
            "value_of_mean": float(self.mean_direction() @ mu),
            "demo_value_map": float(self.map_sample() @ self.mu_demo),
            "evd_mean": float(evd.mean()),
            "evd_var": var_bound(evd, 1.0 - alpha, delta),
        }
        if self.mu_random is not None:
            span = self.samples @ (self.mu_demo - self.mu_random)
            nevd = evd / np.where(np.abs(span) > 1e-12, span, np.nan)
            nevd = nevd[np.isfinite(nevd)]
            out["nevd_mean"] = float(nevd.mean()) if nevd.size else float("nan")
            out["nevd_var"] = var_bound(nevd, 1.0 - alpha, delta) if nevd.size else float("nan")
        # Reward hacking: as good as the demonstrations under the MAP reward, yet its
        # high-confidence EVD bound says it may fall far short of them.
        out["hacking_flag"] = bool(
            out["value_map"] >= out["demo_value_map"] and out.get("nevd_var", 0.0) > 0.05
        )
        return out

    def state(self) -> dict[str, Any]:
        """Plain data and tensors for a model file (:func:`posterior_from_state` reads it)."""
        import torch

        return {
            "features": list(self.features),
            "scales": [float(x) for x in self.scales],
            "samples": torch.from_numpy(np.ascontiguousarray(self.samples, dtype=np.float64)),
            "log_post": torch.from_numpy(np.ascontiguousarray(self.log_post, dtype=np.float64)),
            "mu_demo": [float(x) for x in self.mu_demo],
            "mu_random": None if self.mu_random is None else [float(x) for x in self.mu_random],
            "value_gamma": float(self.value_gamma),
            "embedding": None if self.embedding is None else reward_state(self.embedding),
        }


def embedding_names(d: int) -> tuple[str, ...]:
    """The feature names of a d-unit embedding posterior: ``emb0 .. emb{d-1}``."""
    return tuple(f"emb{i}" for i in range(d))


def posterior_from_state(state: dict[str, Any]) -> RewardPosterior:
    """The posterior :meth:`RewardPosterior.state` wrote (KeyError on a missing key: the loader
    calls that a corrupt model; models from before embedding posteriors have no
    ``embedding``)."""
    features = tuple(str(x) for x in state["features"])
    net = state.get("embedding")
    embed: LearnedReward | None = None
    if net is None:
        subset_scales(features, [])  # known names, collision among them
    else:
        loaded = reward_from_state(net)
        if not isinstance(loaded, LearnedReward):
            raise DriveILError("the posterior's embedding is not a reward network")
        embed = loaded
    mu_r = state["mu_random"]
    samples = np.asarray(state["samples"], dtype=float)
    if samples.ndim != 2 or not np.allclose(np.linalg.norm(samples, axis=1), 1.0, atol=1e-6):
        raise DriveILError("posterior samples are not unit weight vectors")
    return RewardPosterior(
        features=features,
        scales=np.asarray(state["scales"], dtype=float),
        samples=samples,
        log_post=np.asarray(state["log_post"], dtype=float),
        mu_demo=np.asarray(state["mu_demo"], dtype=float),
        value_gamma=float(state["value_gamma"]),
        mu_random=None if mu_r is None else np.asarray(mu_r, dtype=float),
        embedding=embed,
    )


def posterior_policy(model: dict[str, Any], name: str) -> TTCPlanner:
    """The planner driven by a saved posterior's mean or MAP reward (``model["policy"]``): the
    saved reward ``model["reward"]`` where there is one (an embedding posterior's, its constant
    included), else the posterior's weights."""
    from drive_il.algos.base import config_from_dict
    from drive_il.algos.reward.planner_policy import planner_policy

    which = model["policy"]
    if which not in POLICIES:
        raise DriveILError(f"unknown posterior policy {which!r}")
    planner = config_from_dict(PlannerConfig, model["planner"])
    planner.validate()
    post = posterior_from_state(model["posterior"])
    reward: Any
    if model.get("reward") is not None:
        reward = reward_from_state(model["reward"])
    else:
        reward = post.weights(which)
    return planner_policy(reward, planner, name)


def demo_feature_expectations(
    demos: Demos, columns: np.ndarray, scales: np.ndarray, gamma: float
) -> np.ndarray:
    """The demonstrations' feature expectations on the scaled subset."""
    from drive_il.algos.reward.planner_policy import feature_expectations

    return feature_expectations([tr.features for tr in demos.trajectories], gamma, columns, scales)


def chains_posterior(
    cfg: Any,
    chains: Chains,
    demos: Demos,
    columns: np.ndarray,
    scales: np.ndarray,
    mu_random: np.ndarray | None,
    *,
    embedding: LearnedReward | None = None,
) -> RewardPosterior:
    """The posterior of sampled ``chains`` on ``cfg.features`` (scaled by ``scales``), or with
    ``embedding`` on that network's last hidden layer, with the demonstrations' feature
    expectations discounted by ``cfg.value_gamma``."""
    from drive_il.algos.reward.planner_policy import feature_expectations

    if embedding is None:
        features = tuple(cfg.features)
        mu_demo = demo_feature_expectations(demos, columns, scales, cfg.value_gamma)
    else:
        features = embedding_names(embedding_width(embedding))
        scales = np.ones(len(features))
        mu_demo = feature_expectations(
            [tr.features for tr in demos.trajectories],
            cfg.value_gamma,
            feature_map=functools.partial(embedding_of, embedding),
        )
    return RewardPosterior(
        features=features,
        scales=scales,
        samples=chains.flat(),
        log_post=chains.log_post.reshape(-1),
        mu_demo=mu_demo,
        value_gamma=cfg.value_gamma,
        mu_random=mu_random,
        embedding=embedding,
    )


def random_feature_expectations(
    preset: str,
    episodes: int,
    columns: np.ndarray | None,
    scales: np.ndarray | None,
    gamma: float,
    seed: int,
    *,
    feature_map: Any = None,
) -> tuple[np.ndarray | None, int]:
    """A uniformly random policy's feature expectations from ``episodes`` rollouts on rollout
    seeds (None for 0 episodes), and the environment steps spent; ``feature_map`` as in
    :func:`~drive_il.algos.reward.planner_policy.feature_expectations`."""
    if episodes <= 0:
        return None, 0
    from drive_il.algos.reward.planner_policy import rollout_mu, rollout_seeds
    from drive_il.policies import load_policy as load_spec

    seeds = rollout_seeds([], episodes, seed=seed, paired=False)
    mu, eps = rollout_mu(
        load_spec("random"), preset, seeds, gamma, columns, scales, feature_map=feature_map
    )
    return mu, sum(len(e.trajectory) for e in eps)


def posterior_stats(post: RewardPosterior, chains: Chains) -> dict[str, Any]:
    """The scalar summary figures both learners report: the chain diagnostics and the sample
    count (the weights and credible intervals are in :func:`posterior_table`)."""
    return {**chains.diagnostics(), "n_samples": len(post.samples)}


def posterior_table(post: RewardPosterior, level: float = 0.95) -> list[dict[str, Any]]:
    """One row per feature: posterior mean, MAP, equal-tailed ``level`` credible interval of
    the unit weights on the scaled subset, the scale, and the mean direction's weight."""
    ci = post.credible_intervals(level)
    mean_dir, map_w = post.mean_direction(), post.map_sample()
    return [
        {
            "feature": name,
            "scale": float(post.scales[i]),
            "mean": ci[name][0],
            "lo": ci[name][1],
            "hi": ci[name][2],
            "mean_direction": float(mean_dir[i]),
            "map": float(map_w[i]),
        }
        for i, name in enumerate(post.features)
    ]


def describe(res: Result) -> list[str]:
    """What ``drive-il train birl|brex`` prints: the chain diagnostics and the weights."""
    s = res.stats
    lines = [
        f"{res.algo}: {s['chains']} chains x {s['kept_per_chain']} kept "
        f"({s['iterations']} steps, burn-in {s['burn_in']}, thin {s['thin']}) in "
        f"{s['sampling_time_s']:.1f} s; acceptance {s['accept_rate']:.2f} "
        f"(min {s['accept_rate_min']:.2f}), split R-hat max {s['rhat_max']:.3f}, "
        f"ESS min {s['ess_min']:.0f}",
        f"{'feature':<15} {'scale':>6} {'mean':>7} {'95% credible':>17} {'MAP':>7}",
    ]
    if "embedding_dim" in s:
        lines.insert(
            1,
            f"features: the last hidden layer of {s['embedding_of']} ({s['embedding_dim']} "
            f"units, {s['embedding_dead']} of them zero on every ranked step)",
        )
    for r in posterior_table(posterior_from_state(res.model["posterior"])):
        lines.append(
            f"{r['feature']:<15} {r['scale']:>6g} {r['mean']:>7.3f} "
            f"[{r['lo']:>6.3f}, {r['hi']:>6.3f}] {r['map']:>7.3f}"
        )
    return lines


def bench_tables(res: Result) -> dict[str, list[dict[str, Any]]]:
    """The posterior's weights (per feature) and the chains (acceptance, step) as report
    tables."""
    post = posterior_from_state(res.model["posterior"])
    return {f"{res.algo}_posterior": posterior_table(post), f"{res.algo}_chains": res.records}


def bench_curves(res: Result) -> list[dict[str, Any]]:
    """No curves (the chains' diagnostics are in the summary)."""
    return []


def initial_states(
    cfg: SamplerConfig, k: int, rng: np.random.Generator, log_density: Any
) -> np.ndarray:
    """One random unit vector per chain, or the ``cfg.chains`` best of ``cfg.init_candidates``
    random unit vectors by log-density."""
    n = max(cfg.init_candidates, cfg.chains)
    x = rng.standard_normal((n, k))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    if n == cfg.chains:
        return x
    lp = np.asarray(log_density(x), dtype=float)
    return x[np.argsort(-np.where(np.isfinite(lp), lp, -np.inf), kind="stable")[: cfg.chains]]


def warm_start(warm: Chains) -> np.ndarray:
    """Where warm-started chains begin: the earlier chains' final states (their last kept
    samples for chains that do not record them)."""
    return warm.samples[:, -1] if warm.last_state is None else warm.last_state


def run_sampler(
    log_density: Any,
    k: int,
    cfg: SamplerConfig,
    rng: np.random.Generator,
    progress: bool,
    desc: str,
    *,
    warm: Chains | None = None,
) -> Chains:
    """The configured sampler from random unit starts (:func:`initial_states`), or warm-started
    from earlier chains ``warm`` (same chains and proposal): their last states, adapted steps
    and, with the ``adaptive`` proposal, its learned covariance, kept through this run (the
    step still adapts during burn-in). With the ``adaptive`` proposal the chains' states are
    returned as directions."""
    from drive_il.algos.reward.mcmc import metropolis_hastings, unit_rows

    adaptive = cfg.proposal == "adaptive"
    density = log_density
    if adaptive:

        def density(u: np.ndarray) -> np.ndarray:
            r = np.linalg.norm(u, axis=-1)
            ok = r > 0
            out = np.full(len(u), -np.inf)
            if ok.any():
                out[ok] = -0.5 * r[ok] ** 2 + log_density(u[ok] / r[ok, None])
            return out

    chains = metropolis_hastings(
        density,
        initial_states(cfg, k, rng, log_density) if warm is None else warm_start(warm),
        iterations=cfg.samples,
        burn_in=cfg.burn_in,
        thin=cfg.thin,
        step=cfg.step,
        rng=rng,
        sphere=not adaptive,
        adapt=cfg.adapt,
        adapt_cov=adaptive and cfg.adapt and (warm is None or warm.chol is None),
        target_accept=cfg.target_accept,
        progress=progress,
        desc=desc,
        init_step=None if warm is None else warm.step,
        init_chol=None if warm is None or not adaptive else warm.chol,
    )
    if adaptive:  # directions, and their log-posterior without the radial prior term
        r2 = (chains.samples**2).sum(-1)
        chains = dataclasses.replace(
            chains, samples=unit_rows(chains.samples), log_post=chains.log_post + 0.5 * r2
        )
    return chains


def posterior_result(
    algo: str,
    cfg: Any,
    post: RewardPosterior,
    chains: Chains,
    demos: Demos,
    *,
    t0: float,
    env_steps: int,
    stats: dict[str, Any],
    reward: LearnedReward | None = None,
) -> Result:
    """The :class:`Result` of a posterior learner: the planner with the mean or MAP reward
    (``reward``, saved with the model, where the posterior's weights are not the planner's
    reward as they stand: an embedding posterior's reward with its constant)."""
    from drive_il.algos.reward.planner_policy import planner_policy
    from drive_il.checkpoints import plain

    planner = cfg.planner
    drive: Any = post.weights(cfg.policy) if reward is None else reward
    model = {
        "posterior": post.state(),
        "policy": cfg.policy,
        "planner": plain(dataclasses.asdict(planner)),
    }
    if reward is not None:
        model["reward"] = reward_state(reward)
    return Result(
        algo=algo,
        policy=planner_policy(drive, planner, f"{algo}-{cfg.policy}"),
        config=cfg,
        model=model,
        train_time_s=time.perf_counter() - t0,
        demos=len(demos),
        demo_steps=demos.steps,
        expert_labels=demos.steps,
        env_steps=env_steps,
        stats={**posterior_stats(post, chains), **stats},
        records=[
            {"chain": c, "accept_rate": float(chains.accept_rate[c]), "step": float(chains.step[c])}
            for c in range(chains.n_chains)
        ],
    )


def spread(samples: np.ndarray, m: int) -> np.ndarray:
    """``m`` of the posterior ``samples`` (M, k) evenly spaced over the chains' kept steps (all
    of them if there are fewer): (min(m, M), k)."""
    idx = np.unique(np.linspace(0, len(samples) - 1, min(m, len(samples))).round().astype(int))
    return samples[idx]


def cosine(a: Sequence[float], b: Sequence[float]) -> float:
    """Cosine similarity of two weight vectors (0 if either is zero)."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n = float(np.linalg.norm(x) * np.linalg.norm(y))
    return float(x @ y / n) if n > 0 else 0.0


def sphere_weights(full: np.ndarray, features: Sequence[str], scales: np.ndarray) -> np.ndarray:
    """A planner weight vector over REWARD_FEATURES as unit weights on the scaled subset (the
    sampler's space): ``w_F / s_F``, normalized (what posterior means are compared with)."""
    full = np.asarray(full, dtype=float).reshape(-1)
    if full.shape != (N_FEATURES,):
        raise DriveILError(f"expected {N_FEATURES} weights ({', '.join(REWARD_FEATURES)})")
    w = full[subset_scales(features, [])[0]] / scales
    n = float(np.linalg.norm(w))
    return w / n if n > 0 else w


# -- policies under the posterior (``drive-il posterior``) ---------------------------------------
def posterior_of_model(path: str) -> tuple[RewardPosterior, str]:
    """The posterior a saved ``birl`` or ``brex`` model holds, and its kind (one-line errors
    for another kind of model or a corrupt one)."""
    from drive_il.checkpoints import load_checkpoint

    ckpt = load_checkpoint(path)
    kind = str(ckpt.get("kind"))
    model = ckpt.get("model")
    if kind not in POSTERIOR_KINDS or not isinstance(model, dict) or "posterior" not in model:
        raise DriveILError(
            f"{path}: a {kind} model holds no reward posterior (train one of {POSTERIOR_KINDS})"
        )
    try:
        return posterior_from_state(model["posterior"]), kind
    except (KeyError, TypeError, ValueError) as e:
        raise DriveILError(f"{path}: corrupt {kind} posterior ({e})") from None


def policy_under_posterior(
    post: RewardPosterior, episodes: Sequence[Any], alpha: float, delta: float
) -> dict[str, Any]:
    """A policy's rollouts (:class:`~drive_il.data.rollout.Episode`) under the posterior: its
    feature expectations on the posterior's scaled subset, :meth:`RewardPosterior.evaluate`,
    and the rollouts' true return and crash rate (for checking the bounds); an embedding
    posterior's feature expectations are the rollouts' mean embedding counts."""
    try:
        mu = post.policy_mu([e.trajectory.features for e in episodes])
    except DriveILError as e:
        raise DriveILError(f"cannot compute the policy's feature expectations: {e}") from None
    out = post.evaluate(mu, alpha, delta)
    if "nevd_var" in out:
        out["normalized_lower"] = 1.0 - out["nevd_var"]
    out["return"] = float(np.mean([e.stats["return"] for e in episodes]))
    out["crash_rate"] = float(np.mean([e.stats["crashed"] for e in episodes]))
    out["episodes"] = len(episodes)
    return out
