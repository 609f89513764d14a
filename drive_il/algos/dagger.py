"""DAgger: dataset aggregation (Ross, Gordon & Bagnell 2011).

Round ``i`` rolls out the mixture ``pi_i = beta_i * pi_expert + (1 - beta_i) * pi_learner``,
asks the expert for its action at every visited state, adds those (observation, expert action)
pairs to the aggregated dataset and retrains the learner with behavioral cloning on all of it.

* The mixture is one :class:`~drive_il.types.Policy` whose ``action_probs`` is the exact behavior
  distribution ``beta * pi_e + (1 - beta) * pi_l``; sampling from it (with the rollout's
  per-episode generator) is the weighted coin of the paper, and the recorded
  ``behavior_probs`` stay correct for off-policy evaluation.
* The expert is queried once per visited state: the rollout's labeler and the mixture share an
  :class:`ExpertCache` (the planner costs ~45 ms a query).
* The planner labels each state from the live simulator; the learner sees observations only.
* Beta schedules: ``linear`` ``beta_i = max(0, 1 - i / N)``, ``exponential`` ``beta_i = p ** i``;
  round 0 has ``beta = 1`` (pure expert) either way. Without a learner yet (no initial
  demonstrations), the mixture is the expert whatever beta says.
* Training episodes use seeds ``seed, seed + 1, ...`` (skipping the seeds of the initial
  demonstrations), all below :data:`drive_il.eval.EVAL_SEED_BASE`; each round evaluates the
  learner on the evaluation seeds from ``EVAL_SEED_BASE``, the same seeds every round.
"""

from __future__ import annotations

import dataclasses
import time
import zlib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from drive_il.algos.bc import (
    BCConfig,
    BCPolicy,
    TrainResult,
    demos_to_arrays,
    label_costs,
    train_on_arrays,
)
from drive_il.envs import OBS_TYPES, get_preset
from drive_il.errors import DriveILError
from drive_il.planners.ttc_vi import TTCPlanner, q_to_probs
from drive_il.policies import Greedy, observation_probs
from drive_il.spaces import LANE_CHANGE_ACTIONS, N_ACTIONS
from drive_il.types import Policy, ProbsPolicy, Trajectory

BetaSchedule = Callable[[int], float]
BETA_SCHEDULES = ("linear", "exponential")
QUERY_MODES = ("all", "lane_changes")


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


