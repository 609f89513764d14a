"""The imitation library's own DAgger machinery (Ross, Gordon & Bagnell 2011; imitation 1.0.1)
with our planner expert.

A ``DAggerTrainer`` aggregates the rounds' demonstrations on disk in a temporary scratch folder,
warm-starts imitation's BC each round, and takes beta from imitation's ``LinearBetaSchedule`` /
``ExponentialBetaSchedule`` (the formulas of :mod:`drive_il.algos.cloning.labels`). Its
``InteractiveTrajectoryCollector`` steps a ``DummyVecEnv`` over one drive-il env; we hold a
reference to that env, so the planner expert labels every step from the live simulator state (a
plain callable or an SB3 policy could not see it). The collector executes the expert's action
with probability beta and the learner's sampled action otherwise, and saves the expert's labels.
Each episode is reset with an explicit training seed (the same seeds
:mod:`drive_il.algos.cloning.dagger` uses, in training seed ``seed``'s block) instead of
imitation's unseeded auto-resets. ``SimpleDAggerTrainer`` is not used: its rollouts auto-reset
without seeds and its expert must be an SB3 policy with an ``observation_space``.

Seeds: ``first``, the first episode seed of training seed ``seed``'s block, seeds torch, the
trainer's generator and the imitation BC's (and ``first + i`` the saving of initial
demonstration ``i``), as our DAgger does.
"""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from drive_il.algos.base import Demos, Result, check_finite_fields
from drive_il.algos.cloning.dagger import RECORDS_COLUMNS as RECORDS_COLUMNS
from drive_il.algos.cloning.dagger import RECORDS_TABLE as RECORDS_TABLE
from drive_il.algos.cloning.dagger import bench_curves as bench_curves
from drive_il.algos.cloning.dagger import for_budget as for_budget
from drive_il.algos.cloning.labels import BetaKind, check_round_fields, queried_expert
from drive_il.algos.peers.bc import load_policy as load_policy
from drive_il.algos.peers.config import ImitationBCConfig
from drive_il.types import Policy

if TYPE_CHECKING:
    from drive_il.algos.peers.common import ImitationPolicy


@dataclasses.dataclass(frozen=True)
class ImitationDAggerConfig:
    """imitation's DAgger settings (those of :class:`drive_il.algos.cloning.dagger.DAggerConfig`
    that imitation has)."""

    rounds: int = 10
    """Aggregation rounds (round 0 rolls out the expert alone)."""
    episodes_per_round: int = 10
    """Expert-labeled episodes collected per round."""
    beta: BetaKind = "linear"
    """Beta schedule: linear (beta_i = max(0, 1 - i/N)) or exponential (beta_i = p^i)."""
    beta_rampdown: int = 5
    """N of the linear schedule: rounds until beta reaches 0."""
    beta_decay: float = 0.5
    """p of the exponential schedule (imitation needs p > 0)."""
    bc: ImitationBCConfig = dataclasses.field(
        default_factory=lambda: ImitationBCConfig(n_epochs=10)
    )
    """imitation BC settings; ``n_epochs`` is per round (warm-started)."""
    eval_episodes: int = 0
    """Evaluation episodes per round (evaluation seeds; 0: none, the peer is compared on its
    final policy)."""

    @classmethod
    def fast(cls) -> ImitationDAggerConfig:
        """Tiny preset for tests."""
        return cls(
            rounds=2,
            episodes_per_round=2,
            beta_rampdown=2,
            bc=ImitationBCConfig.fast(),
            eval_episodes=2,
        )

    def validate(self) -> None:
        check_finite_fields(self)
        check_round_fields(self, self.rounds * self.episodes_per_round, positive_decay=True)
        self.bc.validate()


def train(
    cfg: ImitationDAggerConfig,
    demos: Demos,
    *,
    seed: int,
    progress: bool = False,
    workers: int = 1,
) -> Result:
    """imitation's DAgger with ``demos.expert`` labeling (see :func:`train_with_expert`)."""
    cfg.validate()
    expert = queried_expert(demos, "imitation-dagger")
    return train_with_expert(cfg, demos, expert, seed=seed, progress=progress, workers=workers)


