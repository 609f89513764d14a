"""What DAgger and the imitation library's DAgger share: beta schedules, the expert as a labeler
(cached, softened, selective), the beta mixture, the error measures against the expert's labels
and the training episode seeds (numpy only; the planner is imported where it is needed).

DAgger (Ross, Gordon & Bagnell 2011) rolls out ``pi_i = beta_i pi_expert + (1 - beta_i)
pi_learner`` in round ``i`` and aggregates the expert's labels of the visited states.

* Beta schedules: ``linear`` ``beta_i = max(0, 1 - i / N)``, ``exponential`` ``beta_i = p ** i``
  (imitation's ``LinearBetaSchedule`` and ``ExponentialBetaSchedule``: the same formulas).
* Labels of a planner expert are Boltzmann distributions ``softmax(Q / T)`` over its Q-values:
  :func:`tie_labeler` (``T = 1``) makes actions of exactly equal value equally likely, so
  :func:`disagrees` counts an equivalent action as agreeing; :func:`expert_regret` reads
  AggreVaTe's cost ``max_a Q(s, a) - Q(s, a_learner)`` (Ross & Bagnell 2014) off them.
"""

from __future__ import annotations

import dataclasses
import typing
import zlib
from collections.abc import Callable, Collection
from typing import Any, Literal

import numpy as np

from drive_il.algos.base import Demos, in_range, require
from drive_il.algos.cloning.arrays import label_costs
from drive_il.errors import DriveILError, one_of
from drive_il.policies import observation_probs
from drive_il.seeds import DEMO_SEED_STRIDE, MAX_EPISODES, episode_block
from drive_il.spaces import LANE_CHANGE_ACTIONS
from drive_il.types import Policy, ProbsPolicy

BetaSchedule = Callable[[int], float]
BetaKind = Literal["linear", "exponential"]
BETA_SCHEDULES: tuple[str, ...] = typing.get_args(BetaKind)


# -- beta schedules ------------------------------------------------------------------------------
def linear_beta(rampdown_rounds: int) -> BetaSchedule:
    """``beta_i = max(0, 1 - i / N)``."""
    if rampdown_rounds < 1:
        raise DriveILError(f"linear beta needs rampdown rounds >= 1, got {rampdown_rounds}")
    return lambda i: max(0.0, 1.0 - i / rampdown_rounds)


def exponential_beta(p: float) -> BetaSchedule:
    """``beta_i = p ** i``."""
    if not 0.0 <= p <= 1.0:
        raise DriveILError(f"exponential beta needs 0 <= p <= 1, got {p}")
    return lambda i: float(p**i)


def beta_schedule(kind: str, rampdown: int, decay: float) -> BetaSchedule:
    """The schedule ``kind`` (:data:`BETA_SCHEDULES`) with its parameter."""
    if kind == "linear":
        return linear_beta(rampdown)
    if kind == "exponential":
        return exponential_beta(decay)
    raise DriveILError(f"unknown beta schedule {kind!r}; choose from {BETA_SCHEDULES}")


# -- the expert as a labeler ---------------------------------------------------------------------
def queried_expert(demos: Demos, learner: str) -> Policy:
    """The expert ``learner`` queries: ``demos.expert``'s planner (a one-line error if the
    demonstrations name none)."""
    from drive_il.experts import load_expert

    return load_expert(demos.require_expert(learner))