@dataclasses.dataclass(frozen=True)
class DAggerConfig:
    """DAgger hyperparameters."""

    rounds: int = 10
    """Aggregation rounds (round 0 rolls out the expert alone)."""
    episodes_per_round: int = 10
    """Expert-labeled episodes collected per round."""
    beta: str = "linear"
    """Beta schedule: linear (beta_i = max(0, 1 - i/N)) or exponential (beta_i = p^i)."""
    beta_rampdown: int = 5
    """N of the linear schedule: rounds until beta reaches 0."""
    beta_decay: float = 0.5
    """p of the exponential schedule."""
    bc: BCConfig = dataclasses.field(
        default_factory=lambda: BCConfig(val_fraction=0.0, max_epochs=30, greedy=True)
    )
    """Behavioral cloning settings for retraining on the aggregated data: every label is
    trained on, for a fixed 30 epochs (imitation's BC default), instead of BC's early stopping on
    20 % of the episodes held out. On validation seeds 200000-200099 (the cautious expert, 5
    rounds x 4 episodes, training seeds 0-2, hard labels, sampling learner) the held-out split
    returned 18.87 / 20.94 / 15.93 with 31 / 9 / 62 % crashes, all labels 20.12 / 21.02 / 20.37
    with 30 / 11 / 20 %: a few episodes a round leave too little to split, and early stopping
    on so small a split is noisy. ``greedy``: the learner acts with its most likely action, in
    the rollouts and as the returned policy (see ``label_temperature``)."""
    label_temperature: float = 1.0
    """0: the learner fits the expert's action (hard labels). T > 0: it fits the expert's
    Boltzmann distribution ``softmax(Q / T)`` over the planner's Q-values (policy distillation,
    Rusu et al. 2016), so states where several actions are near-equal -- or every action but one
    crashes -- teach the ranking, not an arbitrary winner. The expert part of the rollouts stays
    greedy. Distillation pays only with a greedy learner (``bc.greedy``): sampled, the learner
    re-enacts the Boltzmann expert, risky actions included. On validation seeds 200000-200099
    (5 rounds x 4 episodes, training seeds 0-2), return / crash rate, mean of the 3 seeds:

    =================================  ===============  =============
    labels, learner                    cautious expert  fast expert
    =================================  ===============  =============
    hard, sampling (until 977f444)     20.50 / 20 %     18.65 / 53 %
    hard, sampling; greedy only in
    evaluation (training seeds 0-5)    20.65 / 17 %
    T = 0.3, sampling                  19.39 / 29 %
    T = 1, sampling                    19.52 / 26 %
    T = 0.3, greedy                    21.61 / 8 %
    T = 1, greedy (default)            21.77 / 9 %      21.26 / 25 %
    =================================  ===============  =============

    Imitation's DAgger on the same seeds (training seeds 0-5): 20.94 / 17 %, evaluated
    greedily 21.21 / 15 %. The cautious expert: 22.88 / 0 %."""
    queries: str = "lane_changes"
    """Which visited states the expert labels. ``all``: every state, the rollouts driven by the
    beta mixture (Ross et al. 2011). ``lane_changes``: once there is a learner (after the
    expert's round 0, or from the start with initial demonstrations) it drives alone, and the
    expert labels only the states where the learner changes lanes plus a random
    ``query_share`` of the others, until the round has spent its label budget
    (``episodes_per_round`` episodes' worth of steps); the learner then drives on to the end of
    the episode without labels, and more episodes follow (in one process: the budget is shared
    across the round's episodes, so ``workers`` parallelizes only the other rounds and the
    evaluations). The same number of labels thus covers
    more of the learner's own states, and above all its lane changes, where its crashes start
    (``reports/crashes-dagger``: 98 of 111 crashes follow a lane change). Selective queries as in
    SafeDAgger (Zhang & Cho 2017) and ThriftyDAgger (Hoque et al. 2021), with the learner's own
    decision as the trigger. On validation seeds 200000-200099 (5 rounds x 4 episodes' worth,
    training seeds 0-2), return / crash rate: cautious expert ``all`` 21.77 / 8.7 %,
    ``lane_changes`` 22.28 / 4.3 % (per seed 6 / 0 / 7 %); the learner driving alone with every
    state labeled (seed 0 only) 20.63 / 13 %, so the gain is the selection. These were measured
    with a prototype of the rule whose random share came from a generator, not from the
    observation; ``reports/dagger-selective-20`` measures this code on the evaluation seeds.
    This code on the same validation seeds: 22.12 / 6.3 % (per seed 3 / 6 / 10 %). Tried
    beside it, none beyond the seeds' spread: the trigger "the learner's softmax lane-change
    probability >= 0.25" 22.12 / 4.7 %, ">= 0.1" 21.91 / 5.0 % (both spend the 600 labels
    within about 700 visited states, against 1200-1630), "or the observation shows a vehicle
    alongside in a neighbouring lane" 21.80 / 7.3 %, 10 rounds x 2 episodes' worth
    21.90 / 5.0 %, ``query_share`` 0.05 21.99 / 7.0 % or 0.5 21.91 / 7.0 %, and labeling also
    the last 3 states before each crash of a training rollout (found by replaying it; 4-13
    labels a run: the learner seldom crashes in training) 21.93 / 5.7 %. With 600 labels
    the crash rate stays at 5-7 % whichever states they go to."""
    query_share: float = 0.2
    """With ``queries="lane_changes"``: the share of the learner's other states labeled too."""
    max_episodes_per_round: int = 100
    """With ``queries="lane_changes"``: at most this many episodes a round, labels or not."""
    warm_start: bool = False
    """Retrain from the previous round's weights instead of from scratch."""
    eval_episodes: int = 10
    """Evaluation episodes per round (evaluation seeds; 0: no evaluation)."""
    preset: str = "fast"
    """Environment preset."""
    obs_type: str = "features"
    """Observation type the learner decides on."""

    @classmethod
    def fast(cls) -> DAggerConfig:
        """Tiny preset for tests."""
        return cls(
            rounds=2,
            episodes_per_round=2,
            beta_rampdown=2,
            bc=dataclasses.replace(BCConfig.fast(), greedy=True),
            queries="all",
            eval_episodes=2,
            preset="tiny",
        )

    def schedule(self) -> BetaSchedule:
        if self.beta == "linear":
            return linear_beta(self.beta_rampdown)
        if self.beta == "exponential":
            return exponential_beta(self.beta_decay)
        raise DriveILError(f"unknown beta schedule {self.beta!r}; choose from {BETA_SCHEDULES}")

    def validate(self) -> None:
        if self.rounds < 1 or self.episodes_per_round < 1:
            raise DriveILError("rounds and episodes_per_round must be >= 1")
        if self.eval_episodes < 0:
            raise DriveILError("eval_episodes must be >= 0")
        if self.queries not in QUERY_MODES:
            raise DriveILError(f"unknown queries {self.queries!r}; choose from {QUERY_MODES}")
        if not 0.0 <= self.query_share <= 1.0:
            raise DriveILError(f"query_share must lie in [0, 1], got {self.query_share}")
        if self.max_episodes_per_round < self.episodes_per_round:
            raise DriveILError("max_episodes_per_round must be >= episodes_per_round")
        if not self.label_temperature >= 0:
            raise DriveILError(f"label_temperature must be >= 0, got {self.label_temperature}")
        if self.bc.regret_weight > 0 and self.label_temperature == 0:
            raise DriveILError(
                "regret_weight needs soft labels: set label_temperature > 0 (hard labels carry "
                "no action costs)"
            )
        if self.obs_type not in OBS_TYPES:
            raise DriveILError(
                f"unknown observation type {self.obs_type!r}; choose from {OBS_TYPES}"
            )
        get_preset(self.preset)
        self.schedule()
        self.bc.validate()

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["bc"] = self.bc.to_dict()
        return d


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
    if not isinstance(expert, TTCPlanner):
        raise DriveILError(
            f"soft labels need a planner expert with Q-values; {expert.name!r} is not one "
            "(label_temperature=0 trains on its actions)"
        )
    return TTCPlanner(
        expert.reward, dataclasses.replace(expert.cfg, temperature=temperature), expert.name
    )


