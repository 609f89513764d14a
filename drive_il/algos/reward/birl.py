"""Bayesian inverse RL (Ramachandran & Amir 2007) over a linear reward on the hand-crafted
features, sampled by Metropolis-Hastings on the unit sphere (:mod:`~drive_il.algos.reward.mcmc`).

Model
-----
The reward is ``r(s, a) = w . (s_F * phi_F(s, a))`` on a feature subset ``F`` (each feature
optionally multiplied by a fixed scale ``s_F``) with ``||w||_2 = 1``: the greedy planner does not
depend on the reward's scale, so the unit sphere holds every distinct policy, and the prior is
uniform on it. The likelihood of the demonstrations is Boltzmann in the planner's own action
values at every demonstrated state ``s_i`` with action ``a_i``::

    log P(D | w) = sum_i log sum_{a ~ a_i} exp(beta Q_w(s_i, a)) / sum_a exp(beta Q_w(s_i, a))

(``a ~ a_i``: actions with the demonstrated action's outcome, e.g. LANE_LEFT in the leftmost
lane and IDLE; the class's summed probability, as MaxEnt IRL does). ``Q_w`` is what the planner
decides on (:mod:`drive_il.planners.ttc_vi`), computed for every demonstrated state at once from
its TTC-grid MDP (:mod:`~drive_il.algos.reward.maxent_grid`, rebuilt once per dataset):

* ``q_source="grid"``: hard value iteration on the grid, ``Q(s, a) = R(s, a) + gamma (1 -
  done(s')) V(s')``, ``V = max_a Q``, read at the root (the planner without lookahead);
* ``q_source="lookahead"`` (the experts' planner): ``Q_look(a) = sum_{k < n_a} gamma^k
  r(phi_k(a)) + gamma^{n_a} (1 - crashed_a) V_grid(end_a)`` with the candidate's simulated steps
  (stored once: they do not depend on the reward). The first term is linear in ``w`` and is
  precomputed as one feature vector per (state, action); only the grid values change with ``w``.

One likelihood evaluation is a batched value iteration over all demonstrated states and all
chains (numpy). The posterior mean direction ``normalize(mean_j w_j)`` or the MAP sample drives
the planner (:attr:`BIRLConfig.policy`).

Posterior uses (:class:`RewardPosterior`, shared with Bayesian REX): a policy's value under
every sample from its feature expectations ``mu(pi)`` (``v_j = w_j . mu``), their mean and
high-confidence lower ``alpha``-quantile, and the expected value difference to the
demonstrations ``EVD_j = w_j . (mu_E - mu_pi)``, normalized by ``w_j . (mu_E - mu_random)``,
with its ``1 - alpha`` VaR (Brown & Niekum 2018; :func:`~drive_il.algos.reward.mcmc.var_bound`).

Light to import: torch and the simulator load when the grid MDPs are built or a policy runs.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from drive_il.algos.base import Demos, Result, check_finite_fields, in_range, require
from drive_il.algos.reward.apprenticeship import DEFAULT_FEATURES
from drive_il.algos.reward.mcmc import Chains, check_sampler_args, lower_bound, var_bound
from drive_il.algos.reward.model import full_weights, subset_scales
from drive_il.errors import DriveILError
from drive_il.planners.config import PlannerConfig
from drive_il.spaces import N_FEATURES, REWARD_FEATURES

if TYPE_CHECKING:
    from drive_il.algos.reward.maxent_grid import GridDemos
    from drive_il.planners.ttc_vi import TTCPlanner

Q_SOURCES = ("lookahead", "grid")
POLICIES = ("mean", "map")


def _default_planner() -> PlannerConfig:
    return PlannerConfig(gamma=0.9, lookahead_steps=3, lookahead_radius=50.0)


# -- the sampler's settings (shared with Bayesian REX) -------------------------------------------
@dataclasses.dataclass(frozen=True)
class SamplerConfig:
    """Metropolis-Hastings settings (see :mod:`~drive_il.algos.reward.mcmc`)."""

    chains: int = 4
    """Independent chains, each started from a random unit vector."""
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
    target_accept: float = 0.45
    """Acceptance rate the step adapts to (Brown's samplers run at about 40-50 %)."""

    def validate(self) -> None:
        check_sampler_args(self.chains, self.samples, self.burn_in, self.thin, self.step)
        in_range("target_accept", self.target_accept, 0.0, 1.0, lo_open=True, hi_open=True)


def validate_posterior_fields(cfg: Any) -> tuple[np.ndarray, np.ndarray]:
    """The checks Bayesian IRL and REX share (beta, features, scales, sampler, policy, planner);
    returns the feature columns and scales."""
    check_finite_fields(cfg)
    require(cfg.beta > 0, f"beta must be finite and > 0, got {cfg.beta}")
    require(cfg.policy in POLICIES, f"unknown policy {cfg.policy!r}; choose from {POLICIES}")
    in_range("value_gamma", cfg.value_gamma, 0.0, 1.0, lo_open=True)
    require(cfg.random_episodes >= 0, f"random_episodes must be >= 0, got {cfg.random_episodes}")
    cfg.sampler.validate()
    cfg.planner.validate()
    return subset_scales(cfg.features, cfg.feature_scales)


@dataclasses.dataclass(frozen=True)
class BIRLConfig:
    """Bayesian IRL hyperparameters."""

    beta: float = 50.0
    """Boltzmann rationality: P(a | s) proportional to exp(beta Q_w(s, a)), ||w|| = 1."""
    q_source: Literal["lookahead", "grid"] = "lookahead"
    """Action values of the likelihood: the planner's ``lookahead`` values (what it decides on)
    or the TTC-grid root values alone (``grid``: the planner without lookahead)."""
    features: tuple[str, ...] = DEFAULT_FEATURES
    """Reward features (names from REWARD_FEATURES); must include ``collision``."""
    feature_scales: tuple[tuple[str, float], ...] = (("collision", 10.0),)
    """(name, scale) pairs: phi_name is multiplied by scale (others 1). With collision x 10 the
    experts' weights on the sphere give collision about the weight of their other terms (each
    expert weighs collision -1 or -5 against terms of 0.05-0.5), so the uniform prior and the
    random-walk proposal are not confined to a sliver around w_collision = -1."""
    policy: Literal["mean", "map"] = "mean"
    """What the model drives with: the posterior ``mean`` direction or the ``map`` sample."""
    sampler: SamplerConfig = dataclasses.field(
        default_factory=SamplerConfig, metadata={"flag_prefix": "mcmc-"}
    )
    """The Metropolis-Hastings sampler."""
    planner: PlannerConfig = dataclasses.field(
        default_factory=_default_planner, metadata={"flag_prefix": "planner-"}
    )
    """The planner of the likelihood and of the policy (the experts' settings)."""
    value_gamma: float = 1.0
    """Discount of the feature expectations that value policies under the posterior (1: the
    undiscounted episode sums, like the environment's return)."""
    random_episodes: int = 5
    """Random-policy rollouts (rollout seeds) whose feature expectations normalize the EVD
    (0: normalize by the demonstrations' value alone)."""

    @classmethod
    def fast(cls) -> BIRLConfig:
        """Tiny setting for tests."""
        return cls(
            sampler=SamplerConfig(chains=2, samples=120, burn_in=60),
            planner=PlannerConfig(lookahead_steps=1, lookahead_radius=50.0),
            random_episodes=1,
        )

    def validate(self) -> None:
        validate_posterior_fields(self)
        require(self.q_source in Q_SOURCES, f"unknown q_source {self.q_source!r}; {Q_SOURCES}")
        if self.q_source == "lookahead":
            require(self.planner.lookahead_steps >= 1, "q_source lookahead needs lookahead_steps")


# -- the likelihood ------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class BoltzmannData:
    """What the likelihood needs of N demonstrated states (numpy, float64): grid features on the
    subset ``r_phi`` (N S A, k), successors ``next_flat`` (N, S, A) into the flattened (N S)
    values, continuation ``cont = gamma (1 - done(s'))`` (N, S, A), ``root`` (N,), ``n_sweeps``;
    with lookahead, the linear part ``look_phi`` (N, A, k), the discount ``look_disc`` (N, A) of
    the grid value at ``look_end`` (N, A); ``classes`` (N, A) the demonstrated action's class."""

    r_phi: np.ndarray
    next_flat: np.ndarray
    cont: np.ndarray
    root: np.ndarray
    n_sweeps: int
    classes: np.ndarray
    soft: float = 0.0
    look_phi: np.ndarray | None = None
    look_disc: np.ndarray | None = None
    look_end: np.ndarray | None = None

    @property
    def n_states(self) -> int:
        return int(self.root.shape[0])


def boltzmann_data(
    grid: GridDemos, columns: np.ndarray, scales: np.ndarray, planner: PlannerConfig, q_source: str
) -> BoltzmannData:
    """Numpy arrays of the grid MDPs ``grid`` for the likelihood (see :class:`BoltzmannData`)."""
    phi = grid.flat_phi().numpy().astype(np.float64)[..., columns] * scales  # (N, S, A, k)
    n, s, a, k = phi.shape
    nxt = grid.next_state.numpy()
    done = grid.done.numpy()
    cont = planner.gamma * (1.0 - np.take_along_axis(done, nxt.reshape(n, -1), 1)).reshape(
        nxt.shape
    )
    next_flat = nxt + (np.arange(n) * s)[:, None, None]
    common = {
        "r_phi": phi.reshape(-1, k),
        "next_flat": next_flat,
        "cont": cont,
        "root": grid.root.numpy(),
        "n_sweeps": grid.grid_shape[2],
        "soft": float(planner.soft_vi),
    }
    if q_source == "grid":
        return BoltzmannData(classes=grid.action_classes().numpy(), **common)
    look = grid.lookahead
    if look is None or look.steps_per_rollout != planner.lookahead_steps:
        raise DriveILError("the lookahead likelihood needs grid MDPs built with the lookahead")
    steps = look.steps.numpy()
    kk = np.arange(look.steps_per_rollout)
    alive = (kk[None, None] < steps[..., None]) * planner.gamma**kk  # (N, A, K)
    lphi = np.einsum("nak,nakf->naf", alive, look.phi.numpy().astype(np.float64)[..., columns])
    rep = look.rep.numpy()
    classes = rep == np.take_along_axis(rep, grid.acts.numpy()[:, None], 1)
    disc = planner.gamma ** steps.astype(float) * (1.0 - look.crashed.numpy())
    return BoltzmannData(
        classes=classes,
        look_phi=lphi * scales,
        look_disc=disc,
        look_end=look.end.numpy() + (np.arange(n) * s)[:, None],
        **common,
    )


def q_values(data: BoltzmannData, w: np.ndarray) -> np.ndarray:
    """The planner's action values at every demonstrated state for C weight vectors ``w``
    (C, k): (C, N, A). Hard (or soft, ``data.soft``) value iteration on every grid, batched."""
    w = np.atleast_2d(w)
    c = w.shape[0]
    n, s, a = data.next_flat.shape
    r = (data.r_phi @ w.T).T.reshape(c, n, s, a)
    v = np.zeros((c, n * s))
    q = r
    for _ in range(data.n_sweeps):
        q = r + data.cont * v[:, data.next_flat]
        if data.soft > 0:
            m = q.max(-1)
            v = (m + data.soft * np.log(np.exp((q - m[..., None]) / data.soft).sum(-1))).reshape(
                c, -1
            )
        else:
            v = q.max(-1).reshape(c, -1)
    if data.look_phi is None:
        return q[:, np.arange(n), data.root]
    assert data.look_disc is not None and data.look_end is not None
    lin = np.einsum("naf,cf->cna", data.look_phi, w)
    return lin + data.look_disc * v[:, data.look_end]


def log_softmax(x: np.ndarray) -> np.ndarray:
    m = x.max(-1, keepdims=True)
    return x - m - np.log(np.exp(x - m).sum(-1, keepdims=True))


def class_log_likelihood(
    q: np.ndarray, classes: np.ndarray, beta: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per chain: the summed log-likelihood of the demonstrated classes (C,) and the share of
    states whose greedy action lies in the class (C,), from values ``q`` (C, N, A)."""
    lp = log_softmax(beta * q)
    masked = np.where(classes, lp, -np.inf)
    m = masked.max(-1, keepdims=True)
    ll = (m[..., 0] + np.log(np.exp(masked - m).sum(-1))).sum(-1)
    hit = np.take_along_axis(classes[None], q.argmax(-1)[..., None], -1)[..., 0].mean(-1)
    return ll, hit


def boltzmann_log_likelihood(data: BoltzmannData, beta: float):  # noqa: ANN201
    """``log_density(W (C, k)) -> (C,)`` of the Boltzmann likelihood (uniform prior)."""

    def log_density(w: np.ndarray) -> np.ndarray:
        return class_log_likelihood(q_values(data, w), data.classes, beta)[0]

    return log_density


# -- the posterior and its uses (shared with Bayesian REX) ---------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class RewardPosterior:
    """Samples ``samples`` (M, k) of unit weights on the scaled feature subset ``features``
    (scales ``scales``), their log-posteriors, the demonstrations' feature expectations ``mu_demo``
    (k,) and optionally a random policy's ``mu_random`` (k,), discounted by ``value_gamma``."""

    features: tuple[str, ...]
    scales: np.ndarray
    samples: np.ndarray
    log_post: np.ndarray
    mu_demo: np.ndarray
    value_gamma: float
    mu_random: np.ndarray | None = None

    def __post_init__(self) -> None:
        k = len(self.features)
        ok = self.samples.ndim == 2 and self.samples.shape[1] == k and len(self.samples) > 0
        ok = ok and self.log_post.shape == (len(self.samples),) and self.scales.shape == (k,)
        ok = ok and self.mu_demo.shape == (k,)
        ok = ok and (self.mu_random is None or self.mu_random.shape == (k,))
        if not ok:
            raise DriveILError(f"inconsistent posterior arrays for {k} features")

    @property
    def columns(self) -> np.ndarray:
        return subset_scales(self.features, [])[0]

    def mean_direction(self) -> np.ndarray:
        m = self.samples.mean(0)
        n = float(np.linalg.norm(m))
        if n <= 0:
            raise DriveILError("the posterior mean is zero: no direction to drive with")
        return m / n

    def map_sample(self) -> np.ndarray:
        return self.samples[int(np.argmax(self.log_post))]

    def weights(self, which: str) -> np.ndarray:
        """The planner's weight vector over REWARD_FEATURES of the ``mean`` or ``map`` reward."""
        w = self.mean_direction() if which == "mean" else self.map_sample()
        return full_weights(w, self.columns, self.scales)

    def subset_mu(self, mu_full: np.ndarray) -> np.ndarray:
        """A feature-expectation vector over REWARD_FEATURES on the scaled subset."""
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
        }


def posterior_from_state(state: dict[str, Any]) -> RewardPosterior:
    """The posterior :meth:`RewardPosterior.state` wrote (KeyError on a missing key: the loader
    calls that a corrupt model)."""
    features = tuple(str(x) for x in state["features"])
    subset_scales(features, [])  # known names, collision among them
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
    )


