"""Active queries for Bayesian IRL: ask the expert for its action where the posterior is least
sure which action is best (Lopes, Melo & Montesano 2009, "Active learning for reward estimation
in inverse reinforcement learning"; Brown, Cui & Niekum 2018, "Risk-aware active inverse
reinforcement learning").

Loop
----
Start from the demonstrations' posterior (:mod:`~drive_il.algos.reward.birl`). Each round

1. rolls out the current policy (the planner with the posterior's mean or MAP reward) on
   training episode seeds: a pool of the learner's own states ``s``;
2. scores every pool state by the entropy of the posterior's greedy action,

       H(s) = - sum_a p_a(s) log p_a(s),   p_a(s) = (1 / M) #{j : argmax_b Q(s, b; w_j) = a},

   over M posterior samples ``w_j`` spread evenly over the chains (``Q``: the likelihood's own
   action values, :func:`~drive_il.algos.reward.birl.q_values`, on the pool states' grid MDPs);
3. asks the expert for its action at the ``k`` pool states of highest entropy (``selection =
   "uncertainty"``; ties broken at random) or at ``k`` pool states drawn uniformly
   (``"random"``: the baseline at the same query budget), one query per state;
4. adds the answered (state, action) pairs to the Boltzmann likelihood as further demonstrated
   pairs and samples the posterior again,

until ``queries`` expert queries are spent. Lopes et al. score states by the entropy of the
posterior's action distribution; the entropy of the greedy action is its hard-max form, the
quantity the driving policy depends on.

Seeds: the pool episodes use training seed ``seed``'s block
(:func:`~drive_il.algos.cloning.labels.training_seeds`, skipping the demonstrations' seeds),
consumed in order; the random selection and tie-breaks draw from a generator seeded from the
block's first seed and the round. Every posterior is sampled with the same sampler seed
(common random numbers: the posteriors of two selections differ only by their data).

Light to import: torch and the simulator load when the grid MDPs are built or a policy runs.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from drive_il.algos.base import Demos, Result, at_least, check_finite_fields, records_curve, require
from drive_il.algos.reward.birl import BIRLConfig, BoltzmannData, boltzmann_data, q_values
from drive_il.algos.reward.birl import train as birl_train
from drive_il.algos.reward.posterior import (
    SamplerConfig,
    posterior_from_state,
    posterior_policy,
    posterior_table,
    spread,
)
from drive_il.algos.reward.posterior import describe as describe_posterior
from drive_il.errors import one_of
from drive_il.planners.config import PlannerConfig
from drive_il.seeds import DEMO_SEED_STRIDE, episode_block

if TYPE_CHECKING:
    from drive_il.algos.reward.maxent_grid import GridDemos
    from drive_il.planners.ttc_vi import TTCPlanner
    from drive_il.types import Policy, Trajectory

NAME = "birl-active"
Selection = Literal["uncertainty", "random"]
SELECTIONS: tuple[str, ...] = ("uncertainty", "random")
MAX_POOL_EPISODES = 50
"""At most this many pool episodes a round: the pool grows past ``pool_episodes`` only while
it holds fewer states than the round's queries (short episodes on small presets)."""
SCORE_CHUNK = 32
"""Posterior samples per batched value-iteration call when scoring a pool (memory bound)."""


@dataclasses.dataclass(frozen=True)
class ActiveBIRLConfig:
    """Active Bayesian IRL hyperparameters."""

    selection: Selection = "uncertainty"
    """Which pool states the expert labels: the ``uncertainty`` ones (highest entropy of the
    posterior's greedy action) or ``random`` ones (the baseline at the same budget)."""
    queries: int = 40
    """Expert queries in all (one per labeled state), beyond the demonstrations."""
    queries_per_round: int = 10
    """Queries per round; the posterior is sampled again after each round."""
    pool_episodes: int = 2
    """Rollouts of the current policy a round, whose states form the query pool (more if they
    hold fewer states than the round's queries)."""
    score_samples: int = 200
    """Posterior samples (evenly spaced over the kept ones) that score the pool states."""
    demo_prefix: int = 0
    """Keep only the first ``demo_prefix`` steps of each demonstration (0: whole episodes): a
    start from which the demonstrations alone leave the reward unidentified, so that what the
    queries add can show in the score."""
    birl: BIRLConfig = dataclasses.field(
        default_factory=lambda: BIRLConfig(
            sampler=SamplerConfig(
                samples=3000,
                burn_in=1000,
                step=0.05,
                target_accept=0.25,
                init_candidates=64,
                proposal="adaptive",
            )
        )
    )
    """Bayesian IRL (likelihood, sampler, planner) of every round."""

    @classmethod
    def fast(cls) -> ActiveBIRLConfig:
        """Tiny setting for tests."""
        return cls(queries=4, queries_per_round=2, pool_episodes=1, score_samples=20,
                   birl=BIRLConfig.fast())  # fmt: skip

    @property
    def rounds(self) -> int:
        """Query rounds: ``ceil(queries / queries_per_round)`` (the last may ask fewer)."""
        return math.ceil(self.queries / self.queries_per_round)

    def validate(self) -> None:
        check_finite_fields(self)
        one_of(self.selection, SELECTIONS, "selection")
        at_least(self, 1, "queries", "queries_per_round")
        require(
            self.queries_per_round <= self.queries,
            f"queries_per_round ({self.queries_per_round}) must not exceed queries "
            f"({self.queries})",
        )
        at_least(self, 1, "pool_episodes")
        require(
            self.pool_episodes <= MAX_POOL_EPISODES,
            f"pool_episodes must be <= {MAX_POOL_EPISODES}, got {self.pool_episodes}",
        )
        at_least(self, 2, "score_samples")
        at_least(self, 0, "demo_prefix")
        require(
            self.rounds * MAX_POOL_EPISODES <= DEMO_SEED_STRIDE,
            f"{self.rounds} rounds may need more pool episodes than the {DEMO_SEED_STRIDE} "
            "episode seeds of a training seed",
        )
        self.birl.validate()


