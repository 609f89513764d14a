"""DAgger: dataset aggregation (Ross, Gordon & Bagnell 2011).

Round ``i`` rolls out the mixture ``pi_i = beta_i * pi_expert + (1 - beta_i) * pi_learner``,
asks the expert for its action at every visited state, adds those (observation, expert action)
pairs to the aggregated dataset and retrains the learner with behavioral cloning
(:mod:`drive_il.algos.cloning.bc`) on all of it:

    D <- D  u  {(o_t, pi_expert(s_t)) : s_t visited by pi_i},   pi_{i+1} = argmin_pi CE(pi; D).

* The mixture is one :class:`~drive_il.types.Policy` whose ``action_probs`` is the exact behavior
  distribution (:class:`~drive_il.algos.cloning.labels.BetaMixture`); round 0 has ``beta = 1``
  (pure expert), and without a learner yet (no initial demonstrations) the mixture is the
  expert whatever beta says.
* The expert is queried once per visited state: the rollout's labeler and the mixture share an
  :class:`~drive_il.algos.cloning.labels.ExpertCache`. The planner labels each state from the
  live simulator; the learner sees observations only.
* ``DAggerConfig.queries`` chooses the states the expert labels: all of them, or (selective
  queries, SafeDAgger, Zhang & Cho 2017; ThriftyDAgger, Hoque et al. 2021) the learner's lane
  changes and a share of the rest.
* Retraining fits every label for a fixed 30 epochs by default (imitation's BC default) instead
  of BC's early stopping on held-out episodes, which a few episodes a round leave too small to
  be reliable; the learner acts greedily, in the rollouts and as the returned policy (see
  ``DAggerConfig.label_temperature``). The defaults were chosen on validation seeds
  (docs/results.md).
* The expert is ``demos.expert``; ``demos.trajectories`` (possibly none) are the initial
  dataset; the rollouts run on ``demos.preset`` with ``demos.obs_type`` observations.

Seeds: everything derives from ``first``, the first episode seed of training seed ``seed``'s
block (:func:`drive_il.seeds.episode_block`): the training episodes use the block's seeds from
``first`` upward (skipping the initial demonstrations' seeds), the selective labeler of round
``r`` draws with salt ``first + r``, and the retraining after round ``r`` is seeded
``first + r + 1`` (the fit on the initial demonstrations ``first``). Each round evaluates the
learner on the evaluation seeds from :data:`drive_il.seeds.EVAL_SEED_BASE`, the same every round.
"""

from __future__ import annotations

import dataclasses
import time
import typing
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from drive_il.algos.base import Demos, Result, at_least, check_finite_fields, in_range, require
from drive_il.algos.cloning.bc import BCConfig, fit_stats, train_on_arrays
from drive_il.algos.cloning.bc import load_policy as load_policy
from drive_il.algos.cloning.labels import (
    BetaKind,
    BetaMixture,
    BetaSchedule,
    ExpertCache,
    SelectiveLabeler,
    beta_schedule,
    check_round_fields,
    disagreement,
    expert_regret,
    queried_expert,
    soft_expert,
    tie_labeler,
    training_seeds,
)
from drive_il.errors import DriveILError, one_of
from drive_il.planners.config import q_to_probs
from drive_il.policies import Greedy
from drive_il.seeds import episode_block
from drive_il.spaces import N_ACTIONS
from drive_il.types import Policy

if TYPE_CHECKING:
    from drive_il.algos.cloning.mlp import BCPolicy, Fit

QueryMode = Literal["all", "lane_changes"]
QUERY_MODES: tuple[str, ...] = typing.get_args(QueryMode)


