"""T-REX: trajectory-ranked reward extrapolation (Brown, Goo, Nagarajan & Niekum, ICML 2019).

Given demonstrations ranked ``tau_1 < tau_2 < ...`` (by their true return, or by a ranking given
as chains ``"0<3<5"``), T-REX fits a reward ``r_theta(phi)`` over the per-step features with the
Bradley-Terry loss over random snippet pairs (eq. 1 of the paper)::

    L(theta) = - sum_{(i, j): tau_i < tau_j} log sigmoid(R(s_j) - R(s_i)),
    R(s) = sum_{t in s} r_theta(phi_t)

the better snippet ``s_j`` starting no earlier in its episode than ``s_i`` (the progress prior;
:mod:`~drive_il.algos.reward.ranking`). An ensemble of ``ensemble`` models, each with its own
initialization and its own pairs, gives the reward ``mean_m r_m`` (one
:class:`~drive_il.algos.reward.model.LearnedReward`:
:func:`~drive_il.algos.reward.model.mean_reward`).
``flip_share`` swaps that share of the ranked trajectory pairs before sampling (the paper's
ranking-noise experiment); held-out snippet pairs, drawn from the true ranking, measure the
accuracy.

**Labels.** ``labels="ranking"`` (T-REX) labels every snippet pair by its trajectories' order.
``labels="returns"`` asks a synthetic labeler about the snippets themselves, as preference
learning's labeler and imitation's ``SyntheticGatherer`` do: the pair's answer is drawn with
``P(j > i) = sigmoid(R_env(s_j) - R_env(s_i))``, the environment's reward summed over each
snippet. It needs the per-step rewards, which a ranking does not carry: it is the comparison
setting of the ``imitation-preferences`` peer, not T-REX's.

**Level.** Equal-length snippets identify the reward up to a constant, but the planner values a
finished episode (a crash) at 0, so the constant decides whether living pays. With
``level="demo-min"`` the reward is shifted so that its smallest value over the demonstrated
steps is 0: every step a demonstrator took is worth at least as much as the end of the episode,
as the environment's own reward in [0, 1] is; ``"none"`` keeps the fitted constant.

**Policy.** The expert's planner (TTC-grid value iteration plus lookahead) scoring with the learned
reward, as apprenticeship learning and MaxEnt IRL use it.

Light to import: torch and the simulator load when training or a policy runs.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from drive_il.algos.base import Demos, Result, at_least, check_finite_fields, require
from drive_il.algos.reward.model import feature_columns
from drive_il.errors import DriveILError, one_of
from drive_il.planners.config import PlannerConfig, planner_field
from drive_il.spaces import REWARD_FEATURES

if TYPE_CHECKING:
    from drive_il.algos.reward.model import LearnedReward
    from drive_il.planners.ttc_vi import TTCPlanner

NAME = "trex"
LEVELS = ("demo-min", "none")
LABELS = ("ranking", "returns")


@dataclasses.dataclass(frozen=True)
class TREXConfig:
    """T-REX hyperparameters."""

    hidden_sizes: tuple[int, ...] = ()
    """Widths of each reward model's hidden layers (ReLU); none (the default, chosen on
    validation seeds: ``reports/ranking``): a linear reward ``w . z + b`` over the standardized
    features."""
    ensemble: int = 3
    """Reward models, each with its own initialization and snippet pairs; the reward is their
    mean."""
    pairs: int = 2000
    """Training snippet pairs per ensemble member."""
    heldout_pairs: int = 500
    """Snippet pairs from the true ranking (never flipped) on which the accuracy is measured."""
    snippet_length: int = 15
    """Steps per snippet (shorter where a trajectory is shorter); must not exceed every
    trajectory."""
    progress_prior: bool = True
    """The better snippet starts no earlier in its episode than the worse one."""
    flip_share: float = 0.0
    """Share of the ranked trajectory pairs swapped before training (ranking noise), in
    [0, 0.5]."""
    ranking: str = ""
    """The ranking as chains of demonstration indices, ``"0<3<5,2<3"`` (worse first); empty:
    rank by the true return (ties give no pair)."""
    lr: float = 3e-3
    """Adam learning rate."""
    weight_decay: float = 1e-4
    """Adam weight decay."""
    epochs: int = 20
    """Passes over each member's pairs."""
    batch_size: int = 64
    """Snippet pairs per gradient step."""
    reward_l2: float = 1e-3
    """Penalty on the mean squared per-step reward (keeps the scale finite when the pairs are
    separable)."""
    level: Literal["demo-min", "none"] = "demo-min"
    """The reward's constant (see the module doc): ``demo-min`` puts the smallest value over
    the demonstrated steps at 0."""
    labels: Literal["ranking", "returns"] = "ranking"
    """What decides a snippet pair (see the module doc): the trajectories' ranking (T-REX), or
    a synthetic labeler on the snippets' true returns (the preference peers' setting)."""
    features: tuple[str, ...] = REWARD_FEATURES
    """The per-step features the reward sees (names from REWARD_FEATURES, ``collision``
    among them); the others get no weight. Default: all."""
    planner: PlannerConfig = planner_field()
    """The planner the learned reward drives (the experts' settings)."""

    @classmethod
    def fast(cls) -> TREXConfig:
        """Tiny setting for tests."""
        return cls(
            hidden_sizes=(8,),
            pairs=64,
            heldout_pairs=32,
            snippet_length=3,
            epochs=2,
            planner=PlannerConfig.tiny(),
        )

    def validate(self) -> None:
        check_finite_fields(self)
        require(
            all(int(h) >= 1 for h in self.hidden_sizes),
            f"hidden_sizes must be positive widths, got {self.hidden_sizes}",
        )
        at_least(self, 1, "ensemble", "pairs", "heldout_pairs", "snippet_length")
        require(
            0.0 <= self.flip_share <= 0.5,
            f"flip_share must lie in [0, 0.5], got {self.flip_share}",
        )
        require(self.lr > 0, f"lr must be > 0, got {self.lr}")
        at_least(self, 0, "weight_decay", "reward_l2")
        at_least(self, 1, "epochs", "batch_size")
        one_of(self.level, LEVELS, "level")
        one_of(self.labels, LABELS, "labels")
        feature_columns(self.features)
        if self.ranking:
            from drive_il.algos.reward.ranking import parse_ranking

            parse_ranking(self.ranking)  # syntax, ties and cycles; the indices at train time
        self.planner.validate()