class MixturePolicy(ProbsPolicy):
    """``beta * pi_expert + (1 - beta) * pi_learner`` (the expert alone without a learner)."""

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


def episode_steps(preset: str) -> int:
    """Decisions in a full episode of ``preset`` (duration x policy frequency): one episode's
    worth of labels."""
    from drive_il.envs import make_env

    env = make_env(preset)
    u: Any = env.unwrapped
    try:
        c = u.config
        return int(round(c["duration"] * c["policy_frequency"]))
    finally:
        env.close()


def tie_labeler(expert: Policy) -> Policy:
    """The labeler that shows which actions the expert ranks first: a planner answers with
    ``softmax(Q / 1)``, in which equivalent actions (LANE_LEFT in the leftmost lane and IDLE,
    FASTER at top speed and IDLE) have exactly equal probability, since the planner gives them
    exactly the same Q; its greedy action is ``q_to_probs(p, 0)``'s, as the greedy planner's.
    Any other expert is its own labeler."""
    return soft_expert(expert, 1.0) if isinstance(expert, TTCPlanner) else expert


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


def training_seeds(first: int, count: int, exclude: set[int]) -> list[int]:
    """``count`` seeds from ``first`` upward, skipping ``exclude``; all in the training range."""
    from drive_il.seeds import EVAL_SEED_BASE

    if first < 0:
        raise DriveILError(f"training seeds must be >= 0, got {first}")
    seeds: list[int] = []
    s = first
    while len(seeds) < count:
        if s not in exclude:
            seeds.append(s)
        s += 1
    if seeds and seeds[-1] >= EVAL_SEED_BASE:
        raise DriveILError(
            f"training seeds would reach {seeds[-1]}: they must stay below {EVAL_SEED_BASE} "
            "(the evaluation range)"
        )
    return seeds


@dataclasses.dataclass
class DAggerResult:
    """The final learner, one record per round, and the last retraining's history."""

    policy: BCPolicy
    records: list[dict[str, Any]]
    history: dict[str, Any]
    config: DAggerConfig
    wall_time_s: float

    def summary(self) -> dict[str, Any]:
        last = self.records[-1]
        return {
            "rounds": len(self.records),
            "labels": last["labels_cumulative"],
            "dataset_size": last["dataset_size"],
            "final_disagreement": last["disagreement"],
            "eval_return": last["eval_return"],
            "eval_crash_rate": last["eval_crash_rate"],
            "train_accuracy": last["train_accuracy"],
            "val_accuracy": last["val_accuracy"],
            "wall_time_s": self.wall_time_s,
        }

    def save(self, path: str | Path, extra: dict[str, Any] | None = None) -> Path:
        info = {"config": self.config.to_dict(), "records": self.records, **(extra or {})}
        return self.policy.save(path, kind="dagger", extra=info)