@dataclasses.dataclass(frozen=True)
class DAggerConfig:
    """DAgger hyperparameters."""

    rounds: int = 10
    """Aggregation rounds (round 0 rolls out the expert alone)."""
    episodes_per_round: int = 10
    """Expert-labeled episodes collected per round."""
    beta: BetaKind = "linear"
    """Beta schedule: linear (beta_i = max(0, 1 - i/N)) or exponential (beta_i = p^i)."""
    beta_rampdown: int = 5
    """N of the linear schedule: rounds until beta reaches 0."""
    beta_decay: float = 0.5
    """p of the exponential schedule."""
    bc: BCConfig = dataclasses.field(
        default_factory=lambda: BCConfig(val_fraction=0.0, max_epochs=30, greedy=True)
    )
    """Retraining on the aggregated data (behavioral cloning; by default on every label for 30
    epochs, the learner greedy)"""
    label_temperature: float = 1.0
    """0: the learner fits the expert's action (hard labels). T > 0: it fits the expert's
    Boltzmann distribution ``softmax(Q / T)`` over the planner's Q-values (policy distillation,
    Rusu et al. 2016), so states where several actions are near-equal -- or every action but one
    crashes -- teach the ranking, not an arbitrary winner. The expert part of the rollouts stays
    greedy. Distillation pays only with a greedy learner (``bc.greedy``): sampled, the learner
    re-enacts the Boltzmann expert, risky actions included (docs/results.md)."""
    queries: QueryMode = "lane_changes"
    """Which visited states the expert labels. ``all``: every state, the rollouts driven by the
    beta mixture (Ross et al. 2011). ``lane_changes``: once there is a learner (after the
    expert's round 0, or from the start with initial demonstrations) it drives alone, and the
    expert labels only the states where the learner changes lanes plus a random
    ``query_share`` of the others, until the round has spent its label budget
    (``episodes_per_round`` episodes' worth of steps); the learner then drives on to the end of
    the episode without labels, and more episodes follow (in one process: the budget is shared
    across the round's episodes, so ``workers`` parallelizes only the other rounds and the
    evaluations). The same number of labels thus covers more of the learner's own states, and
    above all its lane changes, where its crashes start (reports/crashes-dagger). Selective
    queries as in SafeDAgger (Zhang & Cho 2017) and ThriftyDAgger (Hoque et al. 2021), with the
    learner's own decision as the trigger (reports/dagger-selective-20)."""
    query_share: float = 0.2
    """With ``queries="lane_changes"``: the share of the learner's other states labeled too."""
    max_episodes_per_round: int = 100
    """With ``queries="lane_changes"``: at most this many episodes a round, labels or not."""
    warm_start: bool = False
    """Retrain from the previous round's weights instead of from scratch."""
    eval_episodes: int = 10
    """Evaluation episodes per round (evaluation seeds; 0: no evaluation)."""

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
        )

    def schedule(self) -> BetaSchedule:
        return beta_schedule(self.beta, self.beta_rampdown, self.beta_decay)

    def episode_seeds(self) -> int:
        """Training episode seeds the rounds may use (at most)."""
        selective = self.queries == "lane_changes"
        return self.rounds * (self.max_episodes_per_round if selective else self.episodes_per_round)

    def validate(self) -> None:
        check_finite_fields(self)
        check_round_fields(self, self.episode_seeds())
        one_of(self.queries, QUERY_MODES, "queries")
        in_range("query_share", self.query_share, 0.0, 1.0)
        require(
            self.max_episodes_per_round >= self.episodes_per_round,
            "max_episodes_per_round must be >= episodes_per_round",
        )
        at_least(self, 0, "label_temperature")
        if self.bc.regret_weight > 0 and self.label_temperature == 0:
            raise DriveILError(
                "regret_weight needs soft labels: set label_temperature > 0 (hard labels carry "
                "no action costs)"
            )
        self.bc.validate()


# -- the benchmark's hooks (the imitation library's DAgger shares them) -------------------------
RECORDS_TABLE = "dagger_rounds"
"""The report's table of the rounds (``bench.runs.run_learner``)."""
RECORDS_COLUMNS = (
    "round",
    "beta",
    "labels_cumulative",
    "disagreement",
    "regret",
    "eval_return",
    "eval_crash_rate",
)
"""The record keys that table shows."""