# -- the fit, shared with D-REX ------------------------------------------------------------------
@dataclasses.dataclass
class RankingFit:
    """An ensemble fitted to a ranking: the members, the (levelled) mean reward and figures."""

    members: list[LearnedReward]
    reward: LearnedReward
    offset: float
    train_accuracy: list[float]
    heldout_accuracy: float
    member_heldout_accuracy: list[float]
    predicted_returns: list[float]
    """Each trajectory's return under ``reward``."""
    fit_time_s: float


def fit_settings(cfg: TREXConfig) -> Any:
    """The Bradley-Terry fit's settings (:class:`~drive_il.algos.reward.bradley_terry.FitSettings`)
    of ``cfg``: T-REX's and every learner that fits its ensemble the same way."""
    from drive_il.algos.reward import bradley_terry as bt

    return bt.FitSettings(
        tuple(int(h) for h in cfg.hidden_sizes),
        cfg.lr,
        cfg.weight_decay,
        cfg.epochs,
        cfg.batch_size,
        cfg.reward_l2,
    )


def snippet_labels(
    snips: Any, rewards: Sequence[np.ndarray], rng: np.random.Generator
) -> np.ndarray:
    """``(P,)`` answers of the synthetic labeler (1: ``better`` preferred) to snippet pairs,
    from the environment's reward summed over each snippet's steps (``labels="returns"``)."""
    from drive_il.algos.reward.ranking import synthetic_answers

    n = snips.mask.sum(1)
    ret = np.array(
        [
            [float(np.sum(rewards[t][s : s + m])) for t, s in zip(tr, st, strict=True)]
            for tr, st, m in zip(snips.traj, snips.starts, n, strict=True)
        ]
    ).reshape(len(n), 2)
    return synthetic_answers(ret[:, 1], ret[:, 0], rng)


