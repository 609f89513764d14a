"""Reward learning from preferences over the learner's own behaviour (Christiano, Leike, Brown,
Martic, Legg & Amodei, NeurIPS 2017: "Deep reinforcement learning from human preferences").

No demonstrations: in each of ``rounds`` rounds the current policy (the planner driven by the
current reward, sampling from ``softmax(Q / rollout_temperature)``) drives ``episodes_per_round``
episodes; they are cut into fragments of ``fragment_length`` consecutive steps (windows aligned
to the episode's end, so a crash is always in a fragment); candidate pairs of fragments from
every round so far are scored and the round's share of the ``queries`` budget is asked of a
synthetic labeler, who prefers fragment A over B with the Bradley-Terry probability

    P(A > B) = sigmoid(beta (R(A) - R(B))),   R = the environment's reward summed over the fragment

(``beta`` the labeler's ``rationality``) and then flips a ``label_noise`` share of its answers.
The reward ensemble is refitted on every answer so far with the Bradley-Terry loss
(:mod:`~drive_il.algos.reward.bradley_terry`, the answers as soft targets), and the planner
re-plans with it. ``selection="disagreement"`` asks the pairs on which the ensemble members'
``P(A > B)`` vary most (the paper's active selection); ``"random"`` asks random pairs.

A crash ends an episode in an absorbing state that the environment pays nothing for, and the
planner values the end of an episode at 0. With ``after_crash="absorbing"`` (the default) the
fragments say so: a crashed episode is tiled from its first step, and its last window runs past
the crash, its missing steps worth 0 to the labeler (the environment's reward after the end) and
to the model (masked out of its sum). A fragment that crashes after 3 of 8 steps then loses 5
steps of reward against one that drives on, which is what a crash costs; and since fragments of
a pair may hold different numbers of real steps, the fit also identifies the reward's level
against the end. An episode that ends at the time limit is tiled from its end and never padded
(it would have gone on). With ``after_crash="none"`` every episode is tiled from its end and an
episode shorter than ``fragment_length`` gives no fragment, so that a crash costs a fragment
only its crash step's reward.

With ``after_crash="none"`` the reward is levelled as T-REX's (``trex.level``) over the steps
of every fragment, since equal-length comparisons leave its level free. With absorbing crashes
the comparisons fix the level against the end, and the fitted reward is kept as it is (offset
0): a step may be worth less than the end, and the crash step itself should be.

Light to import: torch and the simulator load when training or a policy runs.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from drive_il.algos.base import Demos, Result, at_least, check_finite_fields, require
from drive_il.algos.reward.trex import TREXConfig
from drive_il.errors import one_of
from drive_il.seeds import EVAL_SEED_BASE, ROLLOUT_SEED_BASE
from drive_il.spaces import N_FEATURES, REWARD_FEATURES

if TYPE_CHECKING:
    from drive_il.algos.reward.model import LearnedReward
    from drive_il.algos.reward.ranking import SnippetPairs
    from drive_il.planners.ttc_vi import TTCPlanner
    from drive_il.types import Trajectory

NAME = "preferences"
SELECTIONS = ("disagreement", "random")
AFTER_CRASH = ("absorbing", "none")


@dataclasses.dataclass(frozen=True)
class PreferencesConfig:
    """Preference-learning hyperparameters."""

    queries: int = 500
    """Synthetic preference queries in all (the budget), split evenly over the rounds."""
    rounds: int = 10
    """Rounds of roll out, query, refit, re-plan (validation seeds: 10 rounds of 50 queries
    drove better than 5 of 100, ``reports/ranking``)."""
    episodes_per_round: int = 6
    """Episodes the current policy drives each round."""
    fragment_length: int = 8
    """Steps per fragment."""
    candidates: int = 500
    """Random fragment pairs scored each round, of which the round's queries are chosen."""
    selection: Literal["disagreement", "random"] = "disagreement"
    """Which candidates to ask: where the ensemble members disagree most, or at random."""
    rationality: float = 1.0
    """The labeler's beta: P(A > B) = sigmoid(beta (R(A) - R(B))); > 0."""
    label_noise: float = 0.0
    """Share of the labeler's answers flipped, in [0, 0.5]."""
    after_crash: Literal["absorbing", "none"] = "absorbing"
    """``absorbing``: a fragment may run past a crash, its missing steps worth 0 (module doc);
    ``none``: fragments hold real steps only and an episode shorter than a fragment gives none."""
    rollout_temperature: float = 0.3
    """The planner's softmax temperature while collecting fragments (> 0: varied behaviour);
    the learned policy itself acts as ``trex.planner`` says (greedy by default)."""
    seed_base: int = ROLLOUT_SEED_BASE + 5_000
    """First reset seed of the rollouts (training seed s adds 10000 (s mod 40)); rollout band."""
    trex: TREXConfig = dataclasses.field(
        default_factory=TREXConfig, metadata={"flag_prefix": "fit-", "fixed": ("features",)}
    )
    """The reward ensemble, its Bradley-Terry fit, level and planner (T-REX's; its snippet,
    ranking and flip options are unused here)."""

    @classmethod
    def fast(cls) -> PreferencesConfig:
        """Tiny setting for tests."""
        return cls(
            queries=8,
            rounds=2,
            episodes_per_round=2,
            fragment_length=2,
            candidates=16,
            trex=TREXConfig.fast(),
        )

    def validate(self) -> None:
        check_finite_fields(self)
        at_least(self, 1, "rounds")
        require(
            self.queries >= self.rounds,
            f"queries must be >= rounds (one a round at least), got {self.queries}",
        )
        at_least(self, 1, "episodes_per_round", "fragment_length", "candidates")
        one_of(self.selection, SELECTIONS, "selection")
        one_of(self.after_crash, AFTER_CRASH, "after_crash")
        require(
            tuple(self.trex.features) == REWARD_FEATURES,
            "the preference learner fits the reward on every feature: trex.features must be "
            "all of REWARD_FEATURES (a subset is T-REX's and D-REX's)",
        )
        require(self.rationality > 0, f"rationality must be > 0, got {self.rationality}")
        require(
            0.0 <= self.label_noise <= 0.5,
            f"label_noise must lie in [0, 0.5], got {self.label_noise}",
        )
        require(
            self.rollout_temperature > 0,
            f"rollout_temperature must be > 0, got {self.rollout_temperature}",
        )
        require(
            ROLLOUT_SEED_BASE <= self.seed_base < EVAL_SEED_BASE - 400_000,
            f"seed_base must lie in [{ROLLOUT_SEED_BASE}, {EVAL_SEED_BASE - 400_000}) "
            "(the rollout band)",
        )
        self.trex.validate()


