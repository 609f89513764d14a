"""The PPO generator of our GAIL and AIRL (``AdversarialConfig.generator="ppo"``): the papers'
model-free form (Ho & Ermon 2016, algorithm 1 with TRPO; Fu, Luo & Levine 2018, algorithm 1),
here with PPO's clipped surrogate (Schulman et al. 2017; stable-baselines3) as the policy step.

The policy ``pi_theta(a | s)`` is an SB3 actor-critic over the ``features`` observation (the
imitation peers' construction, :mod:`~drive_il.algos.peers.common`: the same environments,
seeding and architecture). Each round it acts for ``ppo_n_steps`` steps in each of
``ppo_n_envs`` environments, and every step ``(s, a, s')`` is rewarded by the discriminator as it
stands, its logit plus the level offset ``c`` (:meth:`~drive_il.algos.reward.discriminator.
Discriminator.offset`):

* GAIL: ``r = log D - log(1 - D) + c = d(phi(s, a)) + c``;
* AIRL: ``r = log D - log(1 - D) + c = g(phi(s, a)) + c + gamma (1 - done) h(s') - h(s) -
  log pi_theta(a | s)``, ``log pi_theta`` the probability PPO sampled the action with.

PPO then updates on the rollout (returns and GAE at ``ppo_gamma``; an episode cut by the time
limit is bootstrapped from the critic, a crash ends it with nothing after), and the
discriminator takes ``disc_steps`` steps on the round's transitions against the demonstrated
ones, AIRL's ``log pi`` at the demonstrated states being that of the policy that sampled the
round. ``phi(s, a)`` of a generator step is read off the simulator after the step
(:func:`~drive_il.data.rollout.step_with_features`), as for every recorded trajectory.

Seeding: the discriminator from the training seed (as with the planner generator); the
environments from the rollout seeds of the training seed (env ``i``'s first reset at the
``i``-th of :func:`~drive_il.algos.reward.gcl.sample_seeds`' first round, then its own random
stream), PPO and the global generators it uses from the first of them, all restored afterwards
(:func:`~drive_il.algos.peers.common.seeded_globals`).

Heavy (torch, stable-baselines3, the simulator): imported when the PPO generator trains.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from stable_baselines3.common.vec_env import VecEnvWrapper

from drive_il.algos.base import Demos, Result
from drive_il.algos.reward.discriminator import (
    Discriminator,
    Transitions,
    announce,
    discriminator,
    replay_pool,
)
from drive_il.algos.reward.gcl import sample_seeds
from drive_il.spaces import collided

if TYPE_CHECKING:
    from drive_il.algos.reward.adversarial_config import AdversarialConfig


def phi_info(env: Any) -> Any:
    """``env`` with each step's features phi(s, a) in ``info["phi"]``
    (:func:`~drive_il.data.rollout.step_with_features`)."""
    import gymnasium as gym

    from drive_il.data.rollout import step_with_features

    class PhiInfo(gym.Wrapper):
        def step(self, action: Any) -> Any:
            obs, r, terminated, truncated, info, phi = step_with_features(self.env, int(action))
            return obs, r, terminated, truncated, {**info, "phi": phi}

    return PhiInfo(env)


def log_probs(policy: Any, obs: Any, acts: Any) -> torch.Tensor:
    """``log pi(a | s)`` of the SB3 policy at flat observations ``obs`` (n, d), float32 (n,)."""
    x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
    a = torch.as_tensor(np.asarray(acts, dtype=np.int64))
    with torch.no_grad():
        return policy.get_distribution(x).log_prob(a).float()


class DiscriminatorReward(VecEnvWrapper):
    """The generator's environments with the environment's reward replaced by the
    discriminator's (see the module doc), recording the round's transitions (phi, s, s', done,
    ``log pi``) for the discriminator and the episodes that end (the environment's return, length,
    crash) for the records. ``done`` is a termination (a crash); an episode cut by the time limit
    is not done (``s'`` its last observation)."""

    def __init__(self, venv: Any) -> None:
        super().__init__(venv)
        self.disc: Discriminator | None = None
        self.policy: Any = None
        self.offset = 0.0
        self._obs: Any = None
        self._acts: Any = None
        self._ret = np.zeros(self.num_envs)
        self._len = np.zeros(self.num_envs, dtype=int)
        self.steps: list[Transitions] = []
        self.rewards: list[np.ndarray] = []
        self.episodes: list[tuple[float, int, bool]] = []

    def start_round(self, disc: Discriminator, policy: Any) -> None:
        """Reward with ``disc`` as it stands (and AIRL's ``log pi`` of ``policy``, PPO's own)."""
        self.disc, self.policy, self.offset = disc, policy, disc.offset()
        self.steps, self.rewards, self.episodes = [], [], []

    def reset(self) -> Any:
        self._obs = self.venv.reset()
        self._ret[:] = 0.0
        self._len[:] = 0
        return self._obs

    def step_async(self, actions: np.ndarray) -> None:
        self._acts = np.asarray(actions).reshape(self.num_envs)
        self.venv.step_async(actions)

    def step_wait(self) -> Any:
        assert self.disc is not None, "start_round first"
        obs, env_rews, dones, infos = self.venv.step_wait()
        nxt = np.array(obs, dtype=np.float32, copy=True)
        term = np.zeros(self.num_envs)
        for i, info in enumerate(infos):
            if dones[i]:
                nxt[i] = info["terminal_observation"]
                term[i] = float(not info.get("TimeLimit.truncated", False))
        x = Transitions(
            phi=torch.as_tensor(np.stack([info["phi"] for info in infos]), dtype=torch.float32),
            obs=torch.as_tensor(np.asarray(self._obs, dtype=np.float32)),
            next_obs=torch.as_tensor(nxt),
            done=torch.as_tensor(term, dtype=torch.float32),
            log_pi=log_probs(self.policy, self._obs, self._acts),
        )
        with torch.no_grad():
            r = self.disc.logits(x).double().numpy() + self.offset
        self.steps.append(x)
        self.rewards.append(r)
        self._ret += env_rews
        self._len += 1
        for j in np.flatnonzero(dones):
            crashed = collided(infos[j]["phi"])
            self.episodes.append((float(self._ret[j]), int(self._len[j]), crashed))
            self._ret[j], self._len[j] = 0.0, 0
        self._obs = obs
        return obs, r.astype(np.float32), dones, infos


def policy_stats(policy: Any, expert: Transitions, acts: np.ndarray) -> dict[str, float]:
    """The actor at the demonstrated states: the share of its most likely actions that are the
    demonstrated ones, and its mean entropy (nats)."""
    with torch.no_grad():
        dist = policy.get_distribution(expert.obs).distribution
        agree = (dist.probs.argmax(1).numpy() == acts).mean()
        return {"demo_agreement": float(agree), "policy_entropy": float(dist.entropy().mean())}


def train_ppo(cfg: AdversarialConfig, demos: Demos, *, seed: int, progress: bool) -> Result:
    """GAIL or AIRL with the PPO generator on ``demos`` (``cfg`` validated and the
    demonstrations checked by :func:`~drive_il.algos.reward.adversarial.train`)."""
    from drive_il.algos.base import config_dict
    from drive_il.algos.cloning.arrays import OBS_SHAPES
    from drive_il.algos.peers.common import (
        ImitationPolicy,
        generator_venv,
        keep_round,
        ppo_learner,
        round_snapshot,
        seeded_globals,
    )
    from drive_il.algos.reward.model import reward_state
    from drive_il.checkpoints import plain

    name = cfg.variant
    t0 = time.perf_counter()
    trajs = [tr for tr in demos.trajectories if len(tr)]
    demo_acts = np.concatenate([tr.acts for tr in trajs])
    disc = discriminator(cfg, trajs, seed)
    rollout = cfg.rollout_steps()
    rounds = cfg.env_step_budget // rollout
    first = sample_seeds(seed, 1, cfg.ppo_n_envs)[0][0]
    meta: dict[str, Any] = {
        "obs_type": "features",
        "obs_shape": OBS_SHAPES["features"],
        "hidden_sizes": cfg.ppo_hidden_sizes,
        "activation": cfg.ppo_activation,
        "name": name,
        "config": config_dict(cfg),
    }
    buffer: list[Transitions] = []
    records: list[dict[str, Any]] = []
    snapshots: list[dict[str, Any]] = []
    with seeded_globals(first):
        venv = DiscriminatorReward(generator_venv(demos.preset, "features", cfg.ppo_n_envs, first,
                                                  wrap=phi_info))  # fmt: skip
        learner = ppo_learner(
            venv,
            n_steps=cfg.ppo_n_steps,
            batch_size=cfg.ppo_batch_size,
            n_epochs=cfg.ppo_epochs,
            lr=cfg.ppo_lr,
            ent_coef=cfg.ppo_ent_coef,
            gamma=cfg.ppo_gamma,
            hidden_sizes=cfg.ppo_hidden_sizes,
            activation=cfg.ppo_activation,
            seed=first,
        )
        bar: Any = range(rounds)
        if progress:
            from tqdm import tqdm

            bar = tqdm(bar, desc=f"{name}-ppo", unit="round", leave=False)
        for it in bar:
            if name == "airl":  # the demonstrated states' log pi: the policy that samples
                disc.expert.log_pi = log_probs(learner.policy, disc.expert.obs, demo_acts)
            venv.start_round(disc, learner.policy)
            learner.learn(rollout, reset_num_timesteps=False)
            gen = Transitions.concat(venv.steps)
            buffer.append(gen)
            eps = venv.episodes
            rec = {
                "iteration": it + 1,
                **disc.update(replay_pool(cfg, buffer), gen, it),
                "gen_reward": float(np.mean(np.concatenate(venv.rewards))),
                "sample_return": float(np.mean([e[0] for e in eps])) if eps else None,
                "sample_crash_rate": float(np.mean([e[2] for e in eps])) if eps else None,
                "sample_length": float(np.mean([e[1] for e in eps])) if eps else None,
                "episodes": len(eps),
                **policy_stats(learner.policy, disc.expert, demo_acts),
                "env_steps": int(learner.num_timesteps),
                "wall_time_s": time.perf_counter() - t0,
            }
            records.append(rec)
            if keep_round(cfg.ppo_snapshot_every, it, rounds):
                snapshots.append(round_snapshot(learner.policy, it + 1, rec["env_steps"]))
            if progress:
                announce(name, rec, rounds)
        venv.close()
    steps = int(learner.num_timesteps)
    wall = time.perf_counter() - t0
    policy = ImitationPolicy.snapshot(
        learner.policy, **meta, history={"total_timesteps": steps, "wall_time_s": wall}
    )
    disc.d.eval()
    model: dict[str, Any] = {
        "generator": "ppo",
        **policy.payload(),
        "disc_reward": reward_state(disc.reward()),
    }
    if snapshots:
        model["round_policies"] = snapshots
    last = records[-1]
    stats: dict[str, Any] = {
        "variant": cfg.variant,
        "generator": cfg.generator,
        "rounds": len(records),
        "stop": "env_step_budget",
        "generator_env_steps": steps,
        "final_disc_accuracy": last["disc_accuracy"],
        "final_sample_return": last["sample_return"],
        "final_sample_crash_rate": last["sample_crash_rate"],
        "final_demo_agreement": last["demo_agreement"],
    }
    return Result(
        algo=name,
        policy=policy,
        config=cfg,
        model=model,
        train_time_s=wall,
        demos=len(demos),
        demo_steps=demos.steps,
        expert_labels=demos.steps,
        env_steps=steps,
        stats=plain(stats),
        records=records,
    )
