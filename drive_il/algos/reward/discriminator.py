"""The discriminator of GAIL and AIRL (:mod:`~drive_il.algos.reward.adversarial`), shared by
the planner and the PPO generator: per-step transitions, ``logit D`` of each variant, the
balanced accuracy, the networks and their Adam update, and the level offset of the reward that
drives the generator.

GAIL: ``logit D = d(phi(s, a))``. AIRL: ``logit D = f - log pi(a | s)``, ``f = g(phi(s, a)) +
gamma (1 - done) h(s') - h(s)``. The generator's reward ``log D - log(1 - D)`` is ``logit D``
itself (plus the level offset).

Light to import: torch loads inside the functions.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

from drive_il.errors import DriveILError

if TYPE_CHECKING:
    from drive_il.algos.reward.adversarial_config import AdversarialConfig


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

    @staticmethod
    def concat(parts: Any) -> Transitions:
        """The transitions of ``parts`` one after the other."""
        import torch

        names = [f.name for f in dataclasses.fields(Transitions)]
        return Transitions(*(torch.cat([getattr(b, n) for b in parts]) for n in names))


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


@dataclasses.dataclass
class Discriminator:
    """The discriminator being trained: ``d`` (GAIL's ``d``, AIRL's ``g``, over the per-step
    features) and AIRL's potential ``h`` (over the observation; None for GAIL), their Adam
    optimizer, the generator of its minibatch indices, and the demonstrated transitions
    (``expert``; AIRL's ``expert.log_pi`` is set each round to the generator's)."""

    cfg: AdversarialConfig
    d: Any
    h: Any
    opt: Any
    rng: Any
    expert: Transitions

    @property
    def variant(self) -> str:
        return self.cfg.variant

    def logits(self, x: Transitions) -> Any:
        """``logit D`` of ``x`` (:func:`disc_logits`, at the generator's discount)."""
        return disc_logits(self.variant, self.d, self.h, x, self.cfg.discount())

    def offset(self) -> float:
        """The constant added to the reward that drives the generator: ``level="demo-min"``
        puts the smallest ``d`` (``g``) over the demonstrated steps at 0, ``"none"`` adds 0."""
        from drive_il.algos.reward.model import demo_min_offset
        from drive_il.algos.reward.nets import learned_reward

        if self.cfg.level == "none":
            return 0.0
        return demo_min_offset(learned_reward(self.d), [self.expert.phi.double().numpy()])

    def reward(self) -> Any:
        """The reward over the per-step features that drives the planner generator and its
        policy: ``d`` (``g``) plus :meth:`offset`, as a numpy :class:`LearnedReward`."""
        from drive_il.algos.reward.model import mean_reward
        from drive_il.algos.reward.nets import learned_reward

        r = learned_reward(self.d)
        return r if self.cfg.level == "none" else mean_reward([r], self.offset())

    def update(self, pool: Transitions, gen: Transitions, it: int) -> dict[str, float]:
        """The schedule's Adam steps on balanced minibatches of the demonstrated transitions
        (label 1) and ``pool``'s (label 0); the balanced accuracy on all demonstrated
        transitions and the round's new ones (``gen``) before and after, and the last loss."""
        import torch
        import torch.nn.functional as F

        sched, name = self.cfg.disc_schedule(), self.variant
        acc_before = self.accuracy(gen)
        loss = torch.zeros(())
        for _ in range(sched.steps):
            ie = torch.randint(len(self.expert), (sched.batch_size,), generator=self.rng)
            ig = torch.randint(len(pool), (sched.batch_size,), generator=self.rng)
            le = self.logits(self.expert.take(ie))
            lg = self.logits(pool.take(ig))
            loss = F.binary_cross_entropy_with_logits(
                le, torch.ones_like(le)
            ) + F.binary_cross_entropy_with_logits(lg, torch.zeros_like(lg))
            if not bool(torch.isfinite(loss)):
                raise DriveILError(
                    f"{name}: non-finite discriminator loss at round {it + 1}; lower lr "
                    "(training stopped, nothing was saved)"
                )
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
        return {
            "disc_accuracy": acc_before,
            "disc_accuracy_after": self.accuracy(gen),
            "disc_loss": float(loss.detach()),
        }

    def accuracy(self, gen: Transitions) -> float:
        """:func:`accuracy` on all demonstrated transitions and ``gen``."""
        return accuracy(self.variant, self.d, self.h, self.expert, gen, self.cfg.discount())


def discriminator(cfg: AdversarialConfig, trajs: Any, seed: int) -> Discriminator:
    """A fresh :class:`Discriminator` for the demonstrations ``trajs``: its networks initialized
    from ``seed`` (the caller's torch state untouched), their inputs standardized over the
    demonstrated features (and observations), Adam at the schedule's ``lr`` and
    ``weight_decay``."""
    import numpy as np
    import torch

    from drive_il.algos.reward import sampling as smp
    from drive_il.algos.reward.nets import reward_net

    demo_acts = np.concatenate([tr.acts for tr in trajs])
    expert = transitions(trajs, np.zeros(len(demo_acts)))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        d = reward_net(tuple(int(x) for x in cfg.hidden_sizes), cfg.reward_bound)
        h = None
        params = list(d.parameters())
        if cfg.variant == "airl":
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
    opt = torch.optim.Adam(params, lr=cfg.disc_schedule().lr, weight_decay=cfg.weight_decay)
    return Discriminator(cfg, d, h, opt, torch.Generator().manual_seed(seed), expert)


def replay_pool(cfg: AdversarialConfig, buffer: list[Transitions]) -> Transitions:
    """The generator transitions the discriminator trains on: the last ``replay_iterations``
    rounds' (0: all)."""
    keep = buffer[-cfg.replay_iterations :] if cfg.replay_iterations else buffer
    return Transitions.concat(keep)


def announce(name: str, rec: dict[str, Any], rounds: int) -> None:
    """One stderr line per round (with progress on)."""
    import sys

    ret, crash = rec["sample_return"], rec["sample_crash_rate"]
    gen = "-" if ret is None else f"{ret:.2f}, crash {crash:.2f}"
    print(
        f"[{name}] round {rec['iteration']}/{rounds}: D accuracy {rec['disc_accuracy']:.3f} -> "
        f"{rec['disc_accuracy_after']:.3f}, generator return {gen}, env steps "
        f"{rec['env_steps']}",
        file=sys.stderr,
    )
