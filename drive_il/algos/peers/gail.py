"""The imitation library's GAIL (Ho & Ermon 2016; imitation 1.0.1) with an SB3 PPO generator, on
our demonstrations.

A discriminator ``D(s, a)`` (imitation's ``BasicRewardNet`` with a running input normalization)
is trained to tell the generator's transitions from the expert's, and the generator is trained
by PPO on the reward ``-log(1 - D(s, a))``:

    min_pi max_D  E_pi[log D(s, a)] + E_expert[log(1 - D(s, a))] - lambda H(pi).

The generator's actor has our BC's architecture; episodes end early on crashes, so
variable-horizon episodes are allowed. GAIL needs on the order of 10^5 environment steps: the
benchmark runs it in the ``full`` sweep only.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

from drive_il.algos.base import Demos, Result, at_least, check_finite_fields, require
from drive_il.algos.peers.bc import load_policy as load_policy
from drive_il.algos.peers.config import Activation, check_activation, check_widths
from drive_il.seeds import DEMO_SEED_STRIDE


@dataclasses.dataclass(frozen=True)
class ImitationGAILConfig:
    """imitation's GAIL (Ho & Ermon 2016) with an SB3 PPO generator."""

    total_timesteps: int = 200_000
    """Generator environment steps in all (GAIL needs many: sized for the ``full`` sweep)."""
    n_envs: int = 4
    """Environments of the generator's ``DummyVecEnv`` (stepped in turn, one process)."""
    ppo_n_steps: int = 256
    """PPO rollout length per environment and update."""
    ppo_batch_size: int = 64
    """PPO minibatch size."""
    ppo_lr: float = 3e-4
    """PPO learning rate."""
    ppo_ent_coef: float = 0.01
    """PPO entropy bonus."""
    demo_batch_size: int = 256
    """Expert transitions per discriminator update."""
    n_disc_updates_per_round: int = 4
    """Discriminator updates per generator rollout."""
    hidden_sizes: tuple[int, ...] = (256, 256)
    """Policy and value network widths (the same as our BC's)."""
    activation: Activation = "relu"
    """Hidden activation: relu or tanh."""
    ppo_snapshot_every: int = 0
    """Keep the generator's actor-critic weights after every N-th round (a round is ``n_envs *
    ppo_n_steps`` environment steps) and the last in the model file (``round_policies``, as our
    PPO generator's, to score the policy against environment steps; 0: none)."""

    @classmethod
    def fast(cls) -> ImitationGAILConfig:
        """Tiny preset for tests."""
        return cls(
            total_timesteps=128,
            n_envs=2,
            ppo_n_steps=32,
            ppo_batch_size=32,
            demo_batch_size=16,
            n_disc_updates_per_round=1,
            hidden_sizes=(16,),
        )

    def validate(self) -> None:
        check_finite_fields(self)
        at_least(
            self, 1, "total_timesteps", "n_envs", "ppo_n_steps", "ppo_batch_size",
            "demo_batch_size", "n_disc_updates_per_round",
        )  # fmt: skip
        require(
            self.n_envs <= DEMO_SEED_STRIDE,
            f"n_envs must be <= {DEMO_SEED_STRIDE} (the episode seeds of a training seed), "
            f"got {self.n_envs}",
        )
        at_least(self, 0, "ppo_snapshot_every")
        require(self.ppo_lr > 0, f"ppo_lr must be > 0, got {self.ppo_lr}")
        at_least(self, 0, "ppo_ent_coef")
        check_widths("hidden_sizes", self.hidden_sizes)
        check_activation("activation", self.activation)


def train(
    cfg: ImitationGAILConfig, demos: Demos, *, seed: int, progress: bool = False, workers: int = 1
) -> Result:
    """imitation's ``GAIL`` on ``demos`` (``features`` observations). The generator's
    environments are seeded ``first, first + 1, ...`` at their first reset (``first``: the first
    episode seed of training seed ``seed``'s block, which also seeds torch and PPO) and continue
    their own random streams afterwards."""
    return train_peer(cfg, demos, seed=seed, progress=progress, name="imitation-gail")


