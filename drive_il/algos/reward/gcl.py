"""Guided cost learning (Finn, Levine & Abbeel, ICML 2016): sample-based MaxEnt IRL.

MaxEnt IRL models demonstrations as ``p(tau) = exp(R_theta(tau)) / Z``,
``R_theta(tau) = sum_t r_theta(phi_t)`` over the per-step features, and maximizes their
likelihood. Guided cost learning estimates ``Z`` by importance sampling from a policy that is
improved alongside the reward, instead of solving a model of the dynamics::

    L(theta) = - 1/N sum_{demos} R_theta(tau_i)
               + log( 1/M sum_{j in samples} exp(R_theta(tau_j)) / q(tau_j) )
               + lambda mean_t r_theta(phi_t)^2

The **sampling policy** is the expert's planner driven by the current reward, a softmax at
``sample_temperature`` over its action values (:mod:`~drive_il.algos.reward.sampling`): its
action probabilities are exact, so the weights ``exp(R) / q`` are too (the dynamics cancel).
Each iteration draws ``samples`` fresh episodes from it, then takes ``reward_steps`` Adam steps on
``L`` with the sample set held fixed (``q`` is the density of the policy that drew them).

**Demonstrations in the sample set** (the paper's section 4.1): the set is the ``M`` samples
plus the ``N`` demonstrations, drawn from the mixture ``q = (M q_theta + N q_D) / (M + N)`` and
weighted by ``exp(R_theta) / q``. The sampler's density ``q_theta`` of a demonstration comes
without simulation from cached planner inputs
(:func:`~drive_il.algos.reward.sampling.cached_probs`); the demonstrator's density ``q_D`` of a
demonstration from its recorded action distributions (``behavior_probs``: 1 for a greedy
expert), and of a sample it is taken as 0 (the expert is not queried; exact for a deterministic
demonstrator, since a softmax sample almost surely departs from its choices). Early on, when the
sampler is poor, the demonstrations keep the estimate of ``log Z`` from falling below their own
returns. No TTC-grid dynamics enter the objective: the grid only serves the planner that
samples.

Each iteration records the self-normalized weights' Kish effective sample size
``(sum w)^2 / sum w^2``.

**Policy.** The planner (greedy) scoring with the learned reward, as MaxEnt IRL's.

Light to import: torch and the simulator load when training or a policy runs.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

from drive_il.algos.base import Demos, Result, at_least, check_finite_fields, records_curve, require
from drive_il.algos.reward.maxent import load_policy as load_policy
from drive_il.errors import DriveILError
from drive_il.planners.config import PlannerConfig, planner_field

NAME = "gcl"


def check_widths(name: str, widths: tuple[int, ...]) -> None:
    """Positive hidden-layer widths (none: a linear map)."""
    require(all(int(h) >= 1 for h in widths), f"{name} must be positive widths, got {widths}")


def sampler_config(planner: PlannerConfig, temperature: float, soft: bool) -> PlannerConfig:
    """The sampling planner: ``planner`` with a softmax at ``temperature`` (and a soft grid
    backup at that temperature when ``soft``)."""
    t = float(temperature)
    return dataclasses.replace(planner, temperature=t, soft_vi=t if soft else 0.0)


def check_sampler(cfg: Any) -> None:
    """The checks every sample-based learner's sampling fields share."""
    require(cfg.iterations >= 1, f"iterations must be >= 1, got {cfg.iterations}")
    require(cfg.samples >= 1, f"samples must be >= 1, got {cfg.samples}")
    require(cfg.lr > 0, f"lr must be > 0, got {cfg.lr}")
    require(cfg.weight_decay >= 0, f"weight_decay must be >= 0, got {cfg.weight_decay}")
    require(cfg.reward_bound >= 0, f"reward_bound must be >= 0, got {cfg.reward_bound}")
    require(
        cfg.sample_temperature > 0,
        f"sample_temperature must be > 0 (the sampler's probabilities), got "
        f"{cfg.sample_temperature}",
    )
    cfg.planner.validate()
    require(
        cfg.planner.lookahead_steps >= 1,
        "the sampling planner needs lookahead_steps >= 1 (its values at the demonstrated states "
        "come from cached lookahead rollouts)",
    )