def train_with_expert(
    cfg: ImitationDAggerConfig,
    demos: Demos,
    expert: Policy,
    *,
    seed: int,
    progress: bool = False,
    workers: int = 1,
) -> Result:
    """imitation's DAgger with the policy ``expert`` labeling (see the module docstring).

    Records have the keys of :func:`drive_il.algos.cloning.dagger.train_with_expert`'s records
    that apply. ``workers`` parallelizes the per-round evaluation only; collection is sequential
    (one env).
    """
    import tempfile

    import torch
    from imitation.algorithms import dagger as imitation_dagger

    from drive_il.algos.base import config_dict
    from drive_il.algos.cloning.arrays import OBS_SHAPES, demos_to_arrays
    from drive_il.algos.cloning.labels import (
        disagreement,
        expert_regret,
        tie_labeler,
        training_seeds,
    )
    from drive_il.algos.peers.common import (
        ImitationPolicy,
        fit_stats,
        flat_trajectories,
        make_bc,
        make_venv,
        quiet,
        quiet_logger,
    )
    from drive_il.eval import evaluate
    from drive_il.planners.config import q_to_probs
    from drive_il.seeds import EVAL_SEED_BASE, episode_block

    cfg.validate()
    t_start = time.perf_counter()
    first = episode_block(seed).start
    labeler = tie_labeler(expert)  # its argmax labels; its ties show equivalent actions
    used: set[int] = set()
    n_initial = 0
    agg_obs: list[np.ndarray] = []
    agg_lab: list[np.ndarray] = []
    initial = demos.trajectories
    if initial:
        obs0, acts0, _, _ = demos_to_arrays(initial, obs_type=demos.obs_type)
        agg_obs.append(obs0.reshape(len(obs0), -1))
        agg_lab.append(acts0)
        n_initial = len(obs0)
        used = {int(tr.seed) for tr in initial}
    all_seeds = training_seeds(seed, cfg.rounds * cfg.episodes_per_round, used)
    schedule: Any = (
        imitation_dagger.LinearBetaSchedule(cfg.beta_rampdown)
        if cfg.beta == "linear"
        else imitation_dagger.ExponentialBetaSchedule(cfg.beta_decay)
    )
    venv, live = make_venv(demos.preset, demos.obs_type)
    meta: dict[str, Any] = {
        "obs_type": demos.obs_type,
        "obs_shape": OBS_SHAPES[demos.obs_type],
        "hidden_sizes": cfg.bc.hidden_sizes,
        "activation": cfg.bc.activation,
        "name": "imitation-dagger",
        "config": config_dict(cfg),
    }
    records: list[dict[str, Any]] = []
    labels_total = n_initial
    dataset_size = n_initial
    env_steps = 0
    rounds: Any = range(cfg.rounds)
    if progress:
        from tqdm import tqdm

        rounds = tqdm(rounds, desc=f"imitation-dagger {expert.name}", unit="round", leave=False)
    try:
        with (
            tempfile.TemporaryDirectory(prefix="drive-il-imitation-dagger-") as scratch,
            torch.random.fork_rng(devices=[]),
            quiet(),
        ):
            torch.manual_seed(first)
            bc_trainer = make_bc(cfg.bc, venv.observation_space, cfg.bc.batch_size, first)
            trainer = imitation_dagger.DAggerTrainer(
                venv=venv,
                scratch_dir=scratch,
                rng=np.random.default_rng(first),
                beta_schedule=schedule,
                bc_trainer=bc_trainer,
                custom_logger=quiet_logger(),
            )
            if initial:
                from drive_il.data import to_imitation

                round0 = trainer._demo_dir_path_for_round(0)
                for i, traj in enumerate(to_imitation(flat_trajectories(initial))):
                    imitation_dagger._save_dagger_demo(
                        traj, i, round0, np.random.default_rng(first + i), prefix="initial_data"
                    )
            for r in rounds:
                t0 = time.perf_counter()
                collector = trainer.create_trajectory_collector()
                beta = float(collector.beta)
                seeds = all_seeds[r * cfg.episodes_per_round : (r + 1) * cfg.episodes_per_round]
                obs_l, lab_l, dist_l, rets, crashes = [], [], [], [], []
                for s in seeds:
                    collector.seed(s)  # the env's next reset seed and the beta coin's generator
                    obs: Any = collector.reset()
                    done, ret, crashed = False, 0.0, False
                    while not done:
                        p = np.asarray(labeler.action_probs(obs[0], live), np.float64)
                        a = int(q_to_probs(p, 0.0).argmax())  # the greedy expert's action
                        obs_l.append(np.asarray(obs[0], np.float32))
                        lab_l.append(a)
                        dist_l.append(p)
                        obs, rews, dones, infos = collector.step(np.array([a]))
                        done = bool(dones[0])
                        ret += float(rews[0])
                        crashed = bool(infos[0].get("crashed", False))
                    rets.append(ret)
                    crashes.append(crashed)
                obs_new = np.stack(obs_l)
                lab_new = np.asarray(lab_l, np.int64)
                dis = reg = None
                if r > 0:
                    cur = ImitationPolicy(trainer.policy, **meta)
                    dist_new = np.stack(dist_l)
                    dis = disagreement(cur, obs_new, dist_new)
                    if labeler is not expert:  # softmax(Q / 1) labels of a planner
                        reg = expert_regret(cur, obs_new, dist_new, 1.0)
                labels_total += len(lab_new)
                dataset_size += len(lab_new)
                env_steps += len(lab_new)
                agg_obs.append(obs_new)
                agg_lab.append(lab_new)
                t1 = time.perf_counter()
                # imitation drops incomplete batches and needs one full batch: cap the batch
                # size by the aggregated dataset (only matters for tiny test runs)
                bc_trainer.batch_size = bc_trainer.minibatch_size = min(
                    cfg.bc.batch_size, dataset_size
                )
                try:
                    trainer.extend_and_update(
                        {
                            "n_epochs": cfg.bc.n_epochs,
                            "progress_bar": False,
                            "log_rollouts_venv": None,
                        }
                    )
                except ValueError as e:  # e.g. fewer transitions than one batch
                    from drive_il.errors import DriveILError

                    raise DriveILError(f"imitation DAgger round {r}: {e}") from None
                t2 = time.perf_counter()
                snap = ImitationPolicy.snapshot(trainer.policy, **meta)
                fit_loss, fit_acc = fit_stats(
                    snap, np.concatenate(agg_obs), np.concatenate(agg_lab)
                )
                ev_ret = ev_crash = None
                t_eval = 0.0
                if cfg.eval_episodes:
                    df = evaluate(
                        snap,
                        demos.preset,
                        cfg.eval_episodes,
                        EVAL_SEED_BASE,
                        obs_type=demos.obs_type,
                        workers=workers,
                    )
                    ev_ret, ev_crash = float(df["return"].mean()), float(df["crashed"].mean())
                    t_eval = time.perf_counter() - t2
                records.append(
                    {
                        "round": r,
                        "beta": beta,
                        "episodes": len(seeds),
                        "first_seed": seeds[0],
                        "last_seed": seeds[-1],
                        "steps": int(len(lab_new)),
                        "labels_cumulative": int(labels_total),
                        "dataset_size": int(dataset_size),
                        "disagreement": dis,
                        "regret": reg,
                        "behavior_return": float(np.mean(rets)),
                        "behavior_crash_rate": float(np.mean(crashes)),
                        "epochs": cfg.bc.n_epochs,
                        "train_accuracy": fit_acc,
                        "train_loss": fit_loss,
                        "val_accuracy": None,
                        "eval_return": ev_ret,
                        "eval_crash_rate": ev_crash,
                        "eval_episodes": cfg.eval_episodes,
                        "collect_time_s": t1 - t0,
                        "train_time_s": t2 - t1,
                        "eval_time_s": t_eval,
                        "wall_time_s": time.perf_counter() - t0,
                    }
                )
                if progress and hasattr(rounds, "set_postfix"):
                    rounds.set_postfix(labels=labels_total, ret=ev_ret)
            final: ImitationPolicy = ImitationPolicy.snapshot(trainer.policy, **meta)
    finally:
        venv.close()
    final.history = {"epochs": cfg.bc.n_epochs * cfg.rounds, "n_train": dataset_size}
    last = records[-1]
    return Result(
        algo="imitation-dagger",
        policy=final,
        config=cfg,
        model=final.payload(),
        train_time_s=time.perf_counter() - t_start,
        demos=len(demos),
        demo_steps=demos.steps,
        expert_labels=labels_total,
        env_steps=env_steps,
        stats={
            "rounds": len(records),
            "epochs_per_round": last["epochs"],
            "dataset_size": last["dataset_size"],
            "final_disagreement": last["disagreement"],
            "eval_return": last["eval_return"],
            "eval_crash_rate": last["eval_crash_rate"],
            "train_accuracy": last["train_accuracy"],
        },
        records=records,
    )
