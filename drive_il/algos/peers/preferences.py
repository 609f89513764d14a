"""The imitation library's preference comparisons (``imitation.algorithms.preference_comparisons``,
imitation 1.0.1) as the peer of T-REX: the same ranked demonstrations, the same per-step
features, the same number of comparisons, and the reward it learns driving the same planner, so
that the comparison is of the reward learning alone.

The offline, T-REX-like case: a ``TrajectoryDataset`` of the demonstrations (their true
environment rewards attached; repeated, since imitation draws each trajectory at most once per
round) is the trajectory generator, ``RandomFragmenter`` cuts fragment
pairs, ``SyntheticGatherer`` answers from the true returns of the fragments (Bradley-Terry with
its ``temperature``, sampled), and ``BasicRewardTrainer`` fits a ``BasicRewardNet`` on the state
(our per-step features ``phi_t`` as the observation) with the cross-entropy loss, over
``iterations`` rounds of imitation's hyperbolic query schedule.

Variable horizons: a crash ends a demonstration early, so episodes differ in length; imitation
needs ``allow_variable_horizon=True`` and warns that the episode's length can then leak
information about the reward. Its fragments are windows inside a trajectory (a trajectory
shorter than ``fragment_length`` is skipped by its fragmenter), as T-REX's snippets are here.

The reward is then levelled as T-REX's (``demo-min``: its smallest value over the demonstrated
steps is 0; the planner values the end of an episode at 0) and drives the planner.
"""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from drive_il.algos.base import Demos, Result, at_least, check_finite_fields, require
from drive_il.planners.config import PlannerConfig, planner_field

if TYPE_CHECKING:
    from drive_il.algos.reward.model import LearnedReward
    from drive_il.planners.ttc_vi import TTCPlanner

NAME = "imitation-preferences"


@dataclasses.dataclass(frozen=True)
class ImitationPreferencesConfig:
    """imitation's preference-comparison hyperparameters (its defaults where it has them)."""

    comparisons: int = 2000
    """Fragment pairs compared in all (T-REX's default: 2000 snippet pairs a member)."""
    iterations: int = 5
    """Rounds of imitation's query schedule (it front-loads ``initial_comparison_frac``)."""
    fragment_length: int = 15
    """Steps per fragment (T-REX's snippet length)."""
    hidden_sizes: tuple[int, ...] = ()
    """Widths of the reward net's hidden layers; none: linear, as T-REX's default."""
    lr: float = 1e-3
    """The reward trainer's Adam learning rate (imitation's default)."""
    epochs: int = 3
    """Reward-training epochs per round (the first round multiplies them by
    ``initial_epoch_multiplier``)."""
    initial_epoch_multiplier: float = 20.0
    """imitation's longer first fit (its default is 200, meant for online RL runs)."""
    gatherer_temperature: float = 1.0
    """The synthetic labeler's Bradley-Terry temperature (imitation's default)."""
    planner: PlannerConfig = planner_field()
    """The planner the learned reward drives (T-REX's)."""

    @classmethod
    def fast(cls) -> ImitationPreferencesConfig:
        """Tiny setting for tests."""
        return cls(
            comparisons=20,
            iterations=2,
            fragment_length=2,
            epochs=1,
            initial_epoch_multiplier=2.0,
            planner=PlannerConfig.tiny(),
        )

    def validate(self) -> None:
        check_finite_fields(self)
        at_least(self, 2, "comparisons")
        at_least(self, 1, "iterations", "fragment_length")
        require(
            all(int(h) >= 1 for h in self.hidden_sizes),
            f"hidden_sizes must be positive widths, got {self.hidden_sizes}",
        )
        require(self.lr > 0, f"lr must be > 0, got {self.lr}")
        at_least(self, 1, "epochs", "initial_epoch_multiplier")
        require(
            self.gatherer_temperature > 0,
            f"gatherer_temperature must be > 0, got {self.gatherer_temperature}",
        )
        self.planner.validate()


def check_demos(cfg: ImitationPreferencesConfig, demos: Demos) -> None:
    """Two demonstrations or more, one of them at least ``fragment_length`` steps long."""
    from drive_il.algos.reward.ranking import check_snippet_length

    demos.require(2, NAME)
    check_snippet_length(cfg.fragment_length, [len(tr) for tr in demos.trajectories])


def _imitation_trajectories(demos: Demos) -> list[Any]:
    """The demonstrations as imitation's ``TrajectoryWithRew`` with the features as the state
    (``phi_t`` for t < T; the last step's features repeated as the final observation)."""
    from imitation.data.types import TrajectoryWithRew

    out = []
    for tr in demos.trajectories:
        phi = np.asarray(tr.features, dtype=np.float32)
        out.append(
            TrajectoryWithRew(
                obs=np.concatenate([phi, phi[-1:]]),
                acts=np.asarray(tr.acts),
                infos=None,
                terminal=True,
                rews=np.asarray(tr.rews, dtype=np.float32),
            )
        )
    return out


