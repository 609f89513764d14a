"""The imitation library's AIRL (Fu, Luo & Levine 2018; imitation 1.0.1) with an SB3 PPO generator,
on our demonstrations: the discriminator ``D = exp f / (exp f + pi)`` with ``f(s, a, s') = g(s,
a) + gamma h(s') - h(s)`` (imitation's ``BasicShapedRewardNet``, its discount the generator's),
otherwise set up as :mod:`~drive_il.algos.peers.gail` (its config, the same demonstrations,
observation, generator, environment-step budget and seeding). Episodes end early on crashes, so
variable-horizon episodes are allowed (imitation warns that this biases adversarial training: an
episode that ends early carries no reward after its end, so the sign of the learned reward
decides whether ending it pays).
"""

from __future__ import annotations

from drive_il.algos.base import Demos, Result
from drive_il.algos.peers.bc import load_policy as load_policy
from drive_il.algos.peers.gail import ImitationGAILConfig as ImitationGAILConfig
from drive_il.algos.peers.gail import train_peer


def train(
    cfg: ImitationGAILConfig, demos: Demos, *, seed: int, progress: bool = False, workers: int = 1
) -> Result:
    """imitation's ``AIRL`` on ``demos`` (``features`` observations), seeded as imitation-gail."""
    return train_peer(cfg, demos, seed=seed, progress=progress, name="imitation-airl")