# -- fragments and the labeler -------------------------------------------------------------------
@dataclasses.dataclass
class Fragments:
    """Fragments of ``L`` steps: features ``(N, L, k)``, ``mask`` ``(N, L)`` true on the steps
    that happened (false past a crash), true returns ``(N,)``, and the round each came from."""

    features: np.ndarray
    returns: np.ndarray
    round: np.ndarray
    mask: np.ndarray

    @property
    def real_steps(self) -> np.ndarray:
        """``(n, k)``: the features of every step that happened."""
        return self.features[self.mask]

    def model_returns(self, reward: LearnedReward) -> np.ndarray:
        """``(N,)``: the reward summed over each fragment's real steps."""
        return (reward(self.features) * self.mask).sum(-1)

    def __len__(self) -> int:
        return len(self.returns)


def _starts(tr: Trajectory, length: int, absorbing: bool) -> range:
    if absorbing and tr.terminated:  # a crash (or leaving the road): nothing follows
        return range(0, len(tr), length)  # the last window runs past the end
    return range(len(tr) - length, -1, -length)


def cut_fragments(
    trajs: Sequence[Trajectory], length: int, round_: int, *, absorbing: bool = False
) -> Fragments:
    """Non-overlapping windows of ``length`` steps: aligned to each episode's end, or, for a
    crashed episode with ``absorbing``, tiled from its start with the last window padded past
    the crash (zero features, masked out, no reward)."""
    k = trajs[0].features.shape[-1] if trajs else 0
    feats, masks, rets = [], [], []
    for tr in trajs:
        for start in _starts(tr, length, absorbing):
            f = np.zeros((length, k))
            real = np.asarray(tr.features[start : start + length], dtype=np.float64)
            f[: len(real)] = real
            feats.append(f)
            masks.append(np.arange(length) < len(real))
            rets.append(float(np.sum(tr.rews[start : start + length])))
    return Fragments(
        np.asarray(feats).reshape(len(feats), length, k),
        np.asarray(rets, dtype=np.float64),
        np.full(len(rets), round_),
        np.asarray(masks, dtype=bool).reshape(len(feats), length),
    )