def to_learned_reward(net: Any, n_features: int) -> LearnedReward:
    """imitation's ``BasicRewardNet`` (an MLP of Linear and ReLU layers over the state) as
    numpy :class:`~drive_il.algos.reward.model.LearnedReward`, the planner's reward form."""
    from torch import nn

    from drive_il.algos.reward.model import LearnedReward
    from drive_il.errors import DriveILError

    layers = []
    for m in net.mlp.modules():
        if isinstance(m, nn.Linear):
            w = m.weight.detach().double().numpy().T
            layers.append((w, m.bias.detach().double().numpy()))
        elif isinstance(m, (nn.Sequential, nn.ReLU)) or type(m).__name__ == "SqueezeLayer":
            continue
        else:
            raise DriveILError(f"{NAME}: unexpected layer {type(m).__name__} in the reward net")
    return LearnedReward(np.zeros(n_features), np.ones(n_features), 0.0, layers)


def train(
    cfg: ImitationPreferencesConfig,
    demos: Demos,
    *,
    seed: int,
    progress: bool = False,
    workers: int = 1,
) -> Result:
    """imitation's preference comparisons on ``demos`` (see the module doc)."""
    import contextlib
    import functools
    import io
    import tempfile
    from unittest import mock

    import gymnasium as gym
    import torch
    from imitation.algorithms import preference_comparisons as pc
    from imitation.rewards.reward_nets import BasicRewardNet

    from drive_il.algos.peers.common import quiet, quiet_logger
    from drive_il.algos.reward.model import mean_reward, reward_state
    from drive_il.algos.reward.planner_policy import planner_policy
    from drive_il.checkpoints import plain
    from drive_il.ope.ranking import spearman
    from drive_il.spaces import N_ACTIONS, N_FEATURES

    cfg.validate()
    t0 = time.perf_counter()
    check_demos(cfg, demos)
    rng = np.random.default_rng([seed, 11])
    with (
        tempfile.TemporaryDirectory(prefix="drive-il-prefs-") as tmp,
        torch.random.fork_rng(devices=[]),
        quiet(),
        contextlib.redirect_stdout(io.StringIO()),
        # its reward trainer draws a progress bar on stderr every round, with no option to
        # turn it off: shown only with progress on
        mock.patch.object(pc, "tqdm", functools.partial(pc.tqdm, disable=not progress)),
    ):
        log = quiet_logger(tmp)  # its per-round means need a folder (left empty)
        torch.manual_seed(seed)
        net = BasicRewardNet(
            gym.spaces.Box(-np.inf, np.inf, shape=(N_FEATURES,), dtype=np.float32),
            gym.spaces.Discrete(N_ACTIONS),
            use_state=True,
            use_action=False,
            use_next_state=False,
            use_done=False,
            hid_sizes=tuple(int(h) for h in cfg.hidden_sizes),
        )
        trainer = pc.BasicRewardTrainer(
            pc.PreferenceModel(net),
            pc.CrossEntropyRewardLoss(),
            rng,
            epochs=cfg.epochs,
            lr=cfg.lr,
            custom_logger=log,
        )
        steps = sum(len(tr) for tr in demos.trajectories)
        # imitation's dataset hands out each trajectory at most once a round, and a round asks
        # for 2 x pairs x fragment_length transitions: the demonstrations repeated as often as
        # the largest round needs (fragments are then windows drawn with replacement, as
        # T-REX's snippets are).
        repeat = 1 + (2 * cfg.comparisons * cfg.fragment_length) // max(steps, 1)
        algo = pc.PreferenceComparisons(
            pc.TrajectoryDataset(_imitation_trajectories(demos) * repeat, rng, custom_logger=log),
            net,
            num_iterations=cfg.iterations,
            fragmenter=pc.RandomFragmenter(rng, custom_logger=log),
            preference_gatherer=pc.SyntheticGatherer(
                temperature=cfg.gatherer_temperature, rng=rng, custom_logger=log
            ),
            reward_trainer=trainer,
            fragment_length=cfg.fragment_length,
            initial_epoch_multiplier=cfg.initial_epoch_multiplier,
            allow_variable_horizon=True,
            custom_logger=log,
        )
        metrics = algo.train(total_timesteps=steps, total_comparisons=cfg.comparisons)
    raw = to_learned_reward(net, N_FEATURES)
    feats = [np.asarray(tr.features, dtype=np.float64) for tr in demos.trajectories]
    offset = -float(min(raw(f).min() for f in feats))
    reward = mean_reward([raw], offset)
    returns = np.array([float(tr.ret) for tr in demos.trajectories])
    pred = np.array([float(reward(f).sum()) for f in feats])
    stats = {
        "comparisons": cfg.comparisons,
        "reward_accuracy": float(metrics.get("reward_accuracy", float("nan"))),
        "reward_loss": float(metrics.get("reward_loss", float("nan"))),
        "spearman_demos": float(spearman(pred, returns)),
        "reward_offset": offset,
    }
    return Result(
        algo=NAME,
        policy=planner_policy(reward, cfg.planner, NAME),
        config=cfg,
        model={
            "reward": reward_state(reward),
            "offset": offset,
            "planner": plain(dataclasses.asdict(cfg.planner)),
        },
        train_time_s=time.perf_counter() - t0,
        demos=len(demos),
        demo_steps=demos.steps,
        expert_labels=demos.steps,
        stats=plain(stats),
        records=[
            {"trajectory": i, "true_return": float(r), "predicted_return": float(p)}
            for i, (r, p) in enumerate(zip(returns, pred))
        ],
    )


def load_policy(model: dict[str, Any], name: str) -> TTCPlanner:
    """The planner with the saved reward."""
    from drive_il.algos.reward.trex import load_policy as trex_policy

    return trex_policy(model, name)