@dataclasses.dataclass(frozen=True)
class GCLConfig:
    """Guided cost learning hyperparameters."""

    hidden_sizes: tuple[int, ...] = ()
    """Widths of the reward network's hidden layers (ReLU); none: ``w . z + b`` over the
    standardized features."""
    iterations: int = 8
    """Sampling rounds: draw ``samples`` episodes from the current sampler, then update the
    reward."""
    samples: int = 6
    """Episodes drawn from the sampling policy per iteration."""
    reward_steps: int = 25
    """Adam steps on the objective per iteration (the sample set fixed)."""
    lr: float = 0.02
    """Adam learning rate."""
    weight_decay: float = 0.0
    """Adam weight decay."""
    reward_l2: float = 1e-2
    """Penalty on the mean squared per-step reward over the sample set (keeps ``exp R``
    finite when demonstrations and samples separate)."""
    reward_bound: float = 10.0
    """Output bound B: ``r = B tanh(raw / B)`` (0: unbounded)."""
    sample_temperature: float = 1.0
    """Softmax temperature of the sampling planner over its action values."""
    sample_soft_vi: bool = True
    """The sampler's grid backup is soft at ``sample_temperature`` (closer to the MaxEnt
    trajectory distribution ``exp R / Z`` than the hard backup, so the weights vary less)."""
    demos_in_samples: bool = True
    """Add the demonstrations to the sample set (Finn et al. 2016, section 4.1)."""
    planner: PlannerConfig = planner_field()
    """The planner the reward drives (greedy for the policy; softmax at ``sample_temperature``
    for sampling)."""

    @classmethod
    def fast(cls) -> GCLConfig:
        """Tiny setting for tests."""
        return cls(
            iterations=2,
            samples=2,
            reward_steps=3,
            planner=PlannerConfig.tiny(),
        )

    def sampler(self) -> PlannerConfig:
        """The sampling planner."""
        return sampler_config(self.planner, self.sample_temperature, self.sample_soft_vi)

    def validate(self) -> None:
        check_finite_fields(self)
        check_widths("hidden_sizes", self.hidden_sizes)
        check_sampler(self)
        at_least(self, 1, "reward_steps")
        at_least(self, 0, "reward_l2")


def sample_seeds(seed: int, iterations: int, samples: int) -> list[list[int]]:
    """Fresh rollout seeds per iteration (the rollout band, training seed ``seed``'s block)."""
    from drive_il.algos.reward.planner_policy import rollout_seeds

    flat = rollout_seeds([], iterations * samples, seed=seed, paired=False)
    return [flat[i * samples : (i + 1) * samples] for i in range(iterations)]


