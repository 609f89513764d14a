"""The configuration of GAIL and AIRL (:mod:`~drive_il.algos.reward.adversarial`): one frozen
dataclass for both variants and both generators, and the discriminator schedule each generator
reads. Its own module so that the generator and discriminator modules can name the config
without importing the learner that dispatches to them. Light: no torch, no simulator.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from drive_il.algos.base import at_least, check_finite_fields, in_range, require
from drive_il.algos.peers.config import Activation, check_activation
from drive_il.algos.peers.config import check_widths as check_layers
from drive_il.algos.reward.gcl import check_sampler, check_widths, sampler_config
from drive_il.algos.reward.trex import LEVELS
from drive_il.errors import one_of
from drive_il.planners.config import PlannerConfig, planner_field
from drive_il.seeds import DEMO_SEED_STRIDE

VARIANTS = ("gail", "airl")
GENERATORS = ("planner", "ppo")


@dataclasses.dataclass(frozen=True)
class DiscSchedule:
    """The discriminator's update in each round: ``steps`` Adam steps at ``lr``, each on
    ``batch_size`` demonstrated and as many generator transitions; ``batch_field`` names the
    config field ``batch_size`` comes from (for error messages)."""

    steps: int
    batch_size: int
    lr: float
    batch_field: str = "batch_size"


@dataclasses.dataclass(frozen=True)
class AdversarialConfig:
    """GAIL / AIRL hyperparameters (planner or PPO generator)."""

    variant: Literal["gail", "airl"] = "gail"
    """``gail``: ``D = sigmoid(d(phi))``; ``airl``: ``D = exp f / (exp f + pi)``."""
    generator: str = "planner"
    """The generator: ``planner`` (the planner driven by the discriminator's reward) or ``ppo``
    (PPO on the ``features`` observation trained on the discriminator's reward; the ``ppo_*``
    fields)."""
    iterations: int = 8
    """Planner generator: rounds of generator sampling and discriminator updates (the PPO
    generator's rounds come from ``env_step_budget``)."""
    samples: int = 6
    """Planner generator: episodes per round."""
    env_step_budget: int = 100_000
    """Generator environment steps at most. Planner: training stops after the round that reaches
    it. PPO: ``env_step_budget // (ppo_n_envs * ppo_n_steps)`` rounds (at least one rollout)."""
    disc_steps: int = 50
    """Planner generator: discriminator Adam steps per round."""
    batch_size: int = 128
    """Planner generator: demonstrated (and as many generator) transitions per discriminator
    step; the demonstrations must hold at least this many."""
    hidden_sizes: tuple[int, ...] = (32,)
    """Widths of the reward network's hidden layers (GAIL's ``d``, AIRL's ``g``; ReLU); none:
    linear."""
    shaping_hidden_sizes: tuple[int, ...] = (32,)
    """AIRL: widths of the shaping potential ``h``'s hidden layers (over the observation)."""
    lr: float = 3e-3
    """Planner generator: Adam learning rate of the discriminator."""
    weight_decay: float = 1e-4
    """Adam weight decay."""
    reward_bound: float = 0.0
    """Output bound B of ``d`` / ``g``: ``B tanh(raw / B)`` (0: unbounded; ``level`` needs 0)."""
    level: Literal["demo-min", "none"] = "demo-min"
    """The constant of the reward that drives the planner (see the module doc): ``demo-min``
    puts its smallest value over the demonstrated steps at 0."""
    sample_temperature: float = 1.0
    """Softmax temperature of the generator planner over its action values."""
    sample_soft_vi: bool = True
    """The generator's grid backup is soft at ``sample_temperature`` (AIRL's generator is the
    entropy-regularized optimum of ``f``)."""
    replay_iterations: int = 0
    """Generator rounds the discriminator trains on: the last N (0: all). AIRL's ``log pi`` is
    that of the policy that sampled, so it uses the current round only (``airl``'s default)."""
    planner: PlannerConfig = planner_field()
    """The planner the reward drives (greedy for the policy; softmax for sampling)."""
    ppo_n_envs: int = 4
    """PPO generator: environments of its ``DummyVecEnv`` (stepped in turn, one process)."""
    ppo_n_steps: int = 256
    """PPO generator: rollout steps per environment and round (a round is ``ppo_n_envs *
    ppo_n_steps`` environment steps, one PPO update and one discriminator update)."""
    ppo_batch_size: int = 64
    """PPO generator: PPO minibatch size."""
    ppo_epochs: int = 10
    """PPO generator: PPO's passes over each rollout."""
    ppo_lr: float = 3e-4
    """PPO generator: Adam learning rate of the actor-critic."""
    ppo_ent_coef: float = 0.01
    """PPO generator: PPO's entropy bonus, the weight ``lambda`` of GAIL's causal entropy
    ``lambda H(pi)`` (the ``airl`` learner's default is 0: its reward ``f - log pi`` carries its
    entropy term already)."""
    ppo_disc_steps: int = 4
    """PPO generator: discriminator Adam steps per round (the ``airl`` learner's default: 50)."""
    ppo_disc_batch_size: int = 256
    """PPO generator: demonstrated (and as many generator) transitions per discriminator step;
    the demonstrations must hold at least this many (the ``airl`` learner's default: 128)."""
    ppo_disc_lr: float = 1e-3
    """PPO generator: Adam learning rate of the discriminator (the ``airl`` learner's default:
    3e-3)."""
    ppo_gamma: float = 0.99
    """PPO generator: discount of PPO's returns and of AIRL's shaping ``gamma h(s') - h(s)``
    (the planner generator's is ``planner.gamma``)."""
    ppo_hidden_sizes: tuple[int, ...] = (256, 256)
    """PPO generator: widths of the actor's and the critic's hidden layers (our BC's)."""
    ppo_activation: Activation = "relu"
    """PPO generator: hidden activation, relu or tanh."""
    ppo_snapshot_every: int = 0
    """PPO generator: keep the actor-critic's weights after every N-th round (and the last) in
    the model file (``round_policies``, to score the policy against environment steps; 0:
    none)."""

    @classmethod
    def fast(cls) -> AdversarialConfig:
        """Tiny setting for tests (the PPO generator: 2 rounds of 2 x 16 steps with
        ``env_step_budget=64``)."""
        return cls(
            iterations=2,
            samples=2,
            disc_steps=3,
            batch_size=8,
            hidden_sizes=(8,),
            shaping_hidden_sizes=(8,),
            planner=PlannerConfig.tiny(),
            ppo_n_envs=2,
            ppo_n_steps=16,
            ppo_batch_size=16,
            ppo_epochs=2,
            ppo_hidden_sizes=(16,),
            ppo_disc_steps=3,
            ppo_disc_batch_size=8,
        )

    def discount(self) -> float:
        """AIRL's shaping discount: the generator's (``planner.gamma`` or ``ppo_gamma``)."""
        return float(self.ppo_gamma if self.generator == "ppo" else self.planner.gamma)

    def disc_schedule(self) -> DiscSchedule:
        """The generator's discriminator schedule: ``disc_steps``, ``batch_size``, ``lr`` with
        the planner, ``ppo_disc_steps``, ``ppo_disc_batch_size``, ``ppo_disc_lr`` with PPO."""
        if self.generator == "ppo":
            return DiscSchedule(
                self.ppo_disc_steps, self.ppo_disc_batch_size, self.ppo_disc_lr,
                batch_field="ppo_disc_batch_size",
            )  # fmt: skip
        return DiscSchedule(self.disc_steps, self.batch_size, self.lr)

    def rollout_steps(self) -> int:
        """Environment steps of one PPO generator round."""
        return int(self.ppo_n_envs) * int(self.ppo_n_steps)

    def sampler(self) -> PlannerConfig:
        """The generator planner."""
        return sampler_config(self.planner, self.sample_temperature, self.sample_soft_vi)

    def validate(self) -> None:
        check_finite_fields(self)
        one_of(self.variant, VARIANTS, "variant")
        one_of(self.generator, GENERATORS, "generator")
        require(
            self.env_step_budget >= 1,
            f"env_step_budget must be >= 1 environment step, got {self.env_step_budget}",
        )
        check_sampler(self)
        check_widths("hidden_sizes", self.hidden_sizes)
        check_widths("shaping_hidden_sizes", self.shaping_hidden_sizes)
        at_least(self, 1, "disc_steps", "batch_size")
        one_of(self.level, LEVELS, "level")
        require(
            self.level == "none" or self.reward_bound == 0,
            "level demo-min shifts an unbounded reward: set reward_bound 0 or level none",
        )
        at_least(self, 0, "replay_iterations")
        self.check_ppo()

    def check_ppo(self) -> None:
        """The PPO generator's fields (checked whatever the generator)."""
        at_least(
            self, 1, "ppo_n_envs", "ppo_n_steps", "ppo_epochs", "ppo_disc_steps",
            "ppo_disc_batch_size",
        )  # fmt: skip
        require(
            self.ppo_n_envs <= DEMO_SEED_STRIDE,
            f"ppo_n_envs must be <= {DEMO_SEED_STRIDE}, got {self.ppo_n_envs}",
        )
        rollout = self.rollout_steps()
        require(
            2 <= self.ppo_batch_size <= max(rollout, 2),
            f"ppo_batch_size must lie in 2 .. ppo_n_envs * ppo_n_steps = {rollout} (one "
            f"rollout), got {self.ppo_batch_size}",
        )
        for name in ("ppo_lr", "ppo_disc_lr"):
            require(getattr(self, name) > 0, f"{name} must be > 0, got {getattr(self, name)}")
        at_least(self, 0, "ppo_ent_coef")
        in_range("ppo_gamma", self.ppo_gamma, 0.0, 1.0, lo_open=True)
        check_layers("ppo_hidden_sizes", self.ppo_hidden_sizes)
        check_activation("ppo_activation", self.ppo_activation)
        at_least(self, 0, "ppo_snapshot_every")
        if self.generator == "ppo":
            require(
                self.env_step_budget >= rollout,
                f"env_step_budget must cover one PPO rollout of ppo_n_envs * ppo_n_steps = "
                f"{rollout} environment steps, got {self.env_step_budget}",
            )