def posterior_policy(model: dict[str, Any], name: str) -> TTCPlanner:
    """The planner driven by a saved posterior's mean or MAP reward (``model["policy"]``)."""
    from drive_il.algos.base import config_from_dict
    from drive_il.algos.reward.planner_policy import planner_policy

    which = model["policy"]
    if which not in POLICIES:
        raise DriveILError(f"unknown posterior policy {which!r}")
    planner = config_from_dict(PlannerConfig, model["planner"])
    planner.validate()
    return planner_policy(posterior_from_state(model["posterior"]).weights(which), planner, name)


def demo_feature_expectations(
    demos: Demos, columns: np.ndarray, scales: np.ndarray, gamma: float
) -> np.ndarray:
    """The demonstrations' feature expectations on the scaled subset."""
    from drive_il.algos.reward.planner_policy import feature_expectations

    return feature_expectations([tr.features for tr in demos.trajectories], gamma, columns, scales)


def random_feature_expectations(
    preset: str, episodes: int, columns: np.ndarray, scales: np.ndarray, gamma: float, seed: int
) -> tuple[np.ndarray | None, int]:
    """A uniformly random policy's feature expectations from ``episodes`` rollouts on rollout
    seeds (None for 0 episodes), and the environment steps spent."""
    if episodes <= 0:
        return None, 0
    from drive_il.algos.reward.planner_policy import rollout_mu, rollout_seeds
    from drive_il.policies import load_policy as load_spec

    seeds = rollout_seeds([], episodes, seed=seed, paired=False)
    mu, eps = rollout_mu(load_spec("random"), preset, seeds, gamma, columns, scales)
    return mu, sum(len(e.trajectory) for e in eps)