def _eval(policy: Policy, cfg: DAggerConfig, workers: int) -> tuple[Any, Any, float]:
    if cfg.eval_episodes == 0:
        return None, None, 0.0
    from drive_il.eval import evaluate
    from drive_il.seeds import EVAL_SEED_BASE

    t0 = time.perf_counter()
    df = evaluate(
        policy,
        cfg.preset,
        cfg.eval_episodes,
        EVAL_SEED_BASE,
        obs_type=cfg.obs_type,
        workers=workers,
    )
    return float(df["return"].mean()), float(df["crashed"].mean()), time.perf_counter() - t0


def _bc_stats(res: TrainResult) -> dict[str, Any]:
    s = res.summary()
    return {
        "epochs": s["epochs"],
        "train_accuracy": s["train_accuracy"],
        "val_accuracy": s["val_accuracy"],
    }


def train(
    cfg: DAggerConfig,
    *,
    expert: Policy,
    seed: int,
    initial_demos: Sequence[Trajectory] | None = None,
    workers: int = 1,
    progress: bool = False,
    name: str = "dagger",
) -> DAggerResult:
    """Run DAgger with ``expert`` labeling every visited state; see the module docstring.

    ``seed`` is the first training episode seed and seeds the learner's training. Each record
    has ``round, beta, seeds, steps`` (new states), ``labels_cumulative`` (expert labels
    queried so far, initial demonstrations included), ``dataset_size``, ``disagreement``
    (fraction of the new states where the learner that drove this round -- None in a
    pure-expert round without learner -- takes an action the expert does not rank first;
    an action equivalent to the expert's agrees, see :func:`disagrees`), ``regret`` (that
    learner's :func:`expert_regret` on those states; None also for an expert without Q-values),
    ``behavior_return, behavior_crash_rate`` (of the mixture), the retrained learner's
    ``epochs, train_accuracy, val_accuracy``, ``eval_return, eval_crash_rate`` (on the
    evaluation seeds) and the ``collect/train/eval/wall`` times in seconds.
    """
    from drive_il.data.rollout import collect, iter_episodes

    cfg.validate()
    schedule = cfg.schedule()
    t_start = time.perf_counter()
    soft = cfg.label_temperature > 0
    # One planner query per state serves the label (soft, or hard: its argmax), the rollout's
    # expert action (greedy) and the disagreement (up to equivalent actions).
    labeler = soft_expert(expert, cfg.label_temperature) if soft else tie_labeler(expert)
    cache = ExpertCache(labeler)
    driver = Greedy(cache) if labeler is not expert else cache
    # The labels are softmax(Q / label_t) when the expert is a planner.
    label_t = cfg.label_temperature if soft else (1.0 if labeler is not expert else None)

    obs_parts: list[np.ndarray] = []
    label_parts: list[np.ndarray] = []
    group_parts: list[np.ndarray] = []
    n_groups = 0
    used: set[int] = set()
    learner: BCPolicy | None = None
    last: TrainResult | None = None
    labels_total = 0
    if initial_demos:
        obs0, acts0, groups0, _ = demos_to_arrays(initial_demos, obs_type=cfg.obs_type)
        obs_parts.append(obs0)
        label_parts.append(np.eye(N_ACTIONS)[acts0] if soft else acts0)
        group_parts.append(groups0)
        n_groups = int(groups0.max()) + 1
        labels_total = len(acts0)
        used = {int(tr.seed) for tr in initial_demos}
        last = train_on_arrays(
            cfg.bc, obs0, acts0, seed=seed, obs_type=cfg.obs_type, groups=groups0, name=name
        )
        learner = last.policy

    selective = cfg.queries == "lane_changes"
    per_round = cfg.max_episodes_per_round if selective else cfg.episodes_per_round
    budget = cfg.episodes_per_round * episode_steps(cfg.preset) if selective else 0
    all_seeds = training_seeds(seed, cfg.rounds * per_round, used)  # consumed in order
    next_seed = 0
    records: list[dict[str, Any]] = []
    rounds: Any = range(cfg.rounds)
    if progress:
        from tqdm import tqdm

        rounds = tqdm(rounds, desc=f"dagger {expert.name}", unit="round", leave=False)
    for r in rounds:
        t0 = time.perf_counter()
        if selective and learner is not None:
            beta = 0.0
            selector = SelectiveLabeler(cache, learner, cfg.query_share, budget, salt=seed + r)
            eps = []
            for e in iter_episodes(
                learner,
                cfg.preset,
                all_seeds[next_seed : next_seed + cfg.max_episodes_per_round],
                obs_type=cfg.obs_type,
                labeler=selector,
            ):
                eps.append(e)
                if selector.remaining == 0:
                    break
        else:
            beta = float(schedule(r)) if learner is not None else 1.0
            mixture = MixturePolicy(driver, learner, beta, name=f"{name}-mixture-r{r}")
            eps = collect(
                mixture,
                cfg.preset,
                all_seeds[next_seed : next_seed + cfg.episodes_per_round],
                obs_type=cfg.obs_type,
                workers=workers,
                labeler=cache,
                progress=progress,
                desc=f"round {r} (beta={beta:.2f})",
            )
        next_seed += len(eps)
        # (observations, labels) of the labeled states, episode by episode
        parts = [
            (e.trajectory.obs[:-1][m], e.labels[m])
            for e in eps
            if e.labels is not None
            for m in [np.isfinite(e.labels).all(1)]
            if m.any()
        ]
        new_obs = [o for o, _ in parts]
        steps = int(sum(len(o) for o in new_obs))
        dis = reg = None
        if parts:
            obs_new = np.concatenate(new_obs).astype(np.float32)
            dist_new = np.concatenate([lab for _, lab in parts])
            lab_new = q_to_probs(dist_new, 0.0).argmax(1)
            if learner is not None:
                dis = disagreement(learner, obs_new, dist_new)
                if label_t is not None:
                    reg = expert_regret(learner, obs_new, dist_new, label_t)
            obs_parts.append(obs_new)
            label_parts.append(dist_new if soft else lab_new.astype(np.int64))
            group_parts.append(
                np.concatenate([np.full(len(o), n_groups + i) for i, o in enumerate(new_obs)])
            )
            n_groups += len(new_obs)
        labels_total += steps
        t1 = time.perf_counter()
        if not label_parts:
            raise DriveILError("DAgger collected no states to learn from")
        last = train_on_arrays(
            cfg.bc,
            np.concatenate(obs_parts),
            np.concatenate(label_parts),
            seed=seed + r + 1,
            obs_type=cfg.obs_type,
            groups=np.concatenate(group_parts),
            init=learner if cfg.warm_start else None,
            name=name,
        )
        learner = last.policy
        t2 = time.perf_counter()
        ev_ret, ev_crash, t_eval = _eval(learner, cfg, workers)
        rec = {
            "round": r,
            "beta": beta,
            "episodes": len(eps),
            "first_seed": int(eps[0].trajectory.seed),
            "last_seed": int(eps[-1].trajectory.seed),
            "steps": steps,
            "states_visited": int(sum(len(e.trajectory) for e in eps)),
            "labels_cumulative": labels_total,
            "dataset_size": int(sum(len(x) for x in label_parts)),
            "disagreement": dis,
            "regret": reg,
            "behavior_return": float(np.mean([e.stats["return"] for e in eps])),
            "behavior_crash_rate": float(np.mean([bool(e.stats["crashed"]) for e in eps])),
            **_bc_stats(last),
            "eval_return": ev_ret,
            "eval_crash_rate": ev_crash,
            "eval_episodes": cfg.eval_episodes,
            "collect_time_s": t1 - t0,
            "train_time_s": t2 - t1,
            "eval_time_s": t_eval,
            "wall_time_s": time.perf_counter() - t0,
        }
        records.append(rec)
        if progress and hasattr(rounds, "set_postfix"):
            rounds.set_postfix(
                labels=labels_total,
                dis="-" if dis is None else f"{dis:.3f}",
                ret="-" if ev_ret is None else f"{ev_ret:.2f}",
            )
    assert learner is not None and last is not None
    return DAggerResult(learner, records, last.history, cfg, time.perf_counter() - t_start)


__all__ = [
    "BETA_SCHEDULES",
    "DAggerConfig",
    "DAggerResult",
    "ExpertCache",
    "Greedy",
    "MixturePolicy",
    "QUERY_MODES",
    "SelectiveLabeler",
    "disagreement",
    "disagrees",
    "episode_steps",
    "expert_regret",
    "exponential_beta",
    "linear_beta",
    "soft_expert",
    "tie_labeler",
    "train",
    "training_seeds",
    "uniform_draw",
]
