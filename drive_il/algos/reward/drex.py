"""D-REX: disturbance-based reward extrapolation (Brown, Goo & Niekum, CoRL 2019).

No ranking is needed: behavioural cloning on the unranked demonstrations gives ``pi_BC``
(:mod:`drive_il.algos.cloning.bc`); its epsilon-greedy versions

    pi_eps(a | s) = (1 - eps) pi_BC(a | s) + eps / |A|

roll out ``rollouts`` episodes at every noise level ``eps`` of ``noise_levels`` (the same reset
seeds at every level, in the rollout band: common random numbers), and the rollouts are ranked
by noise, less noise better (the paper's assumption: ``pi_BC`` is better than random, and noise
degrades it). With ``demos_on_top`` the demonstrations themselves rank above every rollout.
T-REX (:func:`~drive_il.algos.reward.trex.fit_ranking`) then fits the reward to that ranking, and
the learned reward drives the planner.

Light to import: torch and the simulator load when training or a policy runs.
"""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from drive_il.algos.base import Demos, Result, at_least, check_finite_fields, require
from drive_il.algos.cloning.bc import BCConfig
from drive_il.algos.reward.trex import TREXConfig
from drive_il.seeds import EVAL_SEED_BASE, ROLLOUT_SEED_BASE
from drive_il.spaces import N_ACTIONS
from drive_il.types import Policy, ProbsPolicy

if TYPE_CHECKING:
    from drive_il.planners.ttc_vi import TTCPlanner

NAME = "drex"


class NoisyPolicy(ProbsPolicy):
    """``(1 - eps) pi(a | s) + eps / |A|`` around any policy."""

    def __init__(self, base: Policy, epsilon: float, name: str) -> None:
        self.base = base
        self.epsilon = float(epsilon)
        self.name = name
        if hasattr(base, "obs_type"):
            self.obs_type = base.obs_type

    def action_probs(self, obs: np.ndarray, env: Any) -> np.ndarray:
        p = np.asarray(self.base.action_probs(obs, env), dtype=np.float64)
        return (1.0 - self.epsilon) * p + self.epsilon / N_ACTIONS


@dataclasses.dataclass(frozen=True)
class DREXConfig:
    """D-REX hyperparameters."""

    noise_levels: tuple[float, ...] = (1.0, 0.75, 0.5, 0.25, 0.02)
    """Epsilon of the cloned policy's noisy rollouts (each in [0, 1], all distinct)."""
    rollouts: int = 5
    """Rollouts per noise level (the same reset seeds at every level)."""
    demos_on_top: bool = True
    """The demonstrations rank above every noisy rollout."""
    seed_base: int = ROLLOUT_SEED_BASE
    """First reset seed of the rollouts (training seed s adds 10000 (s mod 40)); rollout band."""
    bc: BCConfig = dataclasses.field(
        default_factory=lambda: BCConfig(greedy=True), metadata={"flag_prefix": "bc-"}
    )
    """Behavioural cloning on the unranked demonstrations (greedy: noise is added explicitly)."""
    trex: TREXConfig = dataclasses.field(
        default_factory=TREXConfig, metadata={"flag_prefix": "trex-"}
    )
    """T-REX on the noise ranking (its own ranking and flip options must stay unset)."""

    @classmethod
    def fast(cls) -> DREXConfig:
        """Tiny setting for tests."""
        return cls(
            noise_levels=(1.0, 0.0),
            rollouts=1,
            bc=dataclasses.replace(BCConfig.fast(), greedy=True),
            trex=TREXConfig.fast(),
        )

    def validate(self) -> None:
        check_finite_fields(self)
        levels = list(self.noise_levels)
        require(len(levels) >= 1, "noise_levels must name at least one level")
        require(
            all(0.0 <= e <= 1.0 for e in levels),
            f"noise levels must lie in [0, 1], got {levels}",
        )
        require(len(set(levels)) == len(levels), f"noise levels repeat: {levels}")
        require(
            len(levels) >= 2 or self.demos_on_top,
            "one noise level ranks nothing: give two or keep demos_on_top",
        )
        at_least(self, 1, "rollouts")
        require(
            ROLLOUT_SEED_BASE <= self.seed_base < EVAL_SEED_BASE - 400_000,
            f"seed_base must lie in [{ROLLOUT_SEED_BASE}, {EVAL_SEED_BASE - 400_000}) "
            "(the rollout band)",
        )
        require(not self.trex.ranking, "D-REX ranks by noise: leave trex.ranking empty")
        require(
            self.trex.labels == "ranking",
            "D-REX ranks by noise, without rewards: trex.labels must be 'ranking'",
        )
        self.bc.validate()
        self.trex.validate()