def fit_ranking(
    cfg: TREXConfig,
    features: Sequence[np.ndarray],
    true_pairs: np.ndarray,
    *,
    seed: int,
    rewards: Sequence[np.ndarray] | None = None,
) -> RankingFit:
    """Fit the T-REX ensemble to the ranked pairs ``true_pairs`` ((P, 2): (worse, better)
    trajectory indices) of trajectories with per-step ``features`` (see the module doc);
    ``rewards``, the per-step environment rewards, where ``cfg.labels == "returns"``."""
    from drive_il.algos.reward import bradley_terry as bt
    from drive_il.algos.reward.model import demo_min_offset, mean_reward, without_columns
    from drive_il.algos.reward.ranking import check_snippet_length, flip_pairs, sample_snippets

    t0 = time.perf_counter()
    lens = [len(f) for f in features]
    check_snippet_length(cfg.snippet_length, lens)
    columns = feature_columns(cfg.features)
    subset = len(columns) < len(REWARD_FEATURES)
    if subset:
        features = without_columns(features, columns)
    rng = np.random.default_rng([seed, 0])
    pairs = flip_pairs(true_pairs, cfg.flip_share, rng)
    mean, std = bt.standardization(features)
    settings = fit_settings(cfg)
    members, accs = [], []
    for m in range(cfg.ensemble):
        snips = sample_snippets(
            features,
            pairs,
            cfg.pairs,
            cfg.snippet_length,
            np.random.default_rng([seed, 1, m]),
            progress_prior=cfg.progress_prior,
        )
        answers = None
        if cfg.labels == "returns":
            if rewards is None:
                raise DriveILError("labels='returns' needs the trajectories' per-step rewards")
            answers = snippet_labels(snips, rewards, np.random.default_rng([seed, 3, m]))
        member, acc = bt.fit_member(
            snips, mean, std, settings, seed=seed * 1000 + m, labels=answers
        )
        members.append(member.restricted(columns) if subset else member)
        accs.append(acc)
    held = sample_snippets(
        features,
        true_pairs,
        cfg.heldout_pairs,
        cfg.snippet_length,
        np.random.default_rng([seed, 2]),
        progress_prior=cfg.progress_prior,
    )
    raw = mean_reward(members)
    offset = 0.0
    if cfg.level == "demo-min":
        offset = demo_min_offset(raw, features)
    reward = mean_reward(members, offset)
    return RankingFit(
        members=members,
        reward=reward,
        offset=offset,
        train_accuracy=accs,
        heldout_accuracy=bt.pair_accuracy(reward, held),
        member_heldout_accuracy=[bt.pair_accuracy(r, held) for r in members],
        predicted_returns=[float(reward(np.asarray(f)).sum()) for f in features],
        fit_time_s=time.perf_counter() - t0,
    )


def check_demos(cfg: TREXConfig, demos: Demos) -> None:
    """Before training: two demonstrations or more, a ranking they satisfy (indices in range,
    not all of equal return) and a snippet length some of them can hold."""
    from drive_il.algos.reward.ranking import check_snippet_length

    demos.require(2, NAME)
    ranked_pairs(cfg, [float(tr.ret) for tr in demos.trajectories])
    check_snippet_length(cfg.snippet_length, [len(tr.features) for tr in demos.trajectories])


def ranked_pairs(cfg: TREXConfig, returns: Sequence[float]) -> np.ndarray:
    """The ranking to train on: ``cfg.ranking`` if given, else by true return."""
    from drive_il.algos.reward.ranking import pairs_from_returns, parse_ranking

    pairs = parse_ranking(cfg.ranking, len(returns)) if cfg.ranking else pairs_from_returns(returns)
    if len(pairs) == 0:
        raise DriveILError("the demonstrations all have the same return: nothing to rank")
    return pairs


def fit_stats(fit: RankingFit, returns: Sequence[float], pairs: np.ndarray) -> dict[str, Any]:
    """The figures a ranking learner reports: accuracies, the reward's rank correlation with the
    true return over the ranked trajectories, and the best demonstration."""
    from drive_il.ope.ranking import spearman

    pred = np.asarray(fit.predicted_returns)
    true = np.asarray(returns, dtype=float)
    best = int(np.argmax(true))
    return {
        "ensemble": len(fit.members),
        "ranked_pairs": int(len(pairs)),
        "train_accuracy": float(np.mean(fit.train_accuracy)),
        "member_train_accuracy": list(fit.train_accuracy),
        "heldout_accuracy": fit.heldout_accuracy,
        "member_heldout_accuracy": fit.member_heldout_accuracy,
        "trajectory_pair_accuracy": float(np.mean(pred[pairs[:, 1]] > pred[pairs[:, 0]])),
        "spearman_demos": float(spearman(pred, true)) if len(true) > 1 else float("nan"),
        "best_demo_return": float(true[best]),
        "best_demo_predicted": float(pred[best]),
        "reward_offset": fit.offset,
        "fit_time_s": fit.fit_time_s,
    }