# -- scoring and selection (numpy) ---------------------------------------------------------------
def greedy_entropy(q: np.ndarray) -> np.ndarray:
    """Entropy (nats) of the greedy action over posterior samples: ``q`` (M, N, A) -> (N,)."""
    q = np.asarray(q)
    m, n, a = q.shape
    greedy = q.argmax(-1)  # (M, N)
    counts = np.zeros((n, a))
    np.add.at(counts, (np.broadcast_to(np.arange(n), (m, n)), greedy), 1.0)
    p = counts / m
    with np.errstate(divide="ignore", invalid="ignore"):
        return -(np.where(p > 0, p * np.log(p), 0.0)).sum(-1)


def select_states(
    scores: np.ndarray, k: int, selection: str, rng: np.random.Generator
) -> np.ndarray:
    """Indices of ``k`` states: the highest ``scores`` first (ties in random order) for
    ``uncertainty``, a uniform draw without replacement for ``random``."""
    n = len(scores)
    if not 0 <= k <= n:
        raise ValueError(f"cannot choose {k} of {n} states")
    if selection == "random":
        return np.sort(rng.choice(n, size=k, replace=False))
    if selection != "uncertainty":
        raise ValueError(f"unknown selection {selection!r}")
    order = np.lexsort((rng.random(n), -np.asarray(scores, dtype=float)))
    return order[:k]


def score_pool(data: BoltzmannData, samples: np.ndarray, m: int) -> np.ndarray:
    """:func:`greedy_entropy` of every pool state under ``m`` of the posterior ``samples``
    (M, k), evenly spaced (all of them if there are fewer)."""
    w = spread(samples, m)
    q = np.concatenate(
        [q_values(data, w[i : i + SCORE_CHUNK]) for i in range(0, len(w), SCORE_CHUNK)]
    )
    return greedy_entropy(q)


# -- the pool and the expert's answers -----------------------------------------------------------
def grid_rows(grid: GridDemos, idx: np.ndarray, acts: np.ndarray) -> GridDemos:
    """The grid MDPs of the states ``idx`` of ``grid`` with demonstrated actions ``acts``."""
    import torch

    rows = grid.select(torch.as_tensor(np.asarray(idx, dtype=np.int64)))
    return dataclasses.replace(rows, acts=torch.as_tensor(np.asarray(acts, dtype=np.int64)))


def ask_expert(
    expert: Policy,
    trajectories: list[Trajectory],
    chosen: list[tuple[int, int]],
    preset: str,
    obs_type: str,
) -> tuple[np.ndarray, int]:
    """The expert's greedy action at each (episode, step) of ``chosen`` (one query each), on
    the re-simulated pool episodes (:func:`drive_il.data.rollout.replay`), and the
    environment steps replayed."""
    from drive_il.data.rollout import replay
    from drive_il.envs import make_env

    want: dict[int, dict[int, int]] = {}
    for i, (e, t) in enumerate(chosen):
        want.setdefault(e, {})[t] = i
    acts = np.full(len(chosen), -1, dtype=np.int64)
    steps = 0
    env = make_env(preset, obs_type=obs_type)
    try:
        for e, at in sorted(want.items()):
            tr = trajectories[e]
            for t, obs in replay(env, tr, where=f"pool episode (seed {tr.seed})"):
                steps += 1
                if t in at:
                    acts[at[t]] = int(np.argmax(expert.action_probs(obs, env)))
                if t >= max(at):
                    break
    finally:
        env.close()
    return acts, steps