def train(
    cfg: DREXConfig, demos: Demos, *, seed: int, progress: bool = False, workers: int = 1
) -> Result:
    """BC, noisy rollouts, the noise ranking, T-REX (see the module doc)."""
    from drive_il.algos.cloning import bc
    from drive_il.algos.reward.planner_policy import planner_policy, rollout_seeds
    from drive_il.algos.reward.ranking import pairs_from_levels
    from drive_il.algos.reward.trex import fit_model, fit_ranking, fit_stats
    from drive_il.checkpoints import plain
    from drive_il.data.rollout import collect

    cfg.validate()
    t0 = time.perf_counter()
    demos.require(1, NAME)
    cloned = bc.train(cfg.bc, demos, seed=seed, progress=progress)
    seeds = rollout_seeds([], cfg.rollouts, seed=seed, paired=False, seed_base=cfg.seed_base)
    trajs, levels = [], []
    for eps in cfg.noise_levels:
        noisy = NoisyPolicy(cloned.policy, eps, f"bc+eps={eps:g}")
        for e in collect(noisy, demos.preset, seeds, obs_type=demos.obs_type, workers=workers):
            trajs.append(e.trajectory)
            levels.append(float(eps))
    n_roll = len(trajs)
    if cfg.demos_on_top:
        trajs += list(demos.trajectories)
        levels += [-1.0] * len(demos)
    pairs = pairs_from_levels(levels)
    returns = [float(t.ret) for t in trajs]
    fit = fit_ranking(cfg.trex, [t.features for t in trajs], pairs, seed=seed)
    stats = fit_stats(fit, returns, pairs)
    by_level = {
        f"{eps:g}": float(np.mean([r for r, lv in zip(returns, levels) if lv == eps]))
        for eps in cfg.noise_levels
    }
    stats.update(
        {
            "rollouts": n_roll,
            "bc_train_accuracy": cloned.stats.get("train_accuracy"),
            "noise_spearman_true_return": float(
                _spearman([-lv for lv in levels], returns) if len(set(levels)) > 1 else np.nan
            ),
        }
    )
    model = fit_model(fit, cfg.trex.planner, returns)
    model["levels"] = levels
    return Result(
        algo=NAME,
        policy=planner_policy(fit.reward, cfg.trex.planner, NAME),
        config=cfg,
        model=model,
        train_time_s=time.perf_counter() - t0,
        demos=len(demos),
        demo_steps=demos.steps,
        expert_labels=demos.steps,
        env_steps=sum(len(t) for t in trajs[:n_roll]),
        stats=plain(stats),
        records=[{"noise": k, "mean_return": v} for k, v in by_level.items()],
    )


def _spearman(a: list[float], b: list[float]) -> float:
    from drive_il.ope.ranking import spearman

    return float(spearman(a, b))


def load_policy(model: dict[str, Any], name: str) -> TTCPlanner:
    """The planner with the saved ensemble reward (as T-REX's)."""
    from drive_il.algos.reward import trex

    return trex.load_policy(model, name)


def bench_curves(res: Result) -> list[dict[str, Any]]:
    """The noise curve: the rollouts' mean true return against their noise level."""
    return [
        {
            "plot": "drex_noise_curve",
            "label": "",
            "x": [float(r["noise"]) for r in res.records],
            "y": [r["mean_return"] for r in res.records],
            "xlabel": "epsilon",
            "ylabel": "mean true return of the noisy rollouts",
        }
    ]


def bench_tables(res: Result) -> dict[str, list[dict[str, Any]]]:
    """The noisy rollouts' mean true return per noise level."""
    return {"drex_noise_levels": list(res.records)}