def demo_records(fit: RankingFit, returns: Sequence[float]) -> list[dict[str, Any]]:
    """One record per ranked trajectory: its true and its predicted return."""
    return [
        {"trajectory": i, "true_return": float(r), "predicted_return": float(p)}
        for i, (r, p) in enumerate(zip(returns, fit.predicted_returns))
    ]


def fit_model(fit: RankingFit, planner: PlannerConfig, returns: Sequence[float]) -> dict[str, Any]:
    """Plain data: the ensemble reward, its members, the planner, and the trajectories' true and
    predicted returns (the extrapolation plot)."""
    from drive_il.algos.reward.model import reward_state
    from drive_il.checkpoints import plain

    return {
        "reward": reward_state(fit.reward),
        "members": [reward_state(m) for m in fit.members],
        "offset": fit.offset,
        "planner": plain(dataclasses.asdict(planner)),
        "demo_returns": [float(x) for x in returns],
        "demo_predicted": list(fit.predicted_returns),
    }


def train(
    cfg: TREXConfig, demos: Demos, *, seed: int, progress: bool = False, workers: int = 1
) -> Result:
    """T-REX on ``demos`` ranked by their true return (or ``cfg.ranking``)."""
    from drive_il.algos.reward.planner_policy import planner_policy
    from drive_il.checkpoints import plain

    cfg.validate()
    t0 = time.perf_counter()
    check_demos(cfg, demos)
    trajs = demos.trajectories
    returns = [float(tr.ret) for tr in trajs]
    pairs = ranked_pairs(cfg, returns)
    fit = fit_ranking(
        cfg, [tr.features for tr in trajs], pairs, seed=seed, rewards=[tr.rews for tr in trajs]
    )
    stats = {**fit_stats(fit, returns, pairs), "flip_share": cfg.flip_share}
    records = demo_records(fit, returns)
    if progress:
        import sys

        print(
            f"[trex] {len(pairs)} ranked pairs, held-out accuracy {fit.heldout_accuracy:.3f}, "
            f"Spearman on the demonstrations {stats['spearman_demos']:.3f}",
            file=sys.stderr,
        )
    return Result(
        algo=NAME,
        policy=planner_policy(fit.reward, cfg.planner, NAME),
        config=cfg,
        model=fit_model(fit, cfg.planner, returns),
        train_time_s=time.perf_counter() - t0,
        demos=len(trajs),
        demo_steps=demos.steps,
        expert_labels=demos.steps,
        stats=plain(stats),
        records=records,
    )


def load_policy(model: dict[str, Any], name: str) -> TTCPlanner:
    """The planner with the saved ensemble reward."""
    from drive_il.algos.base import config_from_dict
    from drive_il.algos.reward.model import reward_from_state
    from drive_il.algos.reward.planner_policy import planner_policy

    planner = config_from_dict(PlannerConfig, model["planner"])
    return planner_policy(reward_from_state(model["reward"]), planner, name)


def bench_curves(res: Result) -> list[dict[str, Any]]:
    """The extrapolation picture's data: each ranked trajectory's predicted against its true
    return."""
    recs = sorted(res.records, key=lambda r: r["true_return"])
    return [
        {
            "plot": f"{res.algo}_extrapolation",
            "label": "ranked trajectories",
            "x": [r["true_return"] for r in recs],
            "y": [r["predicted_return"] for r in recs],
            "xlabel": "true return",
            "ylabel": "predicted return (learned reward)",
        }
    ]


def bench_tables(res: Result) -> dict[str, list[dict[str, Any]]]:
    """Each ensemble member's accuracies."""
    rows = zip(res.stats["member_train_accuracy"], res.stats["member_heldout_accuracy"])
    return {
        f"{res.algo}_members": [
            {"member": m, "train_accuracy": a, "heldout_accuracy": h}
            for m, (a, h) in enumerate(rows)
        ]
    }
