"""MWAL: game-theoretic apprenticeship learning with multiplicative weights (Syed & Schapire,
"A game-theoretic approach to apprenticeship learning", NIPS 2007).

The reward is ``R_w(s, a) = sum_k w_k g_k(s, a)`` over sign-oriented features ``g_k`` scaled to
[0, 1] per episode, with ``w`` on the simplex: each feature's sign is known (``speed`` good,
``collision`` bad, ...), its weight is not. With ``mu_k`` the feature expectations
(``E[sum_t gamma^t phi_k]``) and ``M_k`` their largest possible value (``sum_{t<H} gamma^t`` for a
per-step feature, 1 for ``collision``, which fires once),

    G_k(pi) = mu_k(pi) / M_k  for a good feature,   1 - mu_k(pi) / M_k  for a bad one,

and MWAL plays the zero-sum game ``max_psi min_w w . (G(psi) - G(E))``:

* ``W = 1``; ``beta = 1 / (1 + sqrt(2 ln k / T))``; for ``t = 1 .. T``:
  ``w_t = W / sum W``; ``psi_t`` = the planner's best response to ``R_{w_t}`` (the planner with
  the weights ``sign_k w_k / M_k`` on the features; :mod:`~drive_il.algos.reward.planner_policy`);
  ``W_k <- W_k beta^{(G_k(psi_t) - G_k(E) + 1) / 2}`` (the features the policy already does
  well on lose weight);
* the result is the uniform mixture of ``psi_1 .. psi_T`` (acted as the per-step mixture, as the
  apprenticeship learner's).

Guarantee (Syed & Schapire, theorem 2): ``min_k (G_k(mix) - G_k(E)) >= v* - eps_T``, ``v* >= 0``
the game's value: the mixture is at least as good as the demonstrator under *every* reward with
those signs, and better where the demonstrator is poor on some feature. The environment's reward
is such a reward (``(on_road + 0.4 speed + 0.1 right_lane - collision) / 1.5`` per step), so with
``gamma = 1`` the mixture's true return is at least the demonstrations' average whenever the
measured margin ``min_k (G_k(mix) - G_k(E))`` is >= 0 (``stats['game_margin']``).

Light to import: the planner loads when training or a policy runs.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from drive_il.algos.base import Demos, Result, at_least, check_finite_fields, records_curve, require
from drive_il.errors import DriveILError, one_of
from drive_il.planners.config import PlannerConfig, planner_field
from drive_il.seeds import EVAL_SEED_BASE, ROLLOUT_SEED_BASE
from drive_il.spaces import FEATURE_INDEX, N_FEATURES

if TYPE_CHECKING:
    from drive_il.types import Policy

NAME = "mwal"
POLICIES = ("mixture", "best")
DEFAULT_SIGNS: tuple[tuple[str, float], ...] = (
    ("on_road", 1.0),
    ("speed", 1.0),
    ("right_lane", 1.0),
    ("collision", -1.0),
    ("ttc_risk", -1.0),
)
"""Good (+1) and bad (-1) features: staying on the road (alive), speed, the right lane; crashes
and time-to-collision risk."""
ONCE_FEATURES = ("collision",)
"""Features that fire at most once an episode (their largest expectation is 1)."""


@dataclasses.dataclass(frozen=True)
class MWALConfig:
    """MWAL hyperparameters."""

    signs: tuple[tuple[str, float], ...] = DEFAULT_SIGNS
    """(feature, sign) pairs: +1 good, -1 bad; must include collision with sign -1."""
    iterations: int = 8
    """T: policies psi_1 .. psi_T (one feature-expectation estimate each)."""
    episodes: int = dataclasses.field(default=12, metadata={"flags": ("--mu-episodes",)})
    """Rollouts per feature-expectation estimate."""
    gamma: float = 1.0
    """Discount of the feature expectations (1: the undiscounted return of the fast preset's
    finite episodes, so the guarantee speaks of the true return)."""
    horizon: int = 0
    """H in decisions: the policies' rollouts stop after H steps, as the demonstrations do, and
    M_k = sum_{t<H} gamma^t; 0: the longest demonstration's length."""
    planner: PlannerConfig = planner_field()
    """The best-response planner (the experts' settings)."""
    seed_base: int = ROLLOUT_SEED_BASE
    """First reset seed of the rollouts (training seed s adds 10000 (s mod 40)); rollout band."""
    policy: Literal["mixture", "best"] = "mixture"
    """What the model acts as: the uniform per-step ``mixture`` of psi_1 .. psi_T, or the
    ``best`` single psi_t (largest min_k (G_k(psi_t) - G_k(E)))."""

    @classmethod
    def fast(cls) -> MWALConfig:
        """Tiny setting for tests."""
        return cls(
            iterations=2,
            episodes=1,
            planner=PlannerConfig.tiny(),
        )

    def validate(self) -> None:
        check_finite_fields(self)
        require(
            all(
                isinstance(p, tuple)
                and len(p) == 2
                and isinstance(p[0], str)
                and isinstance(p[1], (int, float))
                for p in self.signs
            ),
            f"signs must be (feature, +1 or -1) pairs, got {self.signs!r}",
        )
        names = [n for n, _ in self.signs]
        unknown = sorted(set(names) - set(FEATURE_INDEX))
        require(not unknown, f"unknown sign features {unknown}")
        require(len(set(names)) == len(names), f"signs name a feature twice: {names}")
        require(
            dict(self.signs).get("collision") == -1.0,
            "signs must include collision with sign -1: the planner avoids crashes only "
            "through its reward",
        )
        require(len(names) >= 2, "signs must name at least two features")
        require(all(s in (1.0, -1.0) for _, s in self.signs), "every sign must be +1 or -1")
        at_least(self, 1, "iterations", "episodes")
        require(0.0 < self.gamma <= 1.0, f"gamma must lie in (0, 1], got {self.gamma}")
        at_least(self, 0, "horizon")
        require(
            ROLLOUT_SEED_BASE <= self.seed_base < EVAL_SEED_BASE - 400_000,
            f"seed_base must lie in [{ROLLOUT_SEED_BASE}, {EVAL_SEED_BASE - 400_000}) "
            "(the rollout band)",
        )
        one_of(self.policy, POLICIES, "policy")
        self.planner.validate()

    def columns(self, horizon: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Feature columns, signs and largest expectations M_k over ``horizon`` steps."""
        cols = np.array([FEATURE_INDEX[n] for n, _ in self.signs])
        signs = np.array([s for _, s in self.signs])
        per_step = sum(self.gamma**t for t in range(horizon))
        top = np.array([1.0 if n in ONCE_FEATURES else per_step for n, _ in self.signs])
        return cols, signs, top


def game_features(mu: np.ndarray, signs: np.ndarray, top: np.ndarray) -> np.ndarray:
    """``G_k``: ``mu_k / M_k`` for a good feature, ``1 - mu_k / M_k`` for a bad one."""
    x = np.asarray(mu, dtype=float) / top
    return np.where(signs > 0, x, 1.0 - x)


def planner_weights(w: np.ndarray, cols: np.ndarray, signs: np.ndarray, top: np.ndarray) -> Any:
    """The planner's weight vector over every feature for simplex weights ``w``:
    ``sign_k w_k / M_k`` on feature k (constants dropped: they do not change the policy)."""
    out = np.zeros(N_FEATURES)
    out[cols] = signs * np.asarray(w, dtype=float) / top
    return out


def mw_beta(k: int, iterations: int) -> float:
    """``beta = 1 / (1 + sqrt(2 ln k / T))``."""
    return 1.0 / (1.0 + math.sqrt(2.0 * math.log(k) / iterations))


def mw_update(weights: np.ndarray, g_pi: np.ndarray, g_e: np.ndarray, beta: float) -> Any:
    """``W_k beta^{(G_k(pi) - G_k(E) + 1) / 2}``."""
    return np.asarray(weights) * beta ** ((np.asarray(g_pi) - np.asarray(g_e) + 1.0) / 2.0)


def train(
    cfg: MWALConfig, demos: Demos, *, seed: int, progress: bool = False, workers: int = 1
) -> Result:
    """MWAL against the demonstrations (see the module doc)."""
    from drive_il.algos.reward.apprenticeship import Apprentice
    from drive_il.algos.reward.planner_policy import (
        feature_expectations,
        planner_policy,
        rollout_seeds,
    )
    from drive_il.data.rollout import collect

    cfg.validate()
    t0 = time.perf_counter()
    demos.require(1, NAME)
    horizon = cfg.horizon or max(len(t) for t in demos.trajectories)
    cols, signs, top = cfg.columns(horizon)
    mu_e = feature_expectations([t.features for t in demos.trajectories], cfg.gamma, cols)
    g_e = game_features(mu_e, signs, top)
    seeds = rollout_seeds([], cfg.episodes, seed=seed, paired=False, seed_base=cfg.seed_base)
    k = len(cols)
    beta = mw_beta(k, cfg.iterations)
    big_w = np.ones(k)
    records: list[dict[str, Any]] = []
    env_steps = 0
    planner_ws, gs = [], []
    for t in range(cfg.iterations):
        w = big_w / big_w.sum()
        pw = planner_weights(w, cols, signs, top)
        eps = collect(
            planner_policy(pw, cfg.planner, f"mwal-{t}"),
            demos.preset,
            seeds,
            workers=workers,
            max_steps=horizon,
            progress=progress,
            desc=f"mwal iteration {t}",
        )
        mu = feature_expectations([e.trajectory.features for e in eps], cfg.gamma, cols)
        env_steps += sum(len(e.trajectory) for e in eps)
        g = game_features(mu, signs, top)
        big_w = mw_update(big_w, g, g_e, beta)
        planner_ws.append(pw)
        gs.append(g)
        records.append(
            {
                "iteration": t,
                "w": [float(x) for x in w],
                "game_features": [float(x) for x in g],
                "margin": float((g - g_e).min()),
                "mean_return": float(np.mean([e.trajectory.ret for e in eps])),
                "crash_rate": float(np.mean([e.trajectory.crashed for e in eps])),
            }
        )
    g_mix = np.mean(gs, axis=0)  # the per-episode mixture's G (linear in mu)
    best = int(np.argmax([r["margin"] for r in records]))
    lam = np.full(len(planner_ws), 1.0 / len(planner_ws))
    app = Apprentice(np.array(planner_ws), lam, best, cfg.planner)
    policy = app.policy(cfg.policy, NAME)
    names = [n for n, _ in cfg.signs]
    demo_ret = float(np.mean([t.ret for t in demos.trajectories]))
    stats = {
        "iterations": len(records),
        "horizon": horizon,
        "game_margin": float((g_mix - g_e).min()),
        "game_margin_feature": names[int(np.argmin(g_mix - g_e))],
        "best_iteration": best,
        "best_margin": records[best]["margin"],
        "demo_mean_return": demo_ret,
        "mixture_mean_return": float(np.mean([r["mean_return"] for r in records])),
        "final_w": dict(zip(names, records[-1]["w"])),
        "demo_game_features": dict(zip(names, [float(x) for x in g_e])),
        "mixture_game_features": dict(zip(names, [float(x) for x in g_mix])),
    }
    if not np.isfinite(g_mix).all():
        raise DriveILError("MWAL: non-finite feature expectations")
    return Result(
        algo=NAME,
        policy=policy,
        config=cfg,
        model={**app.model(), "policy": cfg.policy},
        train_time_s=time.perf_counter() - t0,
        demos=len(demos),
        demo_steps=demos.steps,
        expert_labels=demos.steps,
        env_steps=env_steps,
        stats=stats,
        records=records,
    )


def load_policy(model: dict[str, Any], name: str) -> Policy:
    """The saved mixture or the best single planner (the apprenticeship learner's model)."""
    from drive_il.algos.reward import apprenticeship

    return apprenticeship.load_policy(model, name)


def bench_curves(res: Result) -> list[dict[str, Any]]:
    """The game margin ``min_k (G_k(psi_t) - G_k(E))`` per iteration."""
    return records_curve(
        res,
        "mwal_margin",
        "iteration",
        "margin",
        xlabel="iteration",
        ylabel="min_k G_k(psi_t) - G_k(E)",
    )


def bench_tables(res: Result) -> dict[str, list[dict[str, Any]]]:
    """The demonstrations' and the mixture's game features G_k, and the last weights."""
    st = res.stats
    return {
        "mwal_game": [
            {
                "feature": k,
                "demonstrations": st["demo_game_features"][k],
                "mixture": st["mixture_game_features"][k],
                "final_w": st["final_w"][k],
            }
            for k in st["final_w"]
        ]
    }