def join(a: Fragments, b: Fragments) -> Fragments:
    return Fragments(
        np.concatenate([a.features, b.features]),
        np.concatenate([a.returns, b.returns]),
        np.concatenate([a.round, b.round]),
        np.concatenate([a.mask, b.mask]),
    )


def label(
    returns_a: np.ndarray, returns_b: np.ndarray, cfg: PreferencesConfig, rng: np.random.Generator
) -> np.ndarray:
    """The synthetic labeler's answers (1: A preferred): Bradley-Terry with rationality beta,
    then a ``label_noise`` share flipped
    (:func:`~drive_il.algos.reward.ranking.synthetic_answers`)."""
    from drive_il.algos.reward.ranking import synthetic_answers

    return synthetic_answers(
        returns_a, returns_b, rng, rationality=cfg.rationality, noise=cfg.label_noise
    )


def member_preferences(
    members: Sequence[LearnedReward], frags: Fragments, pairs: np.ndarray
) -> np.ndarray:
    """``(M, P)``: each member's ``P(A > B)`` on the fragment pairs ``(P, 2)``."""
    out = []
    for r in members:
        ret = frags.model_returns(r)
        out.append(1.0 / (1.0 + np.exp(-(ret[pairs[:, 0]] - ret[pairs[:, 1]]))))
    return np.asarray(out)