class ExpertCache(ProbsPolicy):
    """A policy that remembers its last answer, so the labeler and the mixture pay one expert
    query per state. A hit needs the very same observation object and simulator state
    (env identity, road identity, step count and time)."""

    def __init__(self, policy: Policy) -> None:
        self.policy = policy
        self.name = policy.name
        self.queries = 0
        self._obs: Any = None
        self._key: Any = None
        self._probs: np.ndarray | None = None

    @staticmethod
    def _state_key(env: Any) -> tuple[Any, ...]:
        u = getattr(env, "unwrapped", env)
        return (
            id(u),
            id(getattr(u, "road", None)),
            getattr(u, "steps", None),
            getattr(u, "time", None),
        )

    def action_probs(self, obs: np.ndarray, env: Any) -> np.ndarray:
        key = self._state_key(env)
        if self._probs is not None and obs is self._obs and key == self._key:
            return self._probs.copy()
        p = np.asarray(self.policy.action_probs(obs, env), dtype=np.float64)
        self.queries += 1
        self._obs, self._key, self._probs = obs, key, p
        return p.copy()

    def __getstate__(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d.update(_obs=None, _key=None, _probs=None)
        return d


def soft_expert(expert: Policy, temperature: float) -> Policy:
    """The planner ``expert`` answering with ``softmax(Q / temperature)``."""
    from drive_il.planners.ttc_vi import TTCPlanner

    if not isinstance(expert, TTCPlanner):
        raise DriveILError(
            f"soft labels need a planner expert with Q-values; {expert.name!r} is not one "
            "(label_temperature=0 trains on its actions)"
        )
    return TTCPlanner(
        expert.reward, dataclasses.replace(expert.cfg, temperature=temperature), expert.name
    )


def tie_labeler(expert: Policy) -> Policy:
    """The labeler that shows which actions the expert ranks first: a planner answers with
    ``softmax(Q / 1)``, in which equivalent actions (LANE_LEFT in the leftmost lane and IDLE,
    FASTER at top speed and IDLE) have exactly equal probability, since the planner gives them
    exactly the same Q; its greedy action is ``q_to_probs(p, 0)``'s, as the greedy planner's.
    Any other expert is its own labeler."""
    from drive_il.planners.ttc_vi import TTCPlanner

    return soft_expert(expert, 1.0) if isinstance(expert, TTCPlanner) else expert


class BetaMixture(ProbsPolicy):
    """``beta * pi_expert + (1 - beta) * pi_learner`` (the expert alone without a learner): the
    exact behavior distribution, so sampling it with the rollout's generator is the paper's
    weighted coin and the recorded ``behavior_probs`` stay right for off-policy evaluation."""

    def __init__(self, expert: Policy, learner: Policy | None, beta: float, name: str = "mixture"):
        if not 0.0 <= beta <= 1.0:
            raise DriveILError(f"beta must lie in [0, 1], got {beta}")
        self.expert = expert
        self.learner = learner
        self.beta = float(beta)
        self.name = name

    def action_probs(self, obs: np.ndarray, env: Any) -> np.ndarray:
        if self.learner is None or self.beta >= 1.0:
            return np.asarray(self.expert.action_probs(obs, env), dtype=np.float64)
        pl = np.asarray(self.learner.action_probs(obs, env), dtype=np.float64)
        if self.beta <= 0.0:
            return pl
        pe = np.asarray(self.expert.action_probs(obs, env), dtype=np.float64)
        p = self.beta * pe + (1.0 - self.beta) * pl
        return p / p.sum()


class SelectiveLabeler:
    """The expert's label where ``learner`` changes lanes and on a random ``share`` of the other
    states, while ``budget`` labels remain; elsewhere None, no query (see
    ``DAggerConfig.queries``). The draw is a function of the observation and ``salt``: the same
    rollout gets the same queries, in any process."""

    def __init__(
        self, expert: Policy, learner: Policy, share: float, budget: int, salt: int
    ) -> None:
        self.expert = expert
        self.learner = learner
        self.share = float(share)
        self.remaining = int(budget)
        self.salt = int(salt)
        self.name = f"{expert.name}-selective"

    def action_probs(self, obs: np.ndarray, env: Any) -> np.ndarray | None:
        if self.remaining <= 0:
            return None
        decision = int(np.argmax(self.learner.action_probs(obs, env)))
        if decision not in LANE_CHANGE_ACTIONS and uniform_draw(obs, self.salt) >= self.share:
            return None
        self.remaining -= 1
        return np.asarray(self.expert.action_probs(obs, env), dtype=np.float64)


def uniform_draw(obs: np.ndarray, salt: int) -> float:
    """A number in [0, 1) determined by the observation's bytes and ``salt``."""
    key = zlib.crc32(np.ascontiguousarray(obs, dtype=np.float32).tobytes())
    return float(np.random.default_rng([int(salt), key]).random())


# -- error measures against the expert's labels --------------------------------------------------
def disagrees(actions: np.ndarray, label_probs: np.ndarray) -> np.ndarray:
    """(N,) bool: ``actions`` is not among the most likely actions of the label distributions
    ``(N, N_ACTIONS)``. With :func:`tie_labeler`'s labels an equivalent action agrees: an
    action of the same outcome as the expert's is not an error. One-hot labels name one action."""
    p = np.asarray(label_probs, dtype=np.float64)
    a = np.asarray(actions, dtype=np.int64)
    return p[np.arange(len(a)), a] < p.max(1)


def disagreement(learner: Policy, obs: np.ndarray, label_probs: np.ndarray) -> float:
    """Fraction of states where the learner's most likely action is not one the expert ranks
    first (:func:`disagrees`)."""
    if len(label_probs) == 0:
        return float("nan")
    return float(disagrees(observation_probs(learner, obs).argmax(1), label_probs).mean())


def expert_regret(
    learner: Policy, obs: np.ndarray, label_probs: np.ndarray, temperature: float
) -> float:
    """Mean ``max_a Q(s, a) - Q(s, a_learner)`` over the states, the planner's value lost by the
    learner's most likely action (AggreVaTe's cost, Ross & Bagnell 2014), read off Boltzmann
    labels ``softmax(Q / temperature)`` as ``temperature * (log y_max - log y(a))``. Unlike the
    disagreement it weighs a near-tie by how little it costs and a crash by how much."""
    if len(label_probs) == 0:
        return float("nan")
    acts = observation_probs(learner, obs).argmax(1)
    costs = label_costs(label_probs)[np.arange(len(acts)), acts]
    return float(temperature * costs.mean())


# -- seeds ---------------------------------------------------------------------------------------
def training_seeds(seed: int, count: int, exclude: Collection[int] = ()) -> list[int]:
    """``count`` episode seeds of training seed ``seed``'s block
    (:func:`drive_il.seeds.episode_block`), from its first seed upward, skipping ``exclude``
    (the initial demonstrations' seeds); an error if they would leave the block."""
    block = episode_block(seed)
    skip = set(exclude)
    seeds: list[int] = []
    for s in block:
        if len(seeds) == count:
            break
        if s not in skip:
            seeds.append(s)
    if len(seeds) < count:
        raise DriveILError(
            f"{count} training episodes do not fit in the {len(block)} episode seeds of training "
            f"seed {seed} ([{block.start}, {block.stop})) besides the {len(skip & set(block))} "
            "demonstrations' seeds"
        )
    return seeds


# -- configs -------------------------------------------------------------------------------------
def check_round_fields(cfg: Any, episode_seeds: int, *, positive_decay: bool = False) -> None:
    """The fields both DAgger configs (ours and the peer's) share: rounds, episodes_per_round,
    the beta schedule, eval_episodes, and ``episode_seeds`` training episodes fitting in a
    training seed's block (``positive_decay``: imitation's exponential schedule needs p > 0)."""
    require(cfg.rounds >= 1, f"rounds must be >= 1, got {cfg.rounds}")
    require(
        cfg.episodes_per_round >= 1,
        f"episodes_per_round must be >= 1, got {cfg.episodes_per_round}",
    )
    one_of(cfg.beta, BETA_SCHEDULES, "beta schedule")
    require(cfg.beta_rampdown >= 1, f"beta_rampdown must be >= 1, got {cfg.beta_rampdown}")
    in_range("beta_decay", cfg.beta_decay, 0.0, 1.0, lo_open=positive_decay)
    require(
        0 <= cfg.eval_episodes <= MAX_EPISODES,
        f"eval_episodes must lie in 0 .. {MAX_EPISODES}, got {cfg.eval_episodes}",
    )
    require(
        episode_seeds <= DEMO_SEED_STRIDE,
        f"{episode_seeds} training episodes (rounds x episodes a round) exceed the "
        f"{DEMO_SEED_STRIDE} episode seeds of a training seed",
    )


__all__ = [
    "BETA_SCHEDULES",
    "BetaMixture",
    "BetaSchedule",
    "ExpertCache",
    "SelectiveLabeler",
    "beta_schedule",
    "check_round_fields",
    "disagreement",
    "disagrees",
    "expert_regret",
    "exponential_beta",
    "linear_beta",
    "queried_expert",
    "soft_expert",
    "tie_labeler",
    "training_seeds",
    "uniform_draw",
]