def pool_episodes(
    policy: Policy, preset: str, obs_type: str, seeds: list[int], want_episodes: int, need: int
) -> tuple[list[Trajectory], int]:
    """Rollouts of ``policy`` on ``seeds`` in order: ``want_episodes`` of them, more while they
    hold fewer than ``need`` states; the trajectories and the seeds consumed."""
    from drive_il.data.rollout import iter_episodes
    from drive_il.errors import DriveILError

    out: list[Trajectory] = []
    states = 0
    it = iter_episodes(policy, preset, seeds, obs_type=obs_type)
    try:
        for e in it:
            out.append(e.trajectory)
            states += len(e.trajectory)
            if len(out) >= want_episodes and states >= need:
                return out, len(out)
    finally:  # closed on leaving: its environment is released before the next rollout's
        getattr(it, "close", lambda: None)()
    raise DriveILError(
        f"{len(out)} pool episodes hold {states} states, fewer than the round's {need} queries"
    )


# -- training ------------------------------------------------------------------------------------
def train(
    cfg: ActiveBIRLConfig,
    demos: Demos,
    *,
    seed: int,
    progress: bool = False,
    workers: int = 1,
) -> Result:
    """Active Bayesian IRL from ``demos`` with ``demos.expert`` answering the queries (see the
    module docstring).

    Each record is one query round: ``round``, ``queries`` (this round), ``queries_cumulative``,
    ``expert_labels`` (demonstrated steps plus queries so far), ``pool_episodes``,
    ``pool_states``, ``pool_first_seed``, the greedy-action entropy of the chosen states
    (``uncertainty_chosen``, mean) and of the pool (``uncertainty_pool``, mean;
    ``uncertainty_pool_max``), ``agreement`` (share of the chosen states where the policy that
    drove the pool took an action of the expert's class), the new posterior's sampler
    diagnostics (``accept_rate``, ``rhat_max``, ``ess_min``, ``sampling_time_s``),
    ``accuracy_mean`` (its mean reward's greedy agreement on all labeled states) and
    ``weights`` (the planner's weights over REWARD_FEATURES of the policy it drives with);
    ``stats["initial_*"]`` hold the same figures of the demonstrations-only posterior, and
    ``model["initial_weights"]`` its weights."""
    from drive_il.algos.cloning.labels import ExpertCache, queried_expert, training_seeds
    from drive_il.algos.reward.maxent_grid import build_grid_demos
    from drive_il.algos.reward.model import subset_scales

    t0 = time.perf_counter()
    cfg.validate()
    if cfg.demo_prefix:
        demos = demos.heads(cfg.demo_prefix)
    demos.require(1, NAME)
    expert = ExpertCache(queried_expert(demos, NAME))
    bcfg = cfg.birl
    columns, scales = subset_scales(bcfg.features, bcfg.feature_scales)
    look = bcfg.planner if bcfg.q_source == "lookahead" else None
    grid = build_grid_demos(demos.trajectories, demos.preset, lookahead=look, progress=progress)
    env_steps = len(grid)
    build_time = time.perf_counter() - t0
    quiet = dataclasses.replace(bcfg, random_episodes=0)  # the last round's posterior has them

    def sample(extra: BoltzmannData | None, last: bool) -> Result:
        return birl_train(
            bcfg if last else quiet, demos, seed=seed, progress=progress, grid=grid, extra=extra
        )

    res = sample(None, False)
    initial = _posterior_figures(res)
    first = episode_block(seed).start
    seeds = training_seeds(
        seed, cfg.rounds * MAX_POOL_EPISODES, [int(tr.seed) for tr in demos.trajectories]
    )
    extra: BoltzmannData | None = None
    used = 0
    records: list[dict[str, Any]] = []
    for r in range(1, cfg.rounds + 1):
        k = min(cfg.queries_per_round, cfg.queries - sum(x["queries"] for x in records))
        policy = res.policy
        pool, n_eps = pool_episodes(
            policy, demos.preset, demos.obs_type, seeds[used:], cfg.pool_episodes, k
        )
        pool_first = seeds[used]
        used += n_eps
        env_steps += sum(len(tr) for tr in pool)
        t1 = time.perf_counter()
        pgrid = build_grid_demos(pool, demos.preset, lookahead=look)
        build_time += time.perf_counter() - t1
        env_steps += len(pgrid)
        pdata = boltzmann_data(pgrid, columns, scales, bcfg.planner, bcfg.q_source)
        samples = posterior_from_state(res.model["posterior"]).samples
        h = score_pool(pdata, samples, cfg.score_samples)
        rng = np.random.default_rng([first, r])
        idx = select_states(h, k, cfg.selection, rng)
        where = [(int(pgrid.episode[i]), int(pgrid.step[i])) for i in idx]
        asked, replayed = ask_expert(expert, pool, where, demos.preset, demos.obs_type)
        env_steps += replayed
        new = boltzmann_data(
            grid_rows(pgrid, idx, asked), columns, scales, bcfg.planner, bcfg.q_source
        )
        agree = float(new.classes[np.arange(len(idx)), pgrid.acts.numpy()[idx]].mean())
        extra = new if extra is None else extra.concat(new)
        res = sample(extra, r == cfg.rounds)
        done = int(extra.n_states)
        records.append(
            {
                "round": r,
                "queries": int(len(idx)),
                "queries_cumulative": done,
                "expert_labels": demos.steps + done,
                "pool_episodes": n_eps,
                "pool_states": int(len(h)),
                "pool_first_seed": int(pool_first),
                "uncertainty_chosen": float(h[idx].mean()),
                "uncertainty_pool": float(h.mean()),
                "uncertainty_pool_max": float(h.max()),
                "agreement": agree,
                **_posterior_figures(res),
            }
        )
    queries = records[-1]["queries_cumulative"]
    if expert.queries != queries:  # a bug, not bad input
        raise AssertionError(f"{expert.queries} expert queries made, {queries} counted")
    stats = {
        **res.stats,
        "build_time_s": build_time,
        "selection": cfg.selection,
        "expert_queries": queries,
        "rounds": len(records),
        **{f"initial_{k}": v for k, v in initial.items() if k != "weights"},
    }
    return dataclasses.replace(
        res,
        algo=NAME,
        policy=posterior_policy(res.model, f"{NAME}-{bcfg.policy}"),
        config=cfg,
        train_time_s=time.perf_counter() - t0,
        expert_labels=demos.steps + queries,
        env_steps=env_steps + res.env_steps,
        model={**res.model, "initial_weights": initial["weights"]},
        stats=stats,
        records=records,
    )