def choose(
    cfg: PreferencesConfig,
    members: Sequence[LearnedReward] | None,
    frags: Fragments,
    n: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """``n`` fragment pairs ``(n, 2)`` to ask, from ``cfg.candidates`` random pairs of distinct
    fragments: the highest variance of the members' ``P(A > B)`` (``disagreement``; at random
    before any fit) or random ones."""
    m = len(frags)
    a = rng.integers(0, m, size=cfg.candidates)
    b = (a + rng.integers(1, m, size=cfg.candidates)) % m
    cand = np.stack([a, b], 1)
    if cfg.selection == "random" or not members or len(members) < 2:
        return cand[rng.permutation(len(cand))[:n]]
    var = member_preferences(members, frags, cand).var(0)
    return cand[np.argsort(-var, kind="stable")[:n]]


def as_pairs(frags: Fragments, pairs: np.ndarray) -> SnippetPairs:
    """Asked pairs as Bradley-Terry training pairs (A as ``better``; the answer is its label)."""
    from drive_il.algos.reward.ranking import SnippetPairs

    return SnippetPairs(
        worse=frags.features[pairs[:, 1]],
        better=frags.features[pairs[:, 0]],
        mask=frags.mask[pairs[:, 1]],
        traj=pairs.copy(),
        starts=np.zeros_like(pairs),
        better_mask=frags.mask[pairs[:, 0]],
    )


def fit(
    cfg: PreferencesConfig, frags: Fragments, pairs: np.ndarray, answers: np.ndarray, *, seed: int
) -> tuple[list[LearnedReward], LearnedReward, float]:
    """The ensemble refitted on every answer so far; its levelled mean and the offset."""
    from drive_il.algos.reward import bradley_terry as bt
    from drive_il.algos.reward.model import demo_min_offset, mean_reward
    from drive_il.algos.reward.trex import fit_settings

    flat = frags.real_steps
    mean, std = bt.standardization([flat])
    settings = fit_settings(cfg.trex)
    train = as_pairs(frags, pairs)
    members = [
        bt.fit_member(train, mean, std, settings, seed=seed * 1000 + m, labels=answers)[0]
        for m in range(cfg.trex.ensemble)
    ]
    levelled = cfg.trex.level == "demo-min" and cfg.after_crash == "none"
    offset = demo_min_offset(mean_reward(members), [flat]) if levelled else 0.0
    return members, mean_reward(members, offset), offset


def train(
    cfg: PreferencesConfig, demos: Demos, *, seed: int, progress: bool = False, workers: int = 1
) -> Result:
    """Rounds of roll out, query, refit (see the module doc); ``demos`` gives only the preset
    (no demonstration is used)."""
    from drive_il.algos.cloning.labels import soft_expert
    from drive_il.algos.reward.model import reward_state
    from drive_il.algos.reward.planner_policy import planner_policy, rollout_seeds
    from drive_il.checkpoints import plain
    from drive_il.data.rollout import collect
    from drive_il.errors import DriveILError
    from drive_il.ope.ranking import spearman

    cfg.validate()
    t0 = time.perf_counter()
    rng = np.random.default_rng([seed, 7])
    seeds = rollout_seeds(
        [], cfg.rounds * cfg.episodes_per_round, seed=seed, paired=False, seed_base=cfg.seed_base
    )
    per_round = np.diff(np.linspace(0, cfg.queries, cfg.rounds + 1).round().astype(int))
    frags: Fragments | None = None
    members: list[LearnedReward] = []
    reward: LearnedReward | None = None
    asked = np.zeros((0, 2), dtype=np.int64)
    answers = np.zeros(0)
    records: list[dict[str, Any]] = []
    rewards: list[dict[str, Any]] = []  # each round's reward, for the score against queries
    env_steps = 0
    for r in range(cfg.rounds):
        # Round 1: the zero reward, under which the softmax explorer drives at random.
        policy = planner_policy(
            reward if reward is not None else np.zeros(N_FEATURES), cfg.trex.planner, NAME
        )
        explorer = soft_expert(policy, cfg.rollout_temperature)
        batch = seeds[r * cfg.episodes_per_round : (r + 1) * cfg.episodes_per_round]
        eps = collect(explorer, demos.preset, batch, obs_type=demos.obs_type, workers=workers)
        env_steps += sum(len(e.trajectory) for e in eps)
        new = cut_fragments(
            [e.trajectory for e in eps],
            cfg.fragment_length,
            r,
            absorbing=cfg.after_crash == "absorbing",
        )
        frags = new if frags is None else join(frags, new)
        if len(frags) < 2:
            raise DriveILError(
                f"round {r + 1}: fewer than 2 fragments of {cfg.fragment_length} steps "
                "(episodes too short): lower fragment_length"
            )
        pairs = choose(cfg, members, frags, int(per_round[r]), rng)
        asked = np.concatenate([asked, pairs])
        answers = np.concatenate(
            [answers, label(frags.returns[pairs[:, 0]], frags.returns[pairs[:, 1]], cfg, rng)]
        )
        members, reward, offset = fit(cfg, frags, asked, answers, seed=seed)
        rewards.append(reward_state(reward))
        pred = frags.model_returns(reward)
        records.append(
            {
                "round": r + 1,
                "queries": int(len(asked)),
                "fragments": int(len(frags)),
                "rollout_return": float(np.mean([e.trajectory.ret for e in eps])),
                "rollout_crash_rate": float(np.mean([e.trajectory.crashed for e in eps])),
                "answer_agreement": float(
                    np.mean((pred[asked[:, 0]] > pred[asked[:, 1]]) == (answers > 0.5))
                ),
                "spearman_fragments": float(spearman(pred, frags.returns)),
            }
        )
        if progress:
            import sys

            print(f"[{NAME}] {records[-1]}", file=sys.stderr)
    assert reward is not None and frags is not None
    return Result(
        algo=NAME,
        policy=planner_policy(reward, cfg.trex.planner, NAME),
        config=cfg,
        model={
            "reward": rewards[-1],  # the last round's reward is the policy's
            "members": [reward_state(m) for m in members],
            "offset": offset,
            "round_rewards": rewards,
            "planner": plain(dataclasses.asdict(cfg.trex.planner)),
        },
        train_time_s=time.perf_counter() - t0,
        demos=0,
        env_steps=env_steps,
        stats=plain({"queries": int(len(asked)), **records[-1]}),
        records=records,
    )


def load_policy(model: dict[str, Any], name: str) -> TTCPlanner:
    """The planner with the saved ensemble reward."""
    from drive_il.algos.reward.trex import load_policy as trex_policy

    return trex_policy(model, name)


def bench_curves(res: Result) -> list[dict[str, Any]]:
    """The rollouts' return and the reward's rank correlation with the true return of the
    fragments, round by round, against the queries asked."""
    from drive_il.algos.base import records_curve

    return [
        *records_curve(res, f"{res.algo}_rollouts", "queries", "rollout_return",
                       xlabel="queries asked", ylabel="return of the round's rollouts"),
        *records_curve(res, f"{res.algo}_spearman", "queries", "spearman_fragments",
                       xlabel="queries asked", ylabel="Spearman(learned, true), fragments"),
    ]  # fmt: skip