def train_peer(
    cfg: ImitationGAILConfig, demos: Demos, *, seed: int, progress: bool, name: str
) -> Result:
    """imitation's adversarial trainer ``name`` (``imitation-gail``: ``GAIL`` with a
    ``BasicRewardNet``; ``imitation-airl``: ``AIRL`` with a ``BasicShapedRewardNet``, its
    shaping discount the generator's) on ``demos``, seeded as :func:`train` says."""
    import contextlib
    import io
    import sys
    import tempfile

    from imitation.algorithms.adversarial.airl import AIRL
    from imitation.algorithms.adversarial.gail import GAIL
    from imitation.rewards.reward_nets import BasicRewardNet, BasicShapedRewardNet
    from imitation.util.networks import RunningNorm

    from drive_il.algos.base import config_dict
    from drive_il.algos.cloning.arrays import OBS_SHAPES, demos_to_arrays
    from drive_il.algos.cloning.labels import training_seeds
    from drive_il.algos.peers.common import (
        ImitationPolicy,
        demos_result,
        flat_trajectories,
        generator_venv,
        keep_round,
        ppo_learner,
        quiet,
        quiet_logger,
        round_snapshot,
        seeded_globals,
    )
    from drive_il.data import to_imitation

    cfg.validate()
    demos.require(1, name)
    require(
        demos.obs_type == "features",
        f"{name} is wired for the 'features' observation only, not {demos.obs_type!r}",
    )
    obs, _, _, kind = demos_to_arrays(demos.trajectories, obs_type=demos.obs_type)
    require(
        len(obs) >= cfg.demo_batch_size,
        f"{name} needs at least demo_batch_size={cfg.demo_batch_size} demonstrated transitions, "
        f"got {len(obs)}",
    )
    first = training_seeds(seed, cfg.n_envs)[0]
    preset, obs_type = demos.preset, demos.obs_type
    t0 = time.perf_counter()
    with (
        tempfile.TemporaryDirectory(prefix="drive-il-gail-") as scratch,
        seeded_globals(first),
        quiet(),
    ):
        venv = generator_venv(preset, obs_type, cfg.n_envs, first)
        learner = ppo_learner(
            venv,
            n_steps=cfg.ppo_n_steps,
            batch_size=cfg.ppo_batch_size,
            lr=cfg.ppo_lr,
            ent_coef=cfg.ppo_ent_coef,
            hidden_sizes=cfg.hidden_sizes,
            activation=cfg.activation,
            seed=first,
        )
        if name == "imitation-airl":
            trainer_cls: Any = AIRL
            reward_net: Any = BasicShapedRewardNet(
                venv.observation_space,
                venv.action_space,
                normalize_input_layer=RunningNorm,
                discount_factor=float(learner.gamma),
            )
        else:
            trainer_cls = GAIL
            reward_net = BasicRewardNet(
                venv.observation_space, venv.action_space, normalize_input_layer=RunningNorm
            )
        trainer = trainer_cls(
            demonstrations=to_imitation(flat_trajectories(demos.trajectories)),
            demo_batch_size=cfg.demo_batch_size,
            gen_replay_buffer_capacity=cfg.ppo_n_steps * cfg.n_envs,
            n_disc_updates_per_round=cfg.n_disc_updates_per_round,
            venv=venv,
            gen_algo=learner,
            reward_net=reward_net,
            allow_variable_horizon=True,
            log_dir=scratch,
            custom_logger=quiet_logger(scratch),
        )
        rounds = cfg.total_timesteps // trainer.gen_train_timesteps
        snapshots: list[dict[str, Any]] = []

        def after_round(index: int) -> None:
            if keep_round(cfg.ppo_snapshot_every, index, rounds):
                snapshots.append(round_snapshot(learner.policy, index + 1, learner.num_timesteps))

        with contextlib.redirect_stderr(sys.stderr if progress else io.StringIO()):
            trainer.train(cfg.total_timesteps, callback=after_round)  # its bar writes to stderr
        venv.close()
    wall = time.perf_counter() - t0
    steps = int(learner.num_timesteps)
    hist: dict[str, Any] = {"total_timesteps": steps, "wall_time_s": wall}
    policy = ImitationPolicy.snapshot(
        learner.policy,
        obs_type=kind,
        obs_shape=OBS_SHAPES[kind],
        hidden_sizes=cfg.hidden_sizes,
        activation=cfg.activation,
        name=name,
        config=config_dict(cfg),
        history=hist,
    )
    stats = {"total_timesteps": steps}
    result = demos_result(name, policy, cfg, demos, wall, stats, env_steps=steps)
    if snapshots:
        result.model["round_policies"] = snapshots
    return result
