"""Demonstration sufficiency (Trinh, Chen & Brown, "Autonomous assessment of demonstration
sufficiency via Bayesian inverse reinforcement learning", HRI 2024): Bayesian IRL
(:mod:`~drive_il.algos.reward.birl`) on one more demonstration at a time, until the learner is
confident that its policy is within a margin of the demonstrator.

Loop
----
For ``n = n_0, n_0 + 1, ..`` (at most ``max_demos`` and the demonstrations given):

1. add demonstration ``n`` to the Boltzmann likelihood (its TTC-grid MDPs and lookahead
   rollouts are built once, then appended to those of the earlier ones);
2. sample the posterior over unit reward weights ``w`` by Metropolis-Hastings, the chains
   warm-started from check ``n - 1``'s: their final states, adapted steps and learned proposal
   covariance (a shorter run: one more demonstration moves the posterior little);
3. take the MAP (or posterior-mean) reward's planner ``pi_n`` and estimate its feature
   expectations ``mu_pi`` by rollouts on the n demonstrations' own reset seeds (``paired``:
   common random numbers, so a policy that drives like the demonstrator on those starts has
   EVD 0 under every sample; an in-sample estimate), or by Monte Carlo on fresh rollout
   seeds;
4. the normalized expected value difference to the demonstrations under every sample ``w_j``::

       nEVD_j = w_j . (mu_D - mu_pi) / w_j . (mu_D - mu_random)

   (:meth:`~drive_il.algos.reward.posterior.RewardPosterior.evaluate`; ``mu_D`` the first ``n``
   demonstrations', ``mu_random`` a uniformly random policy's), and its ``alpha``-VaR, the
   high-confidence upper bound on the ``alpha``-quantile over the samples (Brown & Niekum 2018);
5. stop when ``VaR_alpha(nEVD) < threshold``: with confidence ``alpha`` the policy falls short of
   the demonstrations by less than ``threshold`` of the demonstrations' margin over random.

That is ``reference = "demos"``: the demonstrations' feature expectations stand in for the
optimal policy, so one set of rollouts per check serves every sample; a policy that reproduces
the demonstrations on their own starts then has EVD 0 under every sample, however wide the
posterior. The paper measures the EVD against each sample's optimal policy instead
(``reference = "optimal"``): for ``K`` samples spread over the chains, the planner driven by
``w_j`` is rolled out on the same starts as ``pi_n``, and::

       nEVD_j = w_j . (mu_j - mu_pi) / w_j . (mu_j - mu_random)

(``mu_j`` that planner's feature expectations), so the spread of the posterior's optimal
policies enters the VaR; ``K`` times the rollouts a check. The saved model is the stopped
check's posterior, driving like ``birl``'s.

Light to import: torch and the simulator load when the grid MDPs are built or a policy runs.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from drive_il.algos.base import (
    Demos,
    Result,
    at_least,
    check_finite_fields,
    in_range,
    records_curve,
    require,
)
from drive_il.algos.reward.birl import (
    BIRLConfig,
    boltzmann_data,
    boltzmann_log_likelihood,
)
from drive_il.algos.reward.mcmc import var_bound
from drive_il.algos.reward.model import full_weights
from drive_il.algos.reward.posterior import (
    RewardPosterior,
    SamplerConfig,
    chains_posterior,
    posterior_from_state,
    posterior_policy,
    posterior_result,
    posterior_table,
    random_feature_expectations,
    run_sampler,
    spread,
)
from drive_il.algos.reward.posterior import describe as describe_posterior
from drive_il.errors import DriveILError, one_of

__all__ = ["SufficiencyConfig", "bench_curves", "describe", "for_budget", "load_policy", "train"]

if TYPE_CHECKING:
    from drive_il.algos.reward.maxent_grid import GridDemos
    from drive_il.algos.reward.mcmc import Chains
    from drive_il.planners.ttc_vi import TTCPlanner

ALGO = "birl-sufficient"
Reference = Literal["demos", "optimal"]
REFERENCES: tuple[str, ...] = ("demos", "optimal")


@dataclasses.dataclass(frozen=True)
class SufficiencyConfig:
    """Demonstration sufficiency settings."""

    threshold: float = 0.05
    """Stop once the alpha-VaR of the policy's normalized EVD to the demonstrations falls below
    this (0.05: within 5 % of the demonstrations' margin over random)."""
    alpha: float = 0.95
    """VaR level: the alpha-quantile over posterior samples of the normalized EVD."""
    delta: float = 0.05
    """The VaR is the upper 1 - delta confidence bound on that quantile from the samples
    (Brown & Niekum's order statistic; 0.5 gives the plain empirical quantile)."""
    max_demos: int = 20
    """Most demonstrations to add (the loop also ends when the given ones run out)."""
    initial_demos: int = 1
    """Demonstrations added before the first check."""
    paired: bool = True
    """Estimate each check's policy's feature expectations on the first n demonstrations' own
    reset seeds, one rollout each (common random numbers: the difference to the demonstrator
    on the same starts, free of the starts' sampling noise, but in-sample), instead of on
    ``rollouts`` fresh rollout seeds (out of sample; the demonstrations' own sampling noise
    then enters the EVD)."""
    rollouts: int = 10
    """Monte Carlo rollouts per check on fresh rollout seeds (when not ``paired``)."""
    reference: Reference = "demos"
    """What the EVD of sample ``w_j`` is measured against: the ``demos``' feature expectations,
    or the ``optimal`` policy under ``w_j`` (the planner driven by it, rolled out on the same
    starts; Trinh et al.'s definition)."""
    reference_samples: int = 40
    """With ``reference = "optimal"``: the posterior samples (spread over the chains) whose
    planners are rolled out, over which the VaR is taken (at 40 and alpha = delta = 0.05 the
    bound is their largest nEVD)."""
    warm_samples: int = 2000
    """Steps per chain, burn-in included, at every check after the first (warm-started from
    the previous check's final states, adapted steps and learned proposal covariance; the
    first check uses the sampler's settings)."""
    warm_burn_in: int = 500
    """Burn-in steps per chain of a warm-started check."""
    birl: BIRLConfig = dataclasses.field(default_factory=lambda: BIRLConfig(policy="map"))
    """Bayesian IRL (likelihood, sampler, planner) at every check."""

    @classmethod
    def fast(cls) -> SufficiencyConfig:
        """Tiny setting for tests: one check on two demonstrations."""
        return cls(
            initial_demos=2,
            max_demos=2,
            rollouts=1,
            warm_samples=60,
            warm_burn_in=30,
            birl=dataclasses.replace(BIRLConfig.fast(), policy="map"),
        )

    def validate(self) -> None:
        check_finite_fields(self)
        in_range("threshold", self.threshold, 0.0, 1.0, lo_open=True, hi_open=True)
        in_range("alpha", self.alpha, 0.0, 1.0, lo_open=True, hi_open=True)
        in_range("delta", self.delta, 0.0, 1.0, lo_open=True, hi_open=True)
        at_least(self, 1, "max_demos")
        require(
            1 <= self.initial_demos <= self.max_demos,
            f"initial_demos must lie in 1 .. max_demos ({self.max_demos}), "
            f"got {self.initial_demos}",
        )
        at_least(self, 1, "rollouts")
        one_of(self.reference, REFERENCES, "reference")
        at_least(self, 1, "reference_samples", "warm_samples")
        require(
            0 <= self.warm_burn_in < self.warm_samples,
            f"warm_burn_in must lie in 0 .. warm_samples - 1 ({self.warm_samples - 1}), "
            f"got {self.warm_burn_in}",
        )
        self.birl.validate()
        require(
            self.birl.random_episodes >= 1,
            "random_episodes must be >= 1: the normalized EVD needs a random policy's feature "
            "expectations",
        )
        self.warm_sampler().validate()

    def warm_sampler(self) -> SamplerConfig:
        """The sampler of every check after the first (no random starts: warm-started)."""
        return dataclasses.replace(
            self.birl.sampler,
            samples=self.warm_samples,
            burn_in=self.warm_burn_in,
            init_candidates=0,
        )


def for_budget(cfg: SufficiencyConfig, budget: int) -> SufficiencyConfig:
    """The bench's budget is the most demonstrations the loop may add."""
    return dataclasses.replace(cfg, max_demos=budget, initial_demos=min(cfg.initial_demos, budget))


# -- the loop ------------------------------------------------------------------------------------
def stop_loop(
    assess: Callable[[int], dict[str, Any]], first: int, last: int, threshold: float
) -> tuple[list[dict[str, Any]], str]:
    """``assess(n)`` for ``n = first .. last`` until a record's ``nevd_var`` falls below
    ``threshold`` (NaN never does): the records (each marked ``sufficient``) and why it ended
    (``threshold`` or ``max_demos``)."""
    records: list[dict[str, Any]] = []
    for n in range(first, last + 1):
        rec = assess(n)
        var = float(rec["nevd_var"])
        rec["sufficient"] = bool(math.isfinite(var) and var < threshold)
        records.append(rec)
        if rec["sufficient"]:
            return records, "threshold"
    return records, "max_demos"


@dataclasses.dataclass(frozen=True, eq=False)
class Sufficiency:
    """What :func:`run_sufficiency` ends with: the per-check records, why it stopped, the
    stopped check's posterior and chains, the demonstrations used, environment steps, the
    number of demonstrated states and the time spent building their MDPs."""

    records: list[dict[str, Any]]
    stop_reason: str
    posterior: RewardPosterior
    chains: Chains
    demos_used: int
    env_steps: int
    n_states: int
    build_time_s: float


def run_sufficiency(
    cfg: SufficiencyConfig,
    demos: Demos,
    *,
    seed: int,
    progress: bool = False,
    workers: int = 1,
    grids: Sequence[GridDemos] | None = None,
) -> Sufficiency:
    """The loop of the module doc on ``demos`` (re-simulated on ``demos.preset``; or ``grids``:
    one :class:`~drive_il.algos.reward.maxent_grid.GridDemos` per demonstration, built with
    ``cfg.birl.planner``'s lookahead)."""
    from drive_il.algos.reward.maxent_grid import build_grid_demos
    from drive_il.algos.reward.model import subset_scales
    from drive_il.algos.reward.planner_policy import planner_policy, rollout_mu, rollout_seeds

    cfg.validate()
    b = cfg.birl
    demos.require(1, ALGO)
    if grids is not None and len(grids) < min(len(demos), cfg.max_demos):
        raise DriveILError(f"{len(grids)} grid MDP sets for {len(demos)} demonstrations")
    t_start = time.perf_counter()
    columns, scales = subset_scales(b.features, b.feature_scales)
    last = min(cfg.max_demos, len(demos))
    first = min(cfg.initial_demos, last)
    rng = np.random.default_rng(seed)
    mu_r, env_steps = random_feature_expectations(
        demos.preset, b.random_episodes, columns, scales, b.value_gamma, seed
    )
    state: dict[str, Any] = {"data": None, "chains": None, "post": None, "build": 0.0, "n": 0}
    look = b.planner if b.q_source == "lookahead" else None

    def add_until(n: int) -> None:
        """The likelihood data of the first ``n`` demonstrations."""
        while state["n"] < n:
            add(state["n"])
            state["n"] += 1

    def add(i: int) -> None:
        nonlocal env_steps
        t0 = time.perf_counter()
        tr = demos.trajectories[i]
        if grids is None:
            grid = build_grid_demos([tr], demos.preset, lookahead=look)
            env_steps += len(grid)
        else:
            grid = grids[i]
            if grid.seeds != (int(tr.seed),):
                raise DriveILError(f"grid MDPs {i} were built from another demonstration")
        part = boltzmann_data(grid, columns, scales, b.planner, b.q_source)
        state["data"] = part if state["data"] is None else state["data"].concat(part)
        state["build"] += time.perf_counter() - t0

    def assess(n: int) -> dict[str, Any]:
        nonlocal env_steps
        t0 = time.perf_counter()
        add_until(n)
        prev: Chains | None = state["chains"]
        chains = run_sampler(
            boltzmann_log_likelihood(state["data"], b.beta),
            len(columns),
            b.sampler if prev is None else cfg.warm_sampler(),
            rng,
            progress,
            f"{ALGO} n={n}",
            warm=prev,
        )
        sub = demos.first(n)
        post = chains_posterior(b, chains, sub, columns, scales, mu_r)
        policy = planner_policy(post.weights(b.policy), b.planner, f"{ALGO}-n{n}")
        if cfg.paired:  # the planner and the simulator are deterministic: one rollout a seed
            seeds = rollout_seeds([tr.seed for tr in sub.trajectories], n, seed=seed)
        else:
            seeds = rollout_seeds([], cfg.rollouts, seed=seed, paired=False)
        mu_pi, eps = rollout_mu(
            policy, demos.preset, seeds, b.value_gamma, columns, scales, workers=workers
        )
        env_steps += sum(len(e.trajectory) for e in eps)
        if cfg.reference == "optimal":
            nevd, evd, ref_eps = optimal_reference_evd(
                post, mu_pi, mu_r, b, seeds, demos.preset, cfg.reference_samples, workers
            )
            env_steps += ref_eps
            ev = {
                "nevd_var": var_bound(nevd, cfg.alpha, cfg.delta) if nevd.size else math.nan,
                "nevd_mean": float(nevd.mean()) if nevd.size else math.nan,
                "evd_var": var_bound(evd, cfg.alpha, cfg.delta),
                "evd_mean": float(evd.mean()),
            }
        else:
            ev = post.evaluate(mu_pi, alpha=1.0 - cfg.alpha, delta=cfg.delta)
        diag = chains.diagnostics()
        state["chains"], state["post"] = chains, post
        return {
            "demos": n,
            "demo_steps": sub.steps,
            "reference": cfg.reference,
            "nevd_var": ev["nevd_var"],
            "nevd_mean": ev["nevd_mean"],
            "evd_var": ev["evd_var"],
            "evd_mean": ev["evd_mean"],
            "rollouts": len(eps),
            "rollout_return": float(np.mean([e.stats["return"] for e in eps])),
            "rollout_crash_rate": float(np.mean([e.stats["crashed"] for e in eps])),
            "accept_rate": diag["accept_rate"],
            "rhat_max": diag["rhat_max"],
            "ess_min": diag["ess_min"],
            "sampling_time_s": diag["sampling_time_s"],
            "wall_time_s": time.perf_counter() - t0,
            "elapsed_s": time.perf_counter() - t_start,
        }

    add_until(first - 1)  # the demonstrations before the first check
    records, reason = stop_loop(_with_progress(assess, progress, last), first, last, cfg.threshold)
    if reason == "max_demos" and last < cfg.max_demos:
        reason = "demonstrations"  # the given ones ran out before max_demos
    return Sufficiency(
        records=records,
        stop_reason=reason,
        posterior=state["post"],
        chains=state["chains"],
        demos_used=int(records[-1]["demos"]),
        env_steps=env_steps,
        n_states=int(len(state["data"].root_vl)),
        build_time_s=float(state["build"]),
    )


def optimal_reference_evd(
    post: RewardPosterior,
    mu_pi: np.ndarray,
    mu_random: np.ndarray | None,
    b: BIRLConfig,
    seeds: Sequence[int],
    preset: str,
    k: int,
    workers: int = 1,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Trinh et al.'s EVD of a policy with feature expectations ``mu_pi`` under ``k`` posterior
    samples spread over the chains, each against its own optimal policy (the planner driven by
    it, rolled out on ``seeds``): the normalized EVDs (samples with a zero span left out), the
    EVDs, and the environment steps simulated."""
    from drive_il.algos.reward.planner_policy import planner_policy, rollout_mu

    if mu_random is None:  # validate() requires random episodes
        raise DriveILError("the optimal reference needs a random policy's feature expectations")
    ws = spread(post.samples, k)
    evd, span, steps = [], [], 0
    for j, w in enumerate(ws):
        pol = planner_policy(full_weights(w, post.columns, post.scales), b.planner, f"w{j}")
        mu_j, eps = rollout_mu(
            pol, preset, seeds, b.value_gamma, post.columns, post.scales, workers=workers
        )
        steps += sum(len(e.trajectory) for e in eps)
        evd.append(float(w @ (mu_j - mu_pi)))
        span.append(float(w @ (mu_j - mu_random)))
    e, d = np.asarray(evd), np.asarray(span)
    ok = np.abs(d) > 1e-12
    return e[ok] / d[ok], e, steps


def _with_progress(
    assess: Callable[[int], dict[str, Any]], progress: bool, last: int
) -> Callable[[int], dict[str, Any]]:
    """``assess`` printing one line per check when ``progress``."""
    if not progress:
        return assess

    def wrapped(n: int) -> dict[str, Any]:
        from tqdm import tqdm

        rec = assess(n)
        tqdm.write(
            f"{ALGO}: {n}/{last} demonstrations, VaR nEVD {rec['nevd_var']:.3f}, mean nEVD "
            f"{rec['nevd_mean']:.3f}, R-hat {rec['rhat_max']:.3f}, {rec['wall_time_s']:.0f} s"
        )
        return rec

    return wrapped


# -- the contract --------------------------------------------------------------------------------
def train(
    cfg: SufficiencyConfig,
    demos: Demos,
    *,
    seed: int,
    progress: bool = False,
    workers: int = 1,
    grids: Sequence[GridDemos] | None = None,
) -> Result:
    """:func:`run_sufficiency`; the policy and model are the stopped check's (as ``birl``'s),
    the demonstrations counted are those used, the records the per-check VaR curve."""
    t0 = time.perf_counter()
    out = run_sufficiency(cfg, demos, seed=seed, progress=progress, workers=workers, grids=grids)
    used = demos.first(out.demos_used)
    last = out.records[-1]
    stats = {
        "demos_used": out.demos_used,
        "stop_reason": out.stop_reason,
        "checks": len(out.records),
        "nevd_var": last["nevd_var"],
        "nevd_mean": last["nevd_mean"],
        "threshold": cfg.threshold,
        "n_states": out.n_states,
        "build_time_s": out.build_time_s,
    }
    res = posterior_result(
        ALGO, cfg.birl, out.posterior, out.chains, used, t0=t0, env_steps=out.env_steps,
        stats=stats,
    )  # fmt: skip
    return dataclasses.replace(res, config=cfg, records=out.records)


def load_policy(model: dict[str, Any], name: str) -> TTCPlanner:
    """The planner with the stopped posterior's MAP or mean reward."""
    return posterior_policy(model, name)


def bench_curves(res: Result) -> list[dict[str, Any]]:
    """The VaR of the normalized EVD against the demonstrations added."""
    return records_curve(
        res,
        "birl_sufficiency",
        "demos",
        "nevd_var",
        xlabel="demonstrations",
        ylabel=f"{res.config.alpha:g}-VaR of normalized EVD",
        label=res.algo,
    )


def bench_tables(res: Result) -> dict[str, list[dict[str, Any]]]:
    """The stopped posterior's weights and the per-check records."""
    post = posterior_from_state(res.model["posterior"])
    return {f"{ALGO}_posterior": posterior_table(post), f"{ALGO}_checks": res.records}


def describe(res: Result) -> list[str]:
    """What ``drive-il train birl-sufficient`` prints: one line per check, the stop, and the
    stopped posterior (chains and weights)."""
    s = res.stats
    lines = [
        f"{'demos':>5} {'VaR nEVD':>9} {'mean nEVD':>9} {'R-hat':>6} {'ESS':>6} {'time (s)':>8}"
    ]
    for r in res.records:
        lines.append(
            f"{r['demos']:>5} {r['nevd_var']:>9.3f} {r['nevd_mean']:>9.3f} "
            f"{r['rhat_max']:>6.3f} {r['ess_min']:>6.0f} {r['wall_time_s']:>8.1f}"
        )
    why = {
        "threshold": f"VaR below {s['threshold']:g}",
        "max_demos": "max_demos reached",
        "demonstrations": "no more demonstrations",
    }[s["stop_reason"]]
    lines.append(f"{ALGO}: stopped after {s['demos_used']} demonstrations ({why})")
    return lines + describe_posterior(res)
