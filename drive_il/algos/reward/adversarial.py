"""Adversarial imitation: GAIL (Ho & Ermon, NeurIPS 2016) and AIRL (Fu, Luo & Levine, ICLR 2018),
with the planner or PPO as generator.

A discriminator ``D`` tells the demonstrator's transitions (label 1) from the generator's
(label 0) by logistic regression on ``logit D``; the generator is improved against it; the two
alternate. Two generators (``generator``):

* ``planner`` (a model-based generator): the **expert's planner driven by the discriminator's
  reward**, each round re-planning with the current reward instead of taking a policy gradient
  step, sampling with a softmax at ``sample_temperature`` over its action values (optionally
  with a soft grid backup), whose action probabilities are exact
  (:mod:`~drive_il.algos.reward.sampling`);
* ``ppo`` (the papers' model-free form): a policy ``pi(a | s)`` over the ``features``
  observation trained by PPO (Schulman et al. 2017; stable-baselines3) on the discriminator's
  reward, its actor-critic the imitation peers' (:mod:`~drive_il.algos.reward.ppo_generator`).

**GAIL.** ``D(s, a) = sigmoid(d(phi(s, a)))`` over the per-step features; the generator's reward
is ``log D - log(1 - D) = d(phi)``.

**AIRL.** ``D(s, a, s') = exp f / (exp f + pi(a | s))`` with
``f(s, a, s') = g(phi(s, a)) + gamma (1 - done) h(s') - h(s)``, so ``logit D = f - log pi``;
``g`` is the reward over the per-step features, ``h`` a shaping potential over the policy
observation. The generator's reward ``log D - log(1 - D) = f - log pi`` makes its objective
``E[sum_t gamma^t (f_t - log pi(a_t | s_t))]`` the entropy-regularized return of ``f``, whose
optimal policy the potential-based shaping ``gamma h(s') - h(s)`` does not change (Ng, Harada &
Russell 1999). The planner generator is therefore driven by ``g`` alone, as is its final policy
(the recovered reward, without the shaping term, is what transfers to other dynamics); ``pi(a |
s)`` at its states is the probability it sampled with, at the demonstrated states it comes from
cached planner inputs (:func:`~drive_il.algos.reward.sampling.cached_probs`). The PPO
generator is trained on ``f - log pi`` itself, ``pi`` its own action probability: at its states
the one it sampled with, at the demonstrated states that of the same policy (the round's,
before its update).

**Features.** A generator step's ``phi(s, a)`` is computed from the simulator after the step as
every rollout computes it (:func:`~drive_il.data.rollout.step_with_features`), so demonstrated
and generated transitions share one feature map.

Each round: generator transitions (planner: ``samples`` episodes; PPO: one rollout of
``ppo_n_steps`` steps in each of ``ppo_n_envs`` environments, rewarded by the discriminator as it
stands, followed by PPO's update), then the generator's discriminator schedule
(:meth:`AdversarialConfig.disc_schedule`: ``disc_steps`` Adam steps at ``lr`` on balanced
minibatches of ``batch_size`` demonstrated and as many generator transitions with the planner,
the ``ppo_disc_*`` fields with PPO), from the last ``replay_iterations`` rounds. The
discriminator's accuracy on all demonstrated transitions and the round's new generator
transitions is recorded before and after its update, with the generator's environment steps so
far. The planner generator stops after ``iterations`` rounds or once it has taken
``env_step_budget`` environment steps; the PPO generator runs ``env_step_budget // (ppo_n_envs *
ppo_n_steps)`` rounds, never more steps than the budget.

**Level.** Where the end of an episode (a crash) is worth 0, the reward's constant decides
whether living pays; AIRL leaves it free (a constant in ``g`` is absorbed by ``h``) and GAIL's
``log D - log(1 - D)`` is 0 on average only where the generator already matches the
demonstrator, and negative wherever it does not, which makes an early crash the cheaper
continuation. With ``level="demo-min"`` the reward driving the generator (the planner while
sampling and in the final policy, or PPO's reward) is shifted so that the smallest value of
``d`` (GAIL) or ``g`` (AIRL) over the demonstrated steps is 0, as T-REX does
(:mod:`~drive_il.algos.reward.trex`); ``"none"`` keeps the fitted constant.

**Policy.** Planner generator: the planner (greedy) scoring with the final reward, ``d`` (GAIL)
or ``g`` (AIRL). PPO generator: PPO's actor on the observation alone (its action distribution,
no simulator access); the final discriminator reward is saved beside it (``disc_reward``).

Light to import: torch and the simulator load when training or a policy runs.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

from drive_il.algos.base import Demos, Result, records_curve, require
from drive_il.algos.reward.adversarial_config import GENERATORS as GENERATORS
from drive_il.algos.reward.adversarial_config import VARIANTS as VARIANTS
from drive_il.algos.reward.adversarial_config import AdversarialConfig as AdversarialConfig
from drive_il.algos.reward.adversarial_config import DiscSchedule as DiscSchedule
from drive_il.algos.reward.discriminator import Transitions as Transitions
from drive_il.algos.reward.discriminator import announce, discriminator, replay_pool, transitions
from drive_il.algos.reward.discriminator import disc_logits as disc_logits
from drive_il.algos.reward.gcl import sample_seeds


def check_demos(cfg: AdversarialConfig, demos: Demos) -> None:
    """The checks that need the demonstrations (the command line runs them before training, and
    :func:`train` again): a non-empty demonstration, the ``features`` observation where AIRL's
    potential or the PPO generator reads it, and at least one discriminator batch of
    demonstrated transitions."""
    name = cfg.variant
    demos.require(1, name)
    if cfg.variant == "airl":
        require(
            demos.obs_type == "features",
            f"airl's shaping term reads the 'features' observation, not {demos.obs_type!r}",
        )
    if cfg.generator == "ppo":
        require(
            demos.obs_type == "features",
            f"the PPO generator acts on the 'features' observation, not {demos.obs_type!r}",
        )
    schedule = cfg.disc_schedule()
    batch, field = schedule.batch_size, schedule.batch_field
    require(
        demos.steps >= batch,
        f"{name} needs at least {field}={batch} demonstrated transitions (one "
        f"discriminator batch), got {demos.steps}",
    )


def train(
    cfg: AdversarialConfig, demos: Demos, *, seed: int, progress: bool = False, workers: int = 1
) -> Result:
    """GAIL or AIRL (``cfg.variant``) with the planner or the PPO generator (``cfg.generator``)
    on ``demos``."""
    cfg.validate()
    check_demos(cfg, demos)
    if cfg.generator == "ppo":
        from drive_il.algos.reward.ppo_generator import train_ppo

        return train_ppo(cfg, demos, seed=seed, progress=progress)
    return train_planner(cfg, demos, seed=seed, progress=progress)


def train_planner(cfg: AdversarialConfig, demos: Demos, *, seed: int, progress: bool) -> Result:
    """GAIL or AIRL with the planner generator (see the module doc)."""
    import numpy as np
    import torch

    from drive_il.algos.reward import sampling as smp
    from drive_il.algos.reward.model import reward_state
    from drive_il.algos.reward.planner_policy import planner_policy
    from drive_il.checkpoints import plain

    name = cfg.variant
    airl = cfg.variant == "airl"
    t0 = time.perf_counter()
    trajs = [tr for tr in demos.trajectories if len(tr)]
    sampler = cfg.sampler()
    grid = smp.demo_grid(trajs, demos.preset, sampler, progress=progress) if airl else None
    demo_acts = np.concatenate([tr.acts for tr in trajs])
    disc = discriminator(cfg, trajs, seed)
    seeds = sample_seeds(seed, cfg.iterations, cfg.samples)
    buffer: list[Transitions] = []
    records: list[dict[str, Any]] = []
    gen_steps = 0
    stop = "iterations"
    for it in range(cfg.iterations):
        reward = disc.reward()
        eps = smp.sample_episodes(
            reward, sampler, demos.preset, seeds[it], name=f"{name}-generator", progress=progress
        )
        samp = [e.trajectory for e in eps if len(e.trajectory)]
        gen_steps += sum(len(tr) for tr in samp)
        gen = transitions(samp)
        if grid is not None:  # AIRL
            p = smp.cached_probs(reward, grid, sampler)
            disc.expert.log_pi = torch.as_tensor(smp.log_density(p, demo_acts), dtype=torch.float32)
        buffer.append(gen)
        rec = {
            "iteration": it + 1,
            **disc.update(replay_pool(cfg, buffer), gen, it),
            "sample_return": float(np.mean([tr.ret for tr in samp])),
            "sample_crash_rate": float(np.mean([tr.crashed for tr in samp])),
            "sample_length": float(np.mean([len(tr) for tr in samp])),
            "env_steps": gen_steps,
            "wall_time_s": time.perf_counter() - t0,
        }
        records.append(rec)
        if progress:
            announce(name, rec, cfg.iterations)
        if gen_steps >= cfg.env_step_budget:
            stop = "env_step_budget"
            break
    disc.d.eval()
    reward = disc.reward()
    stats: dict[str, Any] = {
        "variant": cfg.variant,
        "generator": cfg.generator,
        "rounds": len(records),
        "stop": stop,
        "generator_env_steps": gen_steps,
        "final_disc_accuracy": records[-1]["disc_accuracy"],
        "final_sample_return": records[-1]["sample_return"],
        "final_sample_crash_rate": records[-1]["sample_crash_rate"],
    }
    replayed = demos.steps if airl else 0
    return Result(
        algo=name,
        policy=planner_policy(reward, cfg.planner, name),
        config=cfg,
        model={"reward": reward_state(reward), "planner": plain(dataclasses.asdict(cfg.planner))},
        train_time_s=time.perf_counter() - t0,
        demos=len(demos),
        demo_steps=demos.steps,
        expert_labels=demos.steps,
        env_steps=gen_steps + replayed,
        stats=plain(stats),
        records=records,
    )


def load_policy(model: dict[str, Any], name: str) -> Any:
    """The saved policy: the planner with the learned reward (planner generator) or PPO's actor
    on the observation (``model["generator"] == "ppo"``)."""
    if model.get("generator") == "ppo":
        from drive_il.algos.peers.common import policy_from_model

        return policy_from_model(model, name)
    from drive_il.algos.reward.maxent import load_policy as planner_load_policy

    return planner_load_policy(model, name)


def bench_curves(res: Result) -> list[dict[str, Any]]:
    """The discriminator's accuracy per round (before its update); with the PPO generator,
    against the environment steps, with the generator's own episodes' return (the
    environment's reward of its training episodes that ended in the round)."""
    if res.stats.get("generator") != "ppo":
        return records_curve(
            res,
            f"{res.algo}_disc_accuracy",
            "iteration",
            "disc_accuracy",
            xlabel="round",
            ylabel="discriminator accuracy (balanced)",
        )
    ended = dataclasses.replace(
        res, records=[r for r in res.records if r.get("sample_return") is not None]
    )
    return [
        *records_curve(res, f"{res.algo}_ppo_disc_accuracy", "env_steps", "disc_accuracy",
                       xlabel="generator environment steps",
                       ylabel="discriminator accuracy (balanced)"),
        *records_curve(ended, f"{res.algo}_ppo_return", "env_steps", "sample_return",
                       xlabel="generator environment steps",
                       ylabel="return of the generator's episodes"),
    ]  # fmt: skip