def train(
    cfg: GCLConfig, demos: Demos, *, seed: int, progress: bool = False, workers: int = 1
) -> Result:
    """Guided cost learning on ``demos`` (see the module doc)."""
    import numpy as np
    import torch

    from drive_il.algos.reward import sampling as smp
    from drive_il.algos.reward.model import reward_state
    from drive_il.algos.reward.nets import learned_reward, reward_net
    from drive_il.algos.reward.planner_policy import planner_policy
    from drive_il.checkpoints import plain

    cfg.validate()
    demos.require(1, NAME)
    t0 = time.perf_counter()
    trajs = [tr for tr in demos.trajectories if len(tr)]
    sampler = cfg.sampler()
    grid = smp.demo_grid(trajs, demos.preset, sampler, progress=progress)
    demo_feats = [np.asarray(tr.features) for tr in trajs]
    demo_acts = np.concatenate([tr.acts for tr in trajs])
    demo_lens = [len(tr) for tr in trajs]
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        net = reward_net(tuple(int(h) for h in cfg.hidden_sizes), cfg.reward_bound)
    mean, std = smp.standardization(demo_feats)
    net.phi_mean.copy_(mean)
    net.phi_std.copy_(std)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    demo_phi = torch.as_tensor(np.concatenate(demo_feats), dtype=torch.float32)
    seeds = sample_seeds(seed, cfg.iterations, cfg.samples)
    records: list[dict[str, Any]] = []
    env_steps = demos.steps
    for it in range(cfg.iterations):
        reward = learned_reward(net)
        eps = smp.sample_episodes(
            reward, sampler, demos.preset, seeds[it], name=f"{NAME}-sampler", progress=progress
        )
        samp = [e.trajectory for e in eps if len(e.trajectory)]
        env_steps += sum(len(tr) for tr in samp)
        log_q = [float(smp.log_density(tr.behavior_probs, tr.acts).sum()) for tr in samp]
        if cfg.demos_in_samples:
            p_demo = smp.cached_probs(reward, grid, sampler)
            lq_s = smp.segment_sums(torch.as_tensor(smp.log_density(p_demo, demo_acts)), demo_lens)
            lq_d = [float(smp.log_density(tr.behavior_probs, tr.acts).sum()) for tr in trajs]
            log_q = smp.mixture_log_density(log_q, [float(x) for x in lq_s], lq_d)
        set_feats = [np.asarray(tr.features) for tr in samp]
        set_lens = [len(tr) for tr in samp]
        if cfg.demos_in_samples:
            set_feats += demo_feats
            set_lens += demo_lens
        set_phi = torch.as_tensor(np.concatenate(set_feats), dtype=torch.float32)
        lq_t = torch.as_tensor(log_q, dtype=torch.float32)
        first: dict[str, float] = {}
        for step in range(cfg.reward_steps):
            r_demo = net(demo_phi)
            r_set = net(set_phi)
            demo_ret = smp.segment_sums(r_demo, demo_lens)
            set_ret = smp.segment_sums(r_set, set_lens)
            est = smp.log_partition(set_ret, lq_t)
            loss = -demo_ret.mean() + est.log_z + cfg.reward_l2 * (r_set**2).mean()
            if not bool(torch.isfinite(loss)):
                raise DriveILError(
                    f"guided cost learning: non-finite loss at iteration {it + 1}, step "
                    f"{step + 1}; lower lr (training stopped, nothing was saved)"
                )
            if step == 0:
                n_s = len(samp)
                w = est.weights
                first = {
                    "ess": est.ess,
                    "ess_share": est.ess / len(w),
                    "ess_samples": smp.kish_ess(est.logits[:n_s]),
                    "demo_weight_share": float(w[n_s:].sum()),
                    "log_z": float(est.log_z.detach()),
                    "demo_reward_return": float(demo_ret.mean().detach()),
                }
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        crashed = [tr.crashed for tr in samp]
        rec = {
            "iteration": it + 1,
            **first,
            "final_loss": float(loss.detach()),
            "sample_return": float(np.mean([tr.ret for tr in samp])) if samp else 0.0,
            "sample_crash_rate": float(np.mean(crashed)) if samp else 0.0,
            "sample_length": float(np.mean(set_lens[: len(samp)])) if samp else 0.0,
            "set_size": len(set_lens),
            "env_steps": env_steps,
            "wall_time_s": time.perf_counter() - t0,
        }
        records.append(rec)
        if progress:
            import sys

            print(
                f"[gcl] iteration {it + 1}/{cfg.iterations}: ESS {rec['ess']:.2f} of "
                f"{rec['set_size']}, sampler return {rec['sample_return']:.2f}, crash "
                f"{rec['sample_crash_rate']:.2f}",
                file=sys.stderr,
            )
    net.eval()
    reward = learned_reward(net)
    stats: dict[str, Any] = {
        "iterations": cfg.iterations,
        "final_ess": records[-1]["ess"],
        "mean_ess_share": float(np.mean([r["ess_share"] for r in records])),
        "final_sample_return": records[-1]["sample_return"],
        "final_sample_crash_rate": records[-1]["sample_crash_rate"],
    }
    if reward.is_linear:
        stats["weights"] = reward.linear_weights()
    return Result(
        algo=NAME,
        policy=planner_policy(reward, cfg.planner, NAME),
        config=cfg,
        model={"reward": reward_state(reward), "planner": plain(dataclasses.asdict(cfg.planner))},
        train_time_s=time.perf_counter() - t0,
        demos=len(demos),
        demo_steps=demos.steps,
        expert_labels=demos.steps,
        env_steps=env_steps,
        stats=plain(stats),
        records=records,
    )


def bench_curves(res: Result) -> list[dict[str, Any]]:
    """The importance weights' effective sample size per iteration."""
    return records_curve(
        res,
        f"{res.algo}_ess",
        "iteration",
        "ess",
        xlabel="iteration",
        ylabel="effective sample size of the importance weights",
    )