def _posterior_figures(res: Result) -> dict[str, Any]:
    """The per-round figures of one posterior (see :func:`train`)."""
    s = res.stats
    post = posterior_from_state(res.model["posterior"])
    return {
        "accept_rate": float(s["accept_rate"]),
        "rhat_max": float(s["rhat_max"]),
        "ess_min": float(s["ess_min"]),
        "sampling_time_s": float(s["sampling_time_s"]),
        "accuracy_mean": float(s["accuracy_mean"]),
        "weights": [float(x) for x in post.weights(res.model["policy"])],
    }


# -- hooks ---------------------------------------------------------------------------------------
def load_policy(model: dict[str, Any], name: str) -> TTCPlanner:
    """The planner with the final posterior's mean or MAP reward."""
    return posterior_policy(model, name)


def policy_of_weights(weights: list[float], planner: PlannerConfig, name: str) -> TTCPlanner:
    """The planner driven by one round's ``weights`` (a record's), e.g. to evaluate it."""
    from drive_il.algos.reward.planner_policy import planner_policy

    return planner_policy(np.asarray(weights, dtype=float), planner, name)


def describe(res: Result) -> list[str]:
    """What ``drive-il train birl-active`` prints: the queries, then the final posterior."""
    lines = [
        f"{res.algo}: {res.stats['expert_queries']} expert queries ({res.stats['selection']}) "
        f"in {res.stats['rounds']} rounds beyond {res.demo_steps} demonstrated steps"
    ]
    for r in res.records:
        lines.append(
            f"  round {r['round']}: {r['queries']} queries from {r['pool_states']} pool states, "
            f"mean entropy chosen {r['uncertainty_chosen']:.3f} (pool {r['uncertainty_pool']:.3f}),"
            f" agreement {r['agreement']:.2f}, R-hat max {r['rhat_max']:.3f}"
        )
    return lines + describe_posterior(res)


def bench_tables(res: Result) -> dict[str, list[dict[str, Any]]]:
    """The final posterior's weights and the query rounds (without their weight vectors)."""
    post = posterior_from_state(res.model["posterior"])
    rounds = [{k: v for k, v in r.items() if k != "weights"} for r in res.records]
    return {f"{res.algo}_posterior": posterior_table(post), f"{res.algo}_rounds": rounds}


def bench_curves(res: Result) -> list[dict[str, Any]]:
    """The chosen states' mean greedy-action entropy against the expert queries so far."""
    return records_curve(
        res,
        f"{res.algo}_uncertainty",
        "queries_cumulative",
        "uncertainty_chosen",
        xlabel="expert queries",
        ylabel="entropy of the chosen states (nats)",
    )


__all__ = [
    "SELECTIONS",
    "ActiveBIRLConfig",
    "bench_curves",
    "bench_tables",
    "describe",
    "greedy_entropy",
    "load_policy",
    "policy_of_weights",
    "select_states",
    "train",
]
