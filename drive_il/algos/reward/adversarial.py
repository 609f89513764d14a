"""Adversarial imitation with the planner as generator: GAIL (Ho & Ermon, NeurIPS 2016) and AIRL
(Fu, Luo & Levine, ICLR 2018).

A discriminator ``D`` tells the demonstrator's transitions (label 1) from the generator's
(label 0) by logistic regression on ``logit D``; the generator is improved against it; the two
alternate. Here the **generator is the expert's planner driven by the discriminator's reward**
(a model-based generator: each round re-plans with the current reward instead of taking a policy
gradient step), sampling with a softmax at ``sample_temperature`` over its action values
(optionally with a soft grid backup), whose action probabilities are exact
(:mod:`~drive_il.algos.reward.sampling`).

**GAIL.** ``D(s, a) = sigmoid(d(phi(s, a)))`` over the per-step features; the generator's reward
is ``log D - log(1 - D) = d(phi)``.

**AIRL.** ``D(s, a, s') = exp f / (exp f + pi(a | s))`` with
``f(s, a, s') = g(phi(s, a)) + gamma (1 - done) h(s') - h(s)``, so ``logit D = f - log pi``;
``g`` is the reward over the per-step features, ``h`` a shaping potential over the policy
observation. The generator's objective ``E[log D - log(1 - D)] = E[f - log pi]`` is the
entropy-regularized return of ``f``, whose optimal policy the potential-based shaping
``gamma h(s') - h(s)`` does not change, so the planner is driven by ``g`` alone, as is the
final policy (the recovered reward, without the shaping term, is what transfers to other
dynamics). ``pi(a | s)`` at the generator's states is the probability it sampled with; at the
demonstrated states it comes from cached planner inputs
(:func:`~drive_il.algos.reward.sampling.cached_probs`).

Each round: ``samples`` generator episodes, then ``disc_steps`` Adam steps on balanced
minibatches (``batch_size`` demonstrated and as many generator transitions, from the last
``replay_iterations`` rounds). The discriminator's accuracy on all demonstrated transitions and
the round's new generator transitions is recorded before and after its update. Training stops
after ``iterations`` rounds or once the generator has taken ``env_step_budget`` environment
steps.

**Level.** The planner values the end of an episode (a crash) at 0, so the reward's constant
decides whether living pays; AIRL leaves it free (a constant in ``g`` is absorbed by ``h``) and
GAIL's ``log D - log(1 - D)`` is 0 on average only where the generator already matches the
demonstrator, and negative wherever it does not, which makes an early crash the cheaper
continuation. With ``level="demo-min"`` the reward driving the planner (while sampling and in
the final policy) is shifted so that its smallest value over the demonstrated steps is 0, as
T-REX does (:mod:`~drive_il.algos.reward.trex`); ``"none"`` keeps the fitted constant.

``generator="ppo"`` (the papers' model-free generator) is reserved: the imitation library's
GAIL (``imitation-gail``) is the model-free form here.

**Policy.** The planner (greedy) scoring with the final reward: ``d`` (GAIL) or ``g`` (AIRL).

Light to import: torch and the simulator load when training or a policy runs.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Literal

from drive_il.algos.base import Demos, Result, check_finite_fields, records_curve, require
from drive_il.algos.reward.gcl import check_sampler, check_widths, sample_seeds, sampler_config
from drive_il.algos.reward.maxent import load_policy as load_policy
from drive_il.algos.reward.trex import LEVELS
from drive_il.errors import DriveILError
from drive_il.planners.config import PlannerConfig, planner_field

VARIANTS = ("gail", "airl")
GENERATORS = ("planner", "ppo")


@dataclasses.dataclass(frozen=True)
class AdversarialConfig:
    """GAIL / AIRL hyperparameters (planner generator)."""

    variant: Literal["gail", "airl"] = "gail"
    """``gail``: ``D = sigmoid(d(phi))``; ``airl``: ``D = exp f / (exp f + pi)``."""
    generator: str = "planner"
    """The generator: ``planner`` (the planner driven by the discriminator's reward) or ``ppo``
    (reserved: not built yet)."""
    iterations: int = 8
    """Rounds of generator sampling and discriminator updates."""
    samples: int = 6
    """Generator episodes per round."""
    env_step_budget: int = 100_000
    """Generator environment steps at most: training stops after the round that reaches it."""
    disc_steps: int = 50
    """Discriminator Adam steps per round."""
    batch_size: int = 128
    """Demonstrated (and as many generator) transitions per discriminator step; the
    demonstrations must hold at least this many."""
    hidden_sizes: tuple[int, ...] = (32,)
    """Widths of the reward network's hidden layers (GAIL's ``d``, AIRL's ``g``; ReLU); none:
    linear."""
    shaping_hidden_sizes: tuple[int, ...] = (32,)
    """AIRL: widths of the shaping potential ``h``'s hidden layers (over the observation)."""
    lr: float = 3e-3
    """Adam learning rate of the discriminator."""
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

    @classmethod
    def fast(cls) -> AdversarialConfig:
        """Tiny setting for tests."""
        return cls(
            iterations=2,
            samples=2,
            disc_steps=3,
            batch_size=8,
            hidden_sizes=(8,),
            shaping_hidden_sizes=(8,),
            planner=PlannerConfig.tiny(),
        )

    def sampler(self) -> PlannerConfig:
        """The generator planner."""
        return sampler_config(self.planner, self.sample_temperature, self.sample_soft_vi)

    def validate(self) -> None:
        check_finite_fields(self)
        require(self.variant in VARIANTS, f"unknown variant {self.variant!r}; choose {VARIANTS}")
        require(
            self.generator in GENERATORS,
            f"unknown generator {self.generator!r}; choose from {', '.join(GENERATORS)}",
        )
        require(
            self.generator == "planner",
            "generator 'ppo' is not built yet: use --generator planner (the model-free form is "
            "imitation-gail)",
        )
        require(
            self.env_step_budget >= 1,
            f"env_step_budget must be >= 1 environment step, got {self.env_step_budget}",
        )
        check_sampler(self)
        check_widths("hidden_sizes", self.hidden_sizes)
        check_widths("shaping_hidden_sizes", self.shaping_hidden_sizes)
        require(self.disc_steps >= 1, f"disc_steps must be >= 1, got {self.disc_steps}")
        require(self.batch_size >= 1, f"batch_size must be >= 1, got {self.batch_size}")
        require(self.level in LEVELS, f"unknown level {self.level!r}; choose from {LEVELS}")
        require(
            self.level == "none" or self.reward_bound == 0,
            "level demo-min shifts an unbounded reward: set reward_bound 0 or level none",
        )
        require(
            self.replay_iterations >= 0,
            f"replay_iterations must be >= 0, got {self.replay_iterations}",
        )


@dataclasses.dataclass
class Transitions:
    """Per-step arrays of a set of trajectories: ``phi`` (n, k), ``obs`` / ``next_obs`` (n, d),
    ``done`` (n,) (the episode terminated after the step), ``log_pi`` (n,) the generator's log
    probability of the action (AIRL)."""

    phi: Any
    obs: Any
    next_obs: Any
    done: Any
    log_pi: Any

    def __len__(self) -> int:
        return int(self.phi.shape[0])

    def take(self, idx: Any) -> Transitions:
        return Transitions(*(getattr(self, f.name)[idx] for f in dataclasses.fields(self)))


def transitions(trajs: Any, log_pi: Any = None) -> Transitions:
    """The transitions of ``trajs`` as float32 tensors (``log_pi``: the generator's, else
    from each trajectory's own ``behavior_probs``)."""
    import numpy as np
    import torch

    from drive_il.algos.reward.sampling import log_density

    trajs = [tr for tr in trajs if len(tr)]
    phi = np.concatenate([tr.features for tr in trajs])
    obs = np.concatenate([np.asarray(tr.obs[:-1]).reshape(len(tr), -1) for tr in trajs])
    nxt = np.concatenate([np.asarray(tr.obs[1:]).reshape(len(tr), -1) for tr in trajs])
    done = np.concatenate(
        [np.r_[np.zeros(len(tr) - 1), float(bool(tr.terminated))] for tr in trajs]
    )
    if log_pi is None:
        log_pi = np.concatenate([log_density(tr.behavior_probs, tr.acts) for tr in trajs])

    def t(x: Any) -> Any:
        return torch.as_tensor(np.asarray(x), dtype=torch.float32)

    return Transitions(t(phi), t(obs), t(nxt), t(done), t(log_pi))


def disc_logits(variant: str, d: Any, h: Any, x: Transitions, gamma: float) -> Any:
    """``logit D``: GAIL ``d(phi)``; AIRL ``g(phi) + gamma (1 - done) h(s') - h(s) - log pi``."""
    if variant == "gail":
        return d(x.phi)
    f = d(x.phi) + gamma * (1.0 - x.done) * h(x.next_obs) - h(x.obs)
    return f - x.log_pi


def accuracy(
    variant: str, d: Any, h: Any, expert: Transitions, gen: Transitions, g: float
) -> float:
    """Balanced accuracy of ``D > 1/2`` on the demonstrated and generated transitions."""
    import torch

    with torch.no_grad():
        e = float((disc_logits(variant, d, h, expert, g) > 0).float().mean())
        q = float((disc_logits(variant, d, h, gen, g) < 0).float().mean())
    return 0.5 * (e + q)


def train(
    cfg: AdversarialConfig, demos: Demos, *, seed: int, progress: bool = False, workers: int = 1
) -> Result:
    """GAIL or AIRL (``cfg.variant``) with the planner generator on ``demos``."""
    import numpy as np
    import torch
    import torch.nn.functional as F

    from drive_il.algos.reward import sampling as smp
    from drive_il.algos.reward.model import LearnedReward, mean_reward, reward_state
    from drive_il.algos.reward.nets import learned_reward, reward_net
    from drive_il.algos.reward.planner_policy import planner_policy
    from drive_il.checkpoints import plain

    cfg.validate()
    name = cfg.variant
    demos.require(1, name)
    airl = cfg.variant == "airl"
    if airl:
        require(
            demos.obs_type == "features",
            f"airl's shaping term reads the 'features' observation, not {demos.obs_type!r}",
        )
    require(
        demos.steps >= cfg.batch_size,
        f"{name} needs at least batch_size={cfg.batch_size} demonstrated transitions (one "
        f"discriminator batch), got {demos.steps}",
    )
    t0 = time.perf_counter()
    trajs = [tr for tr in demos.trajectories if len(tr)]
    sampler = cfg.sampler()
    gamma = cfg.planner.gamma
    grid = smp.demo_grid(trajs, demos.preset, sampler, progress=progress) if airl else None
    demo_acts = np.concatenate([tr.acts for tr in trajs])
    expert = transitions(trajs, np.zeros(len(demo_acts)))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        d = reward_net(tuple(int(x) for x in cfg.hidden_sizes), cfg.reward_bound)
        h = None
        params = list(d.parameters())
        if airl:
            width = int(expert.obs.shape[1])
            h = reward_net(tuple(int(x) for x in cfg.shaping_hidden_sizes), 0.0, n_features=width)
            params += list(h.parameters())
    mean, std = smp.standardization([expert.phi.numpy()])
    d.phi_mean.copy_(mean)
    d.phi_std.copy_(std)
    if h is not None:
        om, osd = smp.standardization([expert.obs.numpy()])
        h.phi_mean.copy_(om)
        h.phi_std.copy_(osd)
    opt = torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    gen_rng = torch.Generator().manual_seed(seed)

    def planner_reward() -> LearnedReward:
        r = learned_reward(d)
        if cfg.level == "none":
            return r
        return mean_reward([r], -float(r(expert.phi.double().numpy()).min()))

    seeds = sample_seeds(seed, cfg.iterations, cfg.samples)
    buffer: list[Transitions] = []
    records: list[dict[str, Any]] = []
    gen_steps = 0
    stop = "iterations"
    for it in range(cfg.iterations):
        reward = planner_reward()
        eps = smp.sample_episodes(
            reward, sampler, demos.preset, seeds[it], name=f"{name}-generator", progress=progress
        )
        samp = [e.trajectory for e in eps if len(e.trajectory)]
        gen_steps += sum(len(tr) for tr in samp)
        gen = transitions(samp)
        if grid is not None:  # AIRL
            p = smp.cached_probs(reward, grid, sampler)
            expert.log_pi = torch.as_tensor(smp.log_density(p, demo_acts), dtype=torch.float32)
        buffer.append(gen)
        keep = buffer[-cfg.replay_iterations :] if cfg.replay_iterations else buffer
        pool = Transitions(
            *(torch.cat([getattr(b, f.name) for b in keep]) for f in dataclasses.fields(gen))
        )
        acc_before = accuracy(name, d, h, expert, gen, gamma)
        for _ in range(cfg.disc_steps):
            ie = torch.randint(len(expert), (cfg.batch_size,), generator=gen_rng)
            ig = torch.randint(len(pool), (cfg.batch_size,), generator=gen_rng)
            le = disc_logits(name, d, h, expert.take(ie), gamma)
            lg = disc_logits(name, d, h, pool.take(ig), gamma)
            loss = F.binary_cross_entropy_with_logits(
                le, torch.ones_like(le)
            ) + F.binary_cross_entropy_with_logits(lg, torch.zeros_like(lg))
            if not bool(torch.isfinite(loss)):
                raise DriveILError(
                    f"{name}: non-finite discriminator loss at round {it + 1}; lower lr "
                    "(training stopped, nothing was saved)"
                )
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        rec = {
            "iteration": it + 1,
            "disc_accuracy": acc_before,
            "disc_accuracy_after": accuracy(name, d, h, expert, gen, gamma),
            "disc_loss": float(loss.detach()),
            "sample_return": float(np.mean([tr.ret for tr in samp])),
            "sample_crash_rate": float(np.mean([tr.crashed for tr in samp])),
            "sample_length": float(np.mean([len(tr) for tr in samp])),
            "env_steps": gen_steps,
            "wall_time_s": time.perf_counter() - t0,
        }
        records.append(rec)
        if progress:
            import sys

            print(
                f"[{name}] round {it + 1}/{cfg.iterations}: D accuracy "
                f"{rec['disc_accuracy']:.3f} -> {rec['disc_accuracy_after']:.3f}, generator "
                f"return {rec['sample_return']:.2f}, crash {rec['sample_crash_rate']:.2f}",
                file=sys.stderr,
            )
        if gen_steps >= cfg.env_step_budget:
            stop = "env_step_budget"
            break
    d.eval()
    reward = planner_reward()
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


def bench_curves(res: Result) -> list[dict[str, Any]]:
    """The discriminator's accuracy per round (before its update)."""
    return records_curve(
        res,
        f"{res.algo}_disc_accuracy",
        "iteration",
        "disc_accuracy",
        xlabel="round",
        ylabel="discriminator accuracy (balanced)",
    )