def for_budget(cfg: Any, budget: int) -> Any:
    """A DAgger config (ours or the peer's) spending ``budget`` expert-labeled episodes: up to 5
    rounds of ``budget // rounds`` episodes, beta reaching 0 in the last round."""
    rounds = max(1, min(budget, 5))
    return dataclasses.replace(
        cfg,
        rounds=rounds,
        episodes_per_round=max(1, budget // rounds),
        beta_rampdown=max(1, rounds - 1),
    )


def bench_curves(res: Result) -> list[dict[str, Any]]:
    """The ``dagger_rounds`` plot: evaluation return against the expert labels used, one point
    per evaluated round (none without per-round evaluations)."""
    rounds = [r for r in res.records if r.get("eval_return") is not None]
    if not rounds:
        return []
    return [
        {
            "plot": "dagger_rounds",
            "label": "",
            "x": [r["labels_cumulative"] for r in rounds],
            "y": [r["eval_return"] for r in rounds],
            "xlabel": "expert labels used",
            "ylabel": "evaluation return",
        }
    ]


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


def _eval(policy: Policy, cfg: DAggerConfig, demos: Demos, workers: int) -> tuple[Any, Any, float]:
    if cfg.eval_episodes == 0:
        return None, None, 0.0
    from drive_il.eval import evaluate
    from drive_il.seeds import EVAL_SEED_BASE

    t0 = time.perf_counter()
    df = evaluate(
        policy,
        demos.preset,
        cfg.eval_episodes,
        EVAL_SEED_BASE,
        obs_type=demos.obs_type,
        workers=workers,
    )
    return float(df["return"].mean()), float(df["crashed"].mean()), time.perf_counter() - t0


def _bc_stats(fit: Fit) -> dict[str, Any]:
    s = fit_stats(fit)
    return {k: s[k] for k in ("epochs", "train_accuracy", "val_accuracy")}


def train(
    cfg: DAggerConfig, demos: Demos, *, seed: int, progress: bool = False, workers: int = 1
) -> Result:
    """DAgger with ``demos.expert`` labeling (see the module docstring and
    :func:`train_with_expert`)."""
    cfg.validate()
    expert = queried_expert(demos, "dagger")
    return train_with_expert(cfg, demos, expert, seed=seed, progress=progress, workers=workers)


def train_with_expert(
    cfg: DAggerConfig,
    demos: Demos,
    expert: Policy,
    *,
    seed: int,
    progress: bool = False,
    workers: int = 1,
    name: str = "dagger",
) -> Result:
    """DAgger with the policy ``expert`` labeling the visited states (any policy; a planner's
    Q-values give soft labels and the regret).

    Each record has ``round, beta, episodes, first_seed, last_seed, steps`` (new labeled
    states), ``states_visited``, ``labels_cumulative`` (expert labels so far, initial
    demonstrations included), ``dataset_size``, ``disagreement`` (fraction of the new states
    where the learner that drove this round -- None in a pure-expert round without learner --
    takes an action the expert does not rank first; an action equivalent to the expert's
    agrees, see :func:`~drive_il.algos.cloning.labels.disagrees`), ``regret`` (that learner's
    :func:`~drive_il.algos.cloning.labels.expert_regret` on those states; None also for an
    expert without Q-values), ``behavior_return, behavior_crash_rate`` (of the rollouts), the
    retrained learner's ``epochs, train_accuracy, val_accuracy``, ``eval_return,
    eval_crash_rate, eval_episodes`` (on the evaluation seeds) and the
    ``collect/train/eval/wall`` times in seconds.
    """
    from drive_il.data.rollout import collect, iter_episodes

    cfg.validate()
    schedule = cfg.schedule()
    t_start = time.perf_counter()
    first = episode_block(seed).start  # every seed below derives from it
    soft = cfg.label_temperature > 0
    # One planner query per state serves the label (soft, or hard: its argmax), the rollout's
    # expert action (greedy) and the disagreement (up to equivalent actions).
    labeler = soft_expert(expert, cfg.label_temperature) if soft else tie_labeler(expert)
    cache = ExpertCache(labeler)
    driver: Policy = Greedy(cache) if labeler is not expert else cache
    # The labels are softmax(Q / label_t) when the expert is a planner.
    label_t = cfg.label_temperature if soft else (1.0 if labeler is not expert else None)

    obs_parts: list[np.ndarray] = []
    label_parts: list[np.ndarray] = []
    group_parts: list[np.ndarray] = []
    n_groups = 0
    used: set[int] = set()
    learner: BCPolicy | None = None
    last: Fit | None = None
    labels_total = 0
    env_steps = 0
    if demos.trajectories:
        from drive_il.algos.cloning.arrays import demos_to_arrays

        obs0, acts0, groups0, _ = demos_to_arrays(demos.trajectories, obs_type=demos.obs_type)
        obs_parts.append(obs0)
        label_parts.append(np.eye(N_ACTIONS)[acts0] if soft else acts0)
        group_parts.append(groups0)
        n_groups = int(groups0.max()) + 1
        labels_total = len(acts0)
        used = {int(tr.seed) for tr in demos.trajectories}
        last = train_on_arrays(
            cfg.bc, obs0, acts0, seed=first, obs_type=demos.obs_type, groups=groups0, name=name
        )
        learner = last.policy

    selective = cfg.queries == "lane_changes"
    per_round = cfg.max_episodes_per_round if selective else cfg.episodes_per_round
    budget = cfg.episodes_per_round * episode_steps(demos.preset) if selective else 0
    all_seeds = training_seeds(seed, cfg.rounds * per_round, used)  # consumed in order
    next_seed = 0
    records: list[dict[str, Any]] = []
    rounds: Any = range(cfg.rounds)
    if progress:
        from tqdm import tqdm

        rounds = tqdm(rounds, desc=f"{name} {expert.name}", unit="round", leave=False)
    for r in rounds:
        t0 = time.perf_counter()
        if selective and learner is not None:
            beta = 0.0
            selector = SelectiveLabeler(cache, learner, cfg.query_share, budget, salt=first + r)
            eps = []
            for e in iter_episodes(
                learner,
                demos.preset,
                all_seeds[next_seed : next_seed + cfg.max_episodes_per_round],
                obs_type=demos.obs_type,
                labeler=selector,
            ):
                eps.append(e)
                if selector.remaining == 0:
                    break
        else:
            beta = float(schedule(r)) if learner is not None else 1.0
            mixture = BetaMixture(driver, learner, beta, name=f"{name}-mixture-r{r}")
            eps = collect(
                mixture,
                demos.preset,
                all_seeds[next_seed : next_seed + cfg.episodes_per_round],
                obs_type=demos.obs_type,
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
        visited = int(sum(len(e.trajectory) for e in eps))
        env_steps += visited
        t1 = time.perf_counter()
        if not label_parts:
            raise DriveILError("DAgger collected no states to learn from")
        last = train_on_arrays(
            cfg.bc,
            np.concatenate(obs_parts),
            np.concatenate(label_parts),
            seed=first + r + 1,
            obs_type=demos.obs_type,
            groups=np.concatenate(group_parts),
            init=learner if cfg.warm_start else None,
            name=name,
        )
        learner = last.policy
        t2 = time.perf_counter()
        ev_ret, ev_crash, t_eval = _eval(learner, cfg, demos, workers)
        rec = {
            "round": r,
            "beta": beta,
            "episodes": len(eps),
            "first_seed": int(eps[0].trajectory.seed),
            "last_seed": int(eps[-1].trajectory.seed),
            "steps": steps,
            "states_visited": visited,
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
    final = records[-1]
    return Result(
        algo=name,
        policy=learner,
        config=cfg,
        model=learner.payload(),
        train_time_s=time.perf_counter() - t_start,
        demos=len(demos),
        demo_steps=demos.steps,
        expert_labels=labels_total,
        env_steps=env_steps,
        stats={
            "rounds": len(records),
            "dataset_size": final["dataset_size"],
            "final_disagreement": final["disagreement"],
            "eval_return": final["eval_return"],
            "eval_crash_rate": final["eval_crash_rate"],
            "train_accuracy": final["train_accuracy"],
            "val_accuracy": final["val_accuracy"],
        },
        records=records,
    )