def posterior_stats(post: RewardPosterior, chains: Chains) -> dict[str, Any]:
    """The summary figures both learners report: chain diagnostics, the mean and MAP weights by
    feature, 95 % credible intervals."""
    ci = post.credible_intervals()
    return {
        **chains.diagnostics(),
        "n_samples": len(post.samples),
        "mean_weights": dict(zip(post.features, map(float, post.mean_direction()))),
        "map_weights": dict(zip(post.features, map(float, post.map_sample()))),
        "credible_95": {n: [lo, hi] for n, (_, lo, hi) in ci.items()},
    }


def initial_states(chains: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """Random unit vectors, one per chain."""
    x = rng.standard_normal((chains, k))
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def run_sampler(
    log_density: Any,
    k: int,
    cfg: SamplerConfig,
    rng: np.random.Generator,
    progress: bool,
    desc: str,
) -> Chains:
    """The configured sampler from random unit starts."""
    from drive_il.algos.reward.mcmc import metropolis_hastings

    return metropolis_hastings(
        log_density,
        initial_states(cfg.chains, k, rng),
        iterations=cfg.samples,
        burn_in=cfg.burn_in,
        thin=cfg.thin,
        step=cfg.step,
        rng=rng,
        adapt=cfg.adapt,
        target_accept=cfg.target_accept,
        progress=progress,
        desc=desc,
    )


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
) -> Result:
    """The :class:`Result` of a posterior learner: the planner with the mean or MAP reward."""
    from drive_il.algos.reward.planner_policy import planner_policy
    from drive_il.checkpoints import plain

    planner = cfg.planner
    return Result(
        algo=algo,
        policy=planner_policy(post.weights(cfg.policy), planner, f"{algo}-{cfg.policy}"),
        config=cfg,
        model={
            "posterior": post.state(),
            "policy": cfg.policy,
            "planner": plain(dataclasses.asdict(planner)),
        },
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


# -- training ------------------------------------------------------------------------------------
def train(
    cfg: BIRLConfig,
    demos: Demos,
    *,
    seed: int,
    progress: bool = False,
    workers: int = 1,
    grid: GridDemos | None = None,
) -> Result:
    """Bayesian IRL on ``demos`` (re-simulated on ``demos.preset`` to build their grid MDPs, or
    ``grid``, built beforehand from them with the lookahead of ``cfg.planner``)."""
    from drive_il.algos.reward.maxent_grid import build_grid_demos

    t0 = time.perf_counter()
    cfg.validate()
    columns, scales = subset_scales(cfg.features, cfg.feature_scales)
    demos.require(1, "birl")
    env_steps = 0
    if grid is None:
        look = cfg.planner if cfg.q_source == "lookahead" else None
        grid = build_grid_demos(demos.trajectories, demos.preset, lookahead=look, progress=progress)
        env_steps += len(grid)
    elif grid.seeds != tuple(int(tr.seed) for tr in demos.trajectories):
        raise DriveILError("the grid MDPs were built from other demonstrations")
    data = boltzmann_data(grid, columns, scales, cfg.planner, cfg.q_source)
    build_time = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    chains = run_sampler(
        boltzmann_log_likelihood(data, cfg.beta), len(columns), cfg.sampler, rng, progress, "birl"
    )
    mu_r, steps = random_feature_expectations(
        demos.preset, cfg.random_episodes, columns, scales, cfg.value_gamma, seed
    )
    post = RewardPosterior(
        features=tuple(cfg.features),
        scales=scales,
        samples=chains.flat(),
        log_post=chains.log_post.reshape(-1),
        mu_demo=demo_feature_expectations(demos, columns, scales, cfg.value_gamma),
        value_gamma=cfg.value_gamma,
        mu_random=mu_r,
    )
    acc = {
        which: float(class_log_likelihood(q_values(data, w), data.classes, cfg.beta)[1][0])
        for which, w in (("mean", post.mean_direction()), ("map", post.map_sample()))
    }
    stats = {
        "n_states": data.n_states,
        "q_source": cfg.q_source,
        "build_time_s": build_time,
        "accuracy_mean": acc["mean"],
        "accuracy_map": acc["map"],
    }
    return posterior_result(
        "birl", cfg, post, chains, demos, t0=t0, env_steps=env_steps + steps, stats=stats
    )


def load_policy(model: dict[str, Any], name: str) -> TTCPlanner:
    """The planner with the saved posterior's mean or MAP reward."""
    return posterior_policy(model, name)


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
