"""Maximum-entropy inverse RL on the TTC-grid MDP (Ziebart et al. 2008; deep: Wulfmeier et al.
2015).

Model
-----
Every demonstrated state ``s_t`` comes with its own small MDP: the TTC grid (speed index, lane,
time) that the planner builds at that state, with highway-env's known deterministic transition
model. :func:`build_grid_demos` re-simulates each demonstration from its seed and actions
(``reset(seed)`` + replaying ``acts`` is exact) and stores, per state, the grid features
``phi_grid (V, L, T, A, k)`` (:func:`drive_il.features.grid_features`), the next-state table, the
done mask (a certain collision or the last time cell, as :meth:`TTCPlanner.grid_values` builds
it), the root index ``(speed_index, target lane, time 0)`` and the demonstrated action. This is
the only environment cost of training; it is paid once per dataset.

Reward and soft value iteration
-------------------------------
``r_theta(phi)`` is a torch module made by :func:`reward_model`: an MLP (``model="deep"``) or a
linear map (``model="linear"``, the classic baseline) behind the same input standardization and
the same output bound ``B tanh(raw / B)`` -- one code path for both. Soft value iteration runs
batched over many demonstrated states (:func:`soft_value_iteration`)::

    Q(s, a) = r(phi(s, a)) + gamma (1 - done(s')) V(s'),   V(s) = tau logsumexp_a Q(s, a) / tau
    pi(a | s) = exp((Q(s, a) - V(s)) / tau)

``T`` sweeps are exact since the time index grows every step.

Objective and gradients
-----------------------
**Training uses autograd**: it maximizes the mean log-likelihood of the demonstrated action at
each state's root under the soft-optimal policy of that state's grid MDP,
``log pi(a_t | root_t)``, differentiated through soft value iteration (works for any reward
model). Actions that lead to the same grid successor from the root (e.g. LANE_LEFT in the
leftmost lane and IDLE) have equal Q-values; the reported likelihood is that of the
demonstrated action's class (their summed probability), which has the same gradient.
A small L2 penalty on the reward values (``reward_l2``), the output bound, Adam's weight decay
and gradient clipping keep training finite; a non-finite loss, reward or gradient raises
:class:`~drive_il.envs.DriveILError` (never continues silently).

With ``lookahead_likelihood`` the action values are those the policy decides on: the planner's
``Q_look(a) = sum_{k < n_a} gamma^k r(phi_k(a)) + gamma^{n_a} V_soft(end_a)`` (its candidate's
simulated steps, stored once per dataset by :func:`build_grid_demos`, then the soft grid value
where the rollout ends; the absorbing value after a crash), so the likelihood is that of the
demonstrations under a Boltzmann version of the very planner the reward will drive
(:func:`lookahead_q_values`; a test checks it equals :meth:`TTCPlanner.lookahead_q` with the hard
grid value). Demonstrated choices that only the expert's lookahead explains then constrain the
reward too.

The classic MaxEnt gradient for a linear reward -- demonstration feature counts minus the
expected feature counts of the soft policy, from forward state-visitation frequencies
(:func:`expected_feature_counts`) -- is :func:`maxent_path_gradient` (a full demonstrated path,
Ziebart's form) and :func:`root_action_gradient` (the one-step root objective above, where the
demonstration's counts are ``phi(root, a)`` plus the soft policy's discounted counts from the
successor). The unit tests check that both equal the autograd gradient exactly where the
identity holds (``gamma = 1`` for full paths; any ``gamma`` for the root objective).

Policy
------
The learned reward, as a numpy callable (:class:`LearnedReward`, features ``(..., k)`` ->
rewards ``(...)``), parameterizes the same planner as the expert:
``TTCPlanner(learned_reward, cfg.policy_planner())`` -- the expert's grid value iteration plus
lookahead, hard argmax (or a softmax with ``cfg.planner.temperature``).

Terminal states
---------------
The planner values a done successor at 0 (a crash ends the episode). In a soft MDP that also
forfeits the entropy bonus ``tau log|A|`` a step, so the soft model prefers staying alive
whatever the reward, and the likelihood leaves the reward's level free: trained that way, a deep
reward came out negative on every demonstrated step, and the hard planner then preferred to
crash. Training therefore gives done successors the soft value of an absorbing zero-reward state,
``tau log|A| / (1 - gamma)`` (``absorbing_entropy``, a constant: the gradients above are
unchanged), so that terminating costs exactly the reward that would have followed, as it does
for the planner.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from drive_il.envs import get_preset, make_env
from drive_il.errors import DriveILError
from drive_il.features import grid_features, ttc_grid
from drive_il.planners.ttc_vi import (
    PlannerConfig,
    TTCPlanner,
    candidate_groups,
    grid_transitions,
    lookahead_rollouts,
)
from drive_il.policies import plain
from drive_il.spaces import N_ACTIONS, N_FEATURES, REWARD_FEATURES
from drive_il.types import Trajectory

KIND = "maxent"
ARCH_FAMILY = "drive_il-maxent-reward"
MODELS: tuple[Literal["deep", "linear"], ...] = ("deep", "linear")


# -- configuration -------------------------------------------------------------------------------
def _default_planner() -> PlannerConfig:
    return PlannerConfig(gamma=0.9, lookahead_steps=3, lookahead_radius=50.0)


@dataclasses.dataclass(frozen=True)
class MaxEntConfig:
    """MaxEnt IRL hyperparameters."""

    model: Literal["deep", "linear"] = "deep"
    """Reward model: ``deep`` (MLP over the features) or ``linear`` (``w . phi + b``)."""
    hidden_sizes: tuple[int, ...] = (32,)
    """Widths of the deep reward's hidden layers (ReLU); ignored by the linear reward. With the
    weight decay below, chosen on validation rollouts (50 demonstrations, seeds 200000-200039,
    disjoint from demonstrations and evaluation): (64, 64) with 1e-4 crashed in 15 % of them,
    (32,) with 1e-3 in 2.5 %, as the linear reward; on held-out seeds 22 % and 8 %
    (``reports/maxent-50``, ``reports/maxent-50-h32``). On the same validation seeds (training
    seeds 0 and 1): one layer of 16 or 32 with weight decay 1e-3 to 1e-2 crashed in 2.5-5 %,
    (32, 32) in 12.5-20 %. The deeper the MLP, the better it fits the demonstrations and the
    worse it extrapolates to the states the planner's lookahead visits."""
    lr: float = 3e-3
    """Adam learning rate."""
    weight_decay: float = 1e-3
    """Adam weight decay (L2 on the parameters)."""
    epochs: int = 40
    """Passes over the demonstrated states."""
    batch_size: int = 128
    """Demonstrated states (grid MDPs) per gradient step."""
    gamma: float = 0.9
    """Discount of the soft value iteration."""
    temperature: float = 1.0
    """Temperature tau of the soft value iteration and of the soft-optimal policy."""
    reward_bound: float = 10.0
    """Output bound B: ``r = B tanh(raw / B)`` (0: unbounded)."""
    reward_l2: float = 1e-3
    """Penalty on the mean squared reward over the batch's grid entries (reward scale)."""
    linear_skip: bool = False
    """Deep reward only: ``f(z) = w . z + b + g(z)`` -- a linear map beside the MLP ``g`` -- so the
    deep model contains the linear one, and ``residual_l2`` can hold the nonlinear part to what
    the demonstrations support."""
    residual_l2: float = 0.0
    """Penalty on the mean squared MLP part ``g`` over the batch's grid entries (with
    ``linear_skip``): 0 leaves ``g`` free, a large value fits the linear reward."""
    max_grad_norm: float = 10.0
    """Gradients are clipped to this global norm (0: no clipping); the norm before clipping is
    the one logged."""
    preset: str = "fast"
    """Environment preset the demonstrations were recorded on (to re-simulate them)."""
    planner: PlannerConfig = dataclasses.field(default_factory=_default_planner)
    """Planner of the resulting policy (the expert's planner, scoring with the learned reward)."""
    absorbing_entropy: bool = True
    """In training, done successors (a certain collision, the grid's horizon) keep the soft value
    of an absorbing zero-reward state, ``tau log|A| / (1 - gamma)``, instead of 0. With 0,
    terminating also forfeits the entropy bonus (``tau log|A|`` a step), so the soft model values
    staying alive whatever the reward and the reward's level drifts (measured: a deep reward
    negative on every demonstrated step, which a hard planner crashes with). With the absorbing
    value the level means what it means to the planner: living pays iff the reward is > 0."""
    soft_planning: bool = False
    """The policy's grid value iteration is soft at ``temperature`` (as in training without
    ``absorbing_entropy``) instead of ``planner.soft_vi``."""
    lookahead_likelihood: bool = False
    """Explain each demonstrated action with the values the policy will decide on: the planner's
    lookahead ``Q_look(a)`` (the candidate's simulated steps, stored once per dataset, then the
    soft grid value where it ends; see :func:`lookahead_q_values`) instead of the grid
    root's soft Q. The demonstrator's choices that only its lookahead explains (a lane change
    that the grid calls safe but the simulation shows crashing) then constrain the reward.
    Measured on 50 demonstrations (deep reward, training seed 0): training accuracy 0.98 against
    0.80; validation seeds 200000-200099 return 26.14 vs 25.99, crashes 3/100 both; held-out
    (``reports/maxent-50-lookahead`` vs ``reports/maxent-50-h32``) 26.07 vs 24.96, crash 2 % vs
    8 %, reward-quality Spearman 0.98 vs 0.77. The linear reward does worse with it (validation
    crashes 3/40 vs 1/40, held-out 7 % vs 4 %). Off by default: validation does not separate the
    deep variants, and the held-out difference was seen before any choice."""

    def policy_planner(self) -> PlannerConfig:
        """The planner configuration the IRL policy uses."""
        if self.soft_planning:
            return dataclasses.replace(self.planner, soft_vi=float(self.temperature))
        return self.planner

    @classmethod
    def fast(cls) -> MaxEntConfig:
        """Tiny preset for tests."""
        return cls(hidden_sizes=(16, 16), epochs=3, batch_size=32, preset="tiny")

    def validate(self) -> None:
        if self.model not in MODELS:
            raise DriveILError(f"unknown reward model {self.model!r}; choose from {MODELS}")
        if self.model == "deep" and (
            not self.hidden_sizes or any(int(h) < 1 for h in self.hidden_sizes)
        ):
            raise DriveILError(f"hidden_sizes must be positive widths, got {self.hidden_sizes}")
        if not (self.lr > 0 and self.weight_decay >= 0 and self.reward_l2 >= 0):
            raise DriveILError("lr must be > 0, weight_decay and reward_l2 >= 0")
        if self.residual_l2 < 0 or (self.residual_l2 > 0 and not self.linear_skip):
            raise DriveILError("residual_l2 must be >= 0 and needs linear_skip")
        if self.epochs < 1 or self.batch_size < 1:
            raise DriveILError("epochs and batch_size must be >= 1")
        if not 0.0 <= self.gamma <= 1.0:
            raise DriveILError(f"gamma must lie in [0, 1], got {self.gamma}")
        if not self.temperature > 0:
            raise DriveILError(f"temperature must be > 0, got {self.temperature}")
        if self.absorbing_entropy and self.gamma >= 1.0:
            raise DriveILError("absorbing_entropy needs gamma < 1")
        if self.lookahead_likelihood and self.planner.lookahead_steps < 1:
            raise DriveILError("lookahead_likelihood needs a planner with lookahead_steps >= 1")
        if self.reward_bound < 0 or self.max_grad_norm < 0:
            raise DriveILError("reward_bound and max_grad_norm must be >= 0")
        get_preset(self.preset)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (lists, not tuples) that survives ``torch.load(weights_only=True)``."""
        d = dataclasses.asdict(self)
        d["hidden_sizes"] = [int(h) for h in self.hidden_sizes]
        d["planner"] = dataclasses.asdict(self.planner)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> MaxEntConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        if "hidden_sizes" in kw:
            kw["hidden_sizes"] = tuple(int(h) for h in kw["hidden_sizes"])
        if isinstance(kw.get("planner"), dict):
            pnames = {f.name for f in dataclasses.fields(PlannerConfig)}
            kw["planner"] = PlannerConfig(**{k: v for k, v in kw["planner"].items() if k in pnames})
        return cls(**kw)


# -- grid MDPs of the demonstrated states --------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class LookaheadDemos:
    """:class:`~drive_il.planners.ttc_vi.Rollouts` of N demonstrated states, stacked: ``phi``
    (N, A, K, k) float32, ``steps`` / ``end`` / ``rep`` (N, A) int64, ``crashed`` (N, A) bool.
    The rollouts do not depend on the reward, so they are simulated once per dataset."""

    phi: torch.Tensor
    steps: torch.Tensor
    crashed: torch.Tensor
    end: torch.Tensor
    rep: torch.Tensor
    radius: float
    """The planner's ``lookahead_radius``."""

    @property
    def steps_per_rollout(self) -> int:
        """The planner's ``lookahead_steps`` K."""
        return int(self.phi.shape[2])

    def select(self, idx: torch.Tensor) -> LookaheadDemos:
        return dataclasses.replace(
            self,
            phi=self.phi[idx],
            steps=self.steps[idx],
            crashed=self.crashed[idx],
            end=self.end[idx],
            rep=self.rep[idx],
        )


@dataclasses.dataclass(frozen=True, eq=False)
class GridDemos:
    """One TTC-grid MDP per demonstrated state (N states, S = V*L*T grid states, A actions).

    ``phi`` (N, V, L, T, A, k) float32 grid features; ``next_state`` (N, S, A) raveled successor;
    ``done`` (N, S) absorbing successors; ``root`` (N,) raveled root ``(speed, target lane, 0)``;
    ``acts`` (N,) demonstrated actions; ``episode`` / ``step`` (N,) where each state comes from.
    """

    phi: torch.Tensor
    next_state: torch.Tensor
    done: torch.Tensor
    root: torch.Tensor
    acts: torch.Tensor
    episode: torch.Tensor
    step: torch.Tensor
    preset: str
    seeds: tuple[int, ...]
    lookahead: LookaheadDemos | None = None
    """The planner's lookahead rollouts of every action from every state (optional)."""

    def __post_init__(self) -> None:
        n = int(self.acts.shape[0])
        if (
            self.phi.ndim != 6
            or self.phi.shape[0] != n
            or self.phi.shape[-2:]
            != (
                N_ACTIONS,
                N_FEATURES,
            )
        ):
            raise DriveILError(
                f"grid features must have shape (N, V, L, T, {N_ACTIONS}, {N_FEATURES}), got "
                f"{tuple(self.phi.shape)} for N={n}"
            )
        s = int(np.prod(self.phi.shape[1:4]))
        for name, t, shape in (
            ("next_state", self.next_state, (n, s, N_ACTIONS)),
            ("done", self.done, (n, s)),
            ("root", self.root, (n,)),
            ("episode", self.episode, (n,)),
            ("step", self.step, (n,)),
        ):
            if tuple(t.shape) != shape:
                raise DriveILError(f"grid {name} has shape {tuple(t.shape)}, expected {shape}")
        if n == 0:
            raise DriveILError("empty dataset: no demonstrated states to learn from")
        if self.lookahead is not None and self.lookahead.phi.shape[0] != n:
            raise DriveILError(
                f"lookahead rollouts cover {self.lookahead.phi.shape[0]} states, expected {n}"
            )

    def __len__(self) -> int:
        return int(self.acts.shape[0])

    @property
    def grid_shape(self) -> tuple[int, int, int]:
        v, lanes, t = self.phi.shape[1:4]
        return int(v), int(lanes), int(t)

    def flat_phi(self, idx: torch.Tensor | slice = slice(None)) -> torch.Tensor:
        """Features (B, S, A, k) of the selected states."""
        p = self.phi[idx]
        return p.reshape(p.shape[0], -1, N_ACTIONS, N_FEATURES)

    def action_classes(self) -> torch.Tensor:
        """(N, A) bool: actions with the demonstrated action's grid successor from the root."""
        succ = self.next_state[torch.arange(len(self)), self.root]  # (N, A)
        demo = succ.gather(1, self.acts[:, None])
        return succ == demo


def _check_demo(tr: Any, i: int) -> None:
    seed = getattr(tr, "seed", None)
    acts = getattr(tr, "acts", None)
    if seed is None or isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise DriveILError(
            f"demonstration {i} has no integer reset seed: MaxEnt IRL re-simulates each "
            "demonstration from its seed and actions to rebuild the grid MDPs"
        )
    if int(seed) < 0:
        raise DriveILError(f"demonstration {i} has a negative seed ({seed}); cannot re-simulate")
    if acts is None or np.asarray(acts).ndim != 1:
        raise DriveILError(f"demonstration {i} (seed {seed}) has no action sequence")
    feats = getattr(tr, "features", None)
    if feats is None or np.asarray(feats).shape != (len(acts), N_FEATURES):
        raise DriveILError(
            f"demonstration {i} (seed {seed}) lacks per-step features to check the re-simulation"
        )


def build_grid_demos(
    demos: Sequence[Trajectory],
    preset: str = "fast",
    *,
    lookahead: PlannerConfig | None = None,
    progress: bool = False,
) -> GridDemos:
    """Re-simulate every demonstration from ``reset(seed)`` + its actions and record the grid MDP
    of each visited state (see :class:`GridDemos`) and, with a ``lookahead`` planner
    configuration, its lookahead rollouts (:class:`LookaheadDemos`; they run on copies and leave
    the replay untouched). Checks that the replay reproduces the stored features step by step (a
    wrong preset or seed raises :class:`DriveILError`)."""
    demos = list(demos)
    if not demos:
        raise DriveILError("empty dataset: no demonstrations")
    for i, tr in enumerate(demos):
        _check_demo(tr, i)
    if sum(len(tr.acts) for tr in demos) == 0:
        raise DriveILError("empty dataset: no demonstration steps to learn from")
    from drive_il.features import reward_features

    p = get_preset(preset)
    env = make_env(p, obs_type="ttc")
    phis, nxts, dones, roots, acts, eps, steps = [], [], [], [], [], [], []
    rollouts = []
    it: Any = enumerate(demos)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, total=len(demos), desc="rebuild grid MDPs", unit="ep", leave=False)
    shape0: tuple[int, int, int] | None = None
    try:
        for i, tr in it:
            env.reset(seed=int(tr.seed))
            u: Any = env.unwrapped
            for t, a in enumerate(np.asarray(tr.acts, dtype=int)):
                grid = ttc_grid(u)
                shape = (int(grid.shape[0]), int(grid.shape[1]), int(grid.shape[2]))
                if shape0 is None:
                    shape0 = shape
                elif shape != shape0:
                    raise DriveILError(
                        f"demonstration {i} (seed {tr.seed}): grid shape {shape} differs from "
                        f"{shape0}; demonstrations must come from one preset"
                    )
                nxt = grid_transitions(shape)
                phi = grid_features(u, grid, nxt)
                n_v, n_l, n_t = shape
                t_idx = np.broadcast_to(np.arange(n_t), shape).reshape(-1)
                done = (grid.reshape(-1) >= 1.0) | (t_idx == n_t - 1)
                h = int(np.clip(u.vehicle.speed_index, 0, n_v - 1))
                lane = int(np.clip(u.vehicle.target_lane_index[2], 0, n_l - 1))
                if lookahead is not None:
                    rollouts.append(lookahead_rollouts(u, lookahead, shape, candidate_groups(u)))
                phis.append(phi.astype(np.float32))
                nxts.append(nxt.reshape(-1, N_ACTIONS))
                dones.append(done)
                roots.append(np.ravel_multi_index((h, lane, 0), shape))
                acts.append(int(a))
                eps.append(i)
                steps.append(t)
                prev_lane = int(u.vehicle.target_lane_index[2])
                _, _, term, trunc, _ = env.step(int(a))
                f = reward_features(u, int(a), prev_lane)
                if not np.allclose(f, tr.features[t], atol=1e-6, equal_nan=True):
                    raise DriveILError(
                        f"re-simulating demonstration {i} (seed {tr.seed}) on preset "
                        f"{p.name!r} diverged at step {t}: wrong preset, seed or actions"
                    )
                if (term or trunc) and t < len(tr.acts) - 1:
                    raise DriveILError(
                        f"re-simulating demonstration {i} (seed {tr.seed}) on preset "
                        f"{p.name!r} ended at step {t} of {len(tr.acts)}: wrong preset or seed"
                    )
    finally:
        env.close()
    phi_all = np.stack(phis)
    if not np.isfinite(phi_all).all():
        raise DriveILError("non-finite grid features in the rebuilt MDPs")
    look = None
    if lookahead is not None:
        look = LookaheadDemos(
            phi=torch.from_numpy(np.stack([r.phi for r in rollouts]).astype(np.float32)),
            steps=torch.from_numpy(np.stack([r.steps for r in rollouts])),
            crashed=torch.from_numpy(np.stack([r.crashed for r in rollouts])),
            end=torch.from_numpy(np.stack([r.end for r in rollouts])),
            rep=torch.from_numpy(np.stack([r.rep for r in rollouts])),
            radius=float(lookahead.lookahead_radius),
        )
    return GridDemos(
        phi=torch.from_numpy(phi_all),
        next_state=torch.from_numpy(np.stack(nxts).astype(np.int64)),
        done=torch.from_numpy(np.stack(dones)),
        root=torch.tensor(roots, dtype=torch.int64),
        acts=torch.tensor(acts, dtype=torch.int64),
        episode=torch.tensor(eps, dtype=torch.int64),
        step=torch.tensor(steps, dtype=torch.int64),
        preset=p.name,
        seeds=tuple(int(tr.seed) for tr in demos),
        lookahead=look,
    )


# -- reward models -------------------------------------------------------------------------------
class RewardNet(nn.Module):
    """``r(phi) = B tanh(f((phi - mean) / std) / B)`` with ``f`` an MLP or a linear map, or (with
    ``linear_skip``) an MLP plus a linear map: ``f(z) = g(z) + w . z + b``."""

    phi_mean: torch.Tensor
    phi_std: torch.Tensor

    def __init__(
        self,
        n_features: int,
        hidden_sizes: Sequence[int],
        bound: float = 0.0,
        linear_skip: bool = False,
    ) -> None:
        super().__init__()
        self.register_buffer("phi_mean", torch.zeros(n_features))
        self.register_buffer("phi_std", torch.ones(n_features))
        self.bound = float(bound)
        layers: list[nn.Module] = []
        d = n_features
        for h in hidden_sizes:
            layers += [nn.Linear(d, int(h)), nn.ReLU()]
            d = int(h)
        layers.append(nn.Linear(d, 1))
        self.net = nn.Sequential(*layers)
        self.skip = nn.Linear(n_features, 1) if linear_skip else None

    def _z(self, phi: torch.Tensor) -> torch.Tensor:
        return (phi - self.phi_mean) / self.phi_std

    def residual(self, phi: torch.Tensor) -> torch.Tensor:
        """The MLP part ``g`` alone (all of ``f`` without ``linear_skip``)."""
        return self.net(self._z(phi)).squeeze(-1)

    def raw(self, phi: torch.Tensor) -> torch.Tensor:
        if self.skip is None:
            return self.residual(phi)
        z = self._z(phi)
        return (self.net(z) + self.skip(z)).squeeze(-1)

    def forward(self, phi: torch.Tensor) -> torch.Tensor:
        r = self.raw(phi)
        if self.bound > 0:
            r = self.bound * torch.tanh(r / self.bound)
        return r


def reward_model(cfg: MaxEntConfig, n_features: int = N_FEATURES) -> RewardNet:
    """The reward factory: the deep and the linear reward are one module type (the linear one has
    no hidden layer), so training, checkpoints and inference share one code path."""
    if cfg.model == "linear":
        return RewardNet(n_features, (), cfg.reward_bound)
    return RewardNet(n_features, tuple(cfg.hidden_sizes), cfg.reward_bound, cfg.linear_skip)


class LearnedReward:
    """A trained :class:`RewardNet` as a numpy :data:`~drive_il.planners.RewardFn`:
    features ``(..., k)`` -> rewards ``(...)`` (float64). Inference runs in numpy (the planner
    calls it on single feature vectors in its lookahead); it pickles as plain arrays."""

    def __init__(self, net: RewardNet) -> None:
        sd = {k: v.detach().double().numpy().copy() for k, v in net.state_dict().items()}
        self.mean = sd["phi_mean"]
        self.std = sd["phi_std"]
        self.bound = float(net.bound)

        def arrays(m: nn.Linear) -> tuple[np.ndarray, np.ndarray]:
            return (
                m.weight.detach().double().numpy().T.copy(),
                m.bias.detach().double().numpy().copy(),
            )

        self.layers = [arrays(m) for m in net.net if isinstance(m, nn.Linear)]
        self.skip = None if net.skip is None else arrays(net.skip)

    @property
    def is_linear(self) -> bool:
        return len(self.layers) == 1 and self.skip is None

    def linear_weights(self) -> dict[str, float]:
        """For a linear reward: the weight of each raw feature (standardization folded in),
        plus ``bias``."""
        if not self.is_linear:
            raise DriveILError("linear_weights: the reward is not linear")
        w, b = self.layers[0]
        wf = w[:, 0] / self.std
        out = {n: float(x) for n, x in zip(REWARD_FEATURES, wf)}
        out["bias"] = float(b[0] - (self.mean / self.std) @ w[:, 0])
        return out

    def __call__(self, phi: np.ndarray) -> np.ndarray:
        z = (np.asarray(phi, dtype=np.float64) - self.mean) / self.std
        x = z
        for j, (w, b) in enumerate(self.layers):
            x = x @ w + b
            if j < len(self.layers) - 1:
                x = np.maximum(x, 0.0)
        if self.skip is not None:
            x = x + z @ self.skip[0] + self.skip[1]
        r = x[..., 0]
        if self.bound > 0:
            r = self.bound * np.tanh(r / self.bound)
        return r


# -- soft value iteration and feature expectations (pure functions) ------------------------------
def _gather_next(v: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
    """``v[b, next_state[b, s, a]]``: (B, S) values at (B, S, A) successors."""
    b, s, a = next_state.shape
    return v.gather(1, next_state.reshape(b, s * a)).reshape(b, s, a)


def soft_value_iteration(
    rewards: torch.Tensor,
    next_state: torch.Tensor,
    done: torch.Tensor,
    gamma: float,
    temperature: float,
    n_sweeps: int,
    absorbing_value: float = 0.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Batched soft value iteration of deterministic MDPs.

    ``rewards`` (B, S, A) is ``R(s, a)``, ``next_state`` (B, S, A) the successor index,
    ``done`` (B, S) marks absorbing successors. Returns ``Q (B, S, A)`` and ``V (B, S)`` with
    ``Q = R + gamma ((1 - done[s']) V[s'] + done[s'] V_abs)`` and ``V = tau logsumexp(Q / tau)``;
    differentiable. ``V_abs`` (``absorbing_value``) is a constant: 0 as in the planner, or
    :func:`absorbing_soft_value` (see :attr:`MaxEntConfig.absorbing_entropy`).
    """
    d = _gather_next(done.to(rewards.dtype), next_state)
    cont = gamma * (1.0 - d)
    base = rewards + (gamma * absorbing_value) * d if absorbing_value else rewards
    v = rewards.new_zeros(rewards.shape[:2])
    q = base
    for _ in range(n_sweeps):
        q = base + cont * _gather_next(v, next_state)
        v = temperature * torch.logsumexp(q / temperature, dim=-1)
    return q, v


def absorbing_soft_value(gamma: float, temperature: float, n_actions: int = N_ACTIONS) -> float:
    """Soft value of an absorbing zero-reward state: ``tau log |A| / (1 - gamma)`` (the entropy
    bonus it keeps collecting)."""
    if gamma >= 1.0:
        raise DriveILError("an absorbing soft value needs gamma < 1")
    return float(temperature * math.log(n_actions) / (1.0 - gamma))


def soft_policy(q: torch.Tensor, v: torch.Tensor, temperature: float) -> torch.Tensor:
    """``log pi(a | s) = (Q(s, a) - V(s)) / tau``: (B, S, A)."""
    return (q - v[..., None]) / temperature


def expected_feature_counts(
    log_pi: torch.Tensor,
    phi: torch.Tensor,
    next_state: torch.Tensor,
    done: torch.Tensor,
    start: torch.Tensor,
    gamma: float,
    n_steps: int,
) -> torch.Tensor:
    """Discounted expected feature counts ``E_pi[sum_t gamma^t phi(s_t, a_t) | s_0 ~ start]`` from
    forward state-visitation frequencies: ``D_0 = start``,
    ``D_{t+1}(s') = gamma sum_{s,a: s'=next(s,a)} D_t(s) pi(a|s) (1 - done(s'))``.

    ``log_pi`` (B, S, A), ``phi`` (B, S, A, k), ``start`` (B, S) a distribution; returns (B, k).
    """
    pi = log_pi.exp()
    b, s, a = pi.shape
    cont = 1.0 - _gather_next(done.to(pi.dtype), next_state)
    d = start.to(pi.dtype)
    mu = phi.new_zeros((b, phi.shape[-1]))
    for _ in range(n_steps):
        flow = d[..., None] * pi  # (B, S, A)
        mu = mu + torch.einsum("bsa,bsak->bk", flow, phi)
        w = (gamma * flow * cont).reshape(b, s * a)
        d = d.new_zeros((b, s)).scatter_add(1, next_state.reshape(b, s * a), w)
    return mu


def demo_feature_counts(
    phi: torch.Tensor, next_state: torch.Tensor, root: int, actions: Sequence[int], gamma: float
) -> torch.Tensor:
    """``sum_t gamma^t phi(s_t, a_t)`` along a demonstrated path from ``root`` in one MDP:
    ``phi`` (S, A, k), ``next_state`` (S, A)."""
    s = int(root)
    mu = phi.new_zeros(phi.shape[-1])
    disc = 1.0
    for a in actions:
        mu = mu + disc * phi[s, int(a)]
        disc *= gamma
        s = int(next_state[s, int(a)])
    return mu


def _one_hot(idx: torch.Tensor, n: int, dtype: torch.dtype) -> torch.Tensor:
    return torch.zeros((idx.shape[0], n), dtype=dtype).scatter_(1, idx[:, None], 1.0)


def maxent_path_gradient(
    phi: torch.Tensor,
    next_state: torch.Tensor,
    done: torch.Tensor,
    root: int,
    actions: Sequence[int],
    log_pi: torch.Tensor,
    gamma: float,
    temperature: float,
    n_steps: int,
) -> torch.Tensor:
    """Ziebart's gradient for a linear reward ``w . phi`` and one demonstrated path in one MDP:
    ``(mu_demo - mu_pi) / tau`` (demonstration feature counts minus the soft policy's expected
    counts from the path's start). Equals ``d/dw sum_t log pi(a_t | s_t)`` exactly when
    ``gamma = 1`` and the path runs until the MDP ends (its last successor is absorbing).

    ``phi`` (S, A, k), ``next_state`` (S, A), ``done`` (S,), ``log_pi`` (S, A); returns (k,).
    """
    mu_d = demo_feature_counts(phi, next_state, root, actions, gamma)
    start = _one_hot(torch.tensor([int(root)]), phi.shape[0], phi.dtype)
    mu_e = expected_feature_counts(
        log_pi[None], phi[None], next_state[None], done[None], start, gamma, n_steps
    )[0]
    return (mu_d - mu_e) / temperature


def root_action_gradient(
    phi: torch.Tensor,
    next_state: torch.Tensor,
    done: torch.Tensor,
    root: torch.Tensor,
    acts: torch.Tensor,
    log_pi: torch.Tensor,
    gamma: float,
    temperature: float,
    n_steps: int,
) -> torch.Tensor:
    """The classic form of the training objective's gradient for a linear reward ``w . phi``:
    per state, ``d/dw log pi(a | root) = (mu_demo - mu_pi(root)) / tau`` where the demonstration's
    counts are ``phi(root, a) + gamma (1 - done(s_1)) mu_pi(s_1)`` (the demonstrated first step,
    then the soft policy) and ``mu_pi`` are expected counts from forward visitation frequencies.
    Exact for any ``gamma``. Batched: ``phi`` (B, S, A, k), ``next_state`` (B, S, A), ``done``
    (B, S), ``root``/``acts`` (B,), ``log_pi`` (B, S, A); returns the per-state gradients (B, k).
    """
    b, s, _ = log_pi.shape
    ar = torch.arange(b)
    s1 = next_state[ar, root, acts]
    start = torch.cat([_one_hot(root, s, phi.dtype), _one_hot(s1, s, phi.dtype)])
    mu = expected_feature_counts(
        torch.cat([log_pi, log_pi]),
        torch.cat([phi, phi]),
        torch.cat([next_state, next_state]),
        torch.cat([done, done]),
        start,
        gamma,
        n_steps,
    )
    mu_root, mu_s1 = mu[:b], mu[b:]
    cont = gamma * (1.0 - done[ar, s1].to(phi.dtype))
    mu_demo = phi[ar, root, acts] + cont[:, None] * mu_s1
    return (mu_demo - mu_root) / temperature


# -- training ------------------------------------------------------------------------------------
@dataclasses.dataclass
class MaxEntResult:
    """A learned reward, the IRL policy that plans with it, and the learning curve."""

    reward: LearnedReward
    """The learned reward as a numpy ``RewardFn`` (features (..., k) -> rewards (...))."""
    net: RewardNet
    config: MaxEntConfig
    history: dict[str, Any]
    """Per epoch ``log_lik`` (mean log-likelihood of the demonstrated action class at the root),
    ``accuracy`` (greedy grid action in the demonstrated class), ``loss``, ``grad_norm`` (mean
    global norm before clipping), ``reward_std``, ``wall_time_s`` (cumulative); plus
    ``n_states, n_episodes, build_time_s, train_time_s``."""

    def policy(self, name: str | None = None, planner: PlannerConfig | None = None) -> TTCPlanner:
        """The IRL policy: the planner with the learned reward."""
        return TTCPlanner(
            self.reward,
            planner or self.config.policy_planner(),
            name=name or f"maxent-{self.config.model}",
        )

    def payload(self, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        return {
            "name": f"maxent-{self.config.model}",
            "arch": {
                "family": ARCH_FAMILY,
                "n_features": N_FEATURES,
                "features": list(REWARD_FEATURES),
                "model": self.config.model,
                "hidden_sizes": [int(h) for h in self.net_hidden()],
                "bound": float(self.net.bound),
                "linear_skip": self.net.skip is not None,
            },
            "config": self.config.to_dict(),
            "state_dict": {k: v.detach().clone() for k, v in self.net.state_dict().items()},
            "history": plain(self.history),
            "extra": plain(extra or {}),
        }

    def net_hidden(self) -> list[int]:
        return [m.out_features for m in list(self.net.net)[:-1] if isinstance(m, nn.Linear)]

    def save(self, path: str | Path, extra: dict[str, Any] | None = None) -> Path:
        """Write a checkpoint (kind ``maxent``; loads with ``weights_only=True``)."""
        from drive_il.policies import save_checkpoint

        return save_checkpoint(path, KIND, self.payload(extra))

    def summary(self) -> dict[str, Any]:
        h = self.history
        return {
            "model": self.config.model,
            "epochs": len(h["log_lik"]),
            "n_states": h["n_states"],
            "n_episodes": h["n_episodes"],
            "final_log_lik": h["log_lik"][-1],
            "final_accuracy": h["accuracy"][-1],
            "final_grad_norm": h["grad_norm"][-1],
            "build_time_s": h["build_time_s"],
            "train_time_s": h["train_time_s"],
        }


def _class_likelihood(
    log_pi: torch.Tensor, q: torch.Tensor, classes: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``log sum_{a in class} pi(a)`` (B,) and whether ``argmax q`` is in the class (B,), from
    the policy's log-probabilities ``log_pi`` and action values ``q`` (B, A) and the demonstrated
    class ``classes`` (B, A) bool."""
    ll = torch.logsumexp(log_pi.masked_fill(~classes, -math.inf), dim=-1)
    hit = classes.gather(1, q.argmax(-1, keepdim=True))[:, 0]
    return ll, hit


def root_log_likelihood(
    net: nn.Module,
    phi: torch.Tensor,
    next_state: torch.Tensor,
    done: torch.Tensor,
    root: torch.Tensor,
    classes: torch.Tensor,
    gamma: float,
    temperature: float,
    n_sweeps: int,
    absorbing_value: float = 0.0,
    lookahead: tuple[LookaheadDemos, torch.Tensor] | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-state log-likelihood (B,) of the demonstrated action class under the soft policy,
    whether the greedy action falls in the class (B,), and the grid rewards (B, S, A).

    The action values are the soft grid Q at the root, or with ``lookahead`` = (rollouts of the
    batch, demonstrated actions (B,)) the planner's lookahead values
    (:func:`lookahead_q_values`) over the soft grid values."""
    r = net(phi)
    q, v = soft_value_iteration(r, next_state, done, gamma, temperature, n_sweeps, absorbing_value)
    if lookahead is not None:
        look, acts = lookahead
        q_look = lookahead_q_values(net, look, v, gamma, absorbing_value)
        classes = look.rep == look.rep.gather(1, acts[:, None])
        log_pi = torch.log_softmax(q_look / temperature, dim=-1)
        ll, hit = _class_likelihood(log_pi, q_look, classes)
        return ll, hit, r
    ar = torch.arange(phi.shape[0])
    log_pi = soft_policy(q[ar, root], v[ar, root], temperature)  # (B, A)
    ll, hit = _class_likelihood(log_pi, q[ar, root], classes)
    return ll, hit, r


def lookahead_q_values(
    net: nn.Module,
    look: LookaheadDemos,
    v_grid: torch.Tensor,
    gamma: float,
    absorbing_value: float = 0.0,
) -> torch.Tensor:
    """The planner's lookahead values, differentiable in the reward (B, A):

    ``Q_look(a) = sum_{k < n_a} gamma^k r(phi_k(a)) + gamma^{n_a} C(a)``, with ``n_a`` the steps
    simulated and ``C(a) = V_grid(end_a)`` (the soft grid value, (B, S)) if the rollout did not
    crash, else the absorbing value (0 for the planner). This is
    :meth:`~drive_il.planners.ttc_vi.TTCPlanner.lookahead_q` with a soft grid value.
    """
    k = look.phi.shape[2]
    r = net(look.phi)  # (B, A, K)
    ks = torch.arange(k, dtype=r.dtype)
    alive = ks < look.steps[..., None]
    ret = (r * alive * gamma**ks).sum(-1)
    cont = torch.where(
        look.crashed, torch.full_like(ret, absorbing_value), v_grid.gather(1, look.end)
    )
    return ret + gamma ** look.steps.to(r.dtype) * cont


def _check_finite(x: torch.Tensor, what: str, where: str) -> None:
    if not bool(torch.isfinite(x).all()):
        raise DriveILError(
            f"MaxEnt IRL: non-finite {what} at {where}; lower lr or temperature settings, or "
            "check the demonstrations (training stopped, nothing was saved)"
        )


def train(
    cfg: MaxEntConfig,
    demos: Sequence[Trajectory] | GridDemos,
    *,
    seed: int,
    progress: bool = False,
) -> MaxEntResult:
    """MaxEnt IRL: fit ``r_theta`` so that the soft-optimal policies of the demonstrated states'
    grid MDPs explain the demonstrated actions (autograd through soft value iteration; see the
    module doc). ``demos`` are trajectories (re-simulated on ``cfg.preset``) or prebuilt
    :class:`GridDemos` (to train several models on one dataset). Pure: no file I/O; parameters
    are initialized under ``torch.random.fork_rng`` and minibatches come from an own generator.
    """
    cfg.validate()
    t0 = time.perf_counter()
    if isinstance(demos, GridDemos):
        data = demos
        if get_preset(cfg.preset).name != data.preset:
            raise DriveILError(
                f"grid MDPs were built on preset {data.preset!r} but the config says {cfg.preset!r}"
            )
    else:
        look_cfg = cfg.planner if cfg.lookahead_likelihood else None
        data = build_grid_demos(demos, cfg.preset, lookahead=look_cfg, progress=progress)
    build_time = time.perf_counter() - t0
    look = data.lookahead if cfg.lookahead_likelihood else None
    if cfg.lookahead_likelihood and (
        look is None
        or look.steps_per_rollout != cfg.planner.lookahead_steps
        or look.radius != cfg.planner.lookahead_radius
    ):
        raise DriveILError(
            "lookahead_likelihood needs grid MDPs built with the policy's lookahead: "
            "build_grid_demos(..., lookahead=cfg.planner)"
        )

    n = len(data)
    n_t = data.grid_shape[2]
    classes = data.action_classes()
    v_abs = absorbing_soft_value(cfg.gamma, cfg.temperature) if cfg.absorbing_entropy else 0.0
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        net = reward_model(cfg, N_FEATURES)
    flat = data.phi.reshape(-1, N_FEATURES)
    mean = flat.mean(0)
    std = flat.std(0, unbiased=False)
    net.phi_mean.copy_(mean)
    net.phi_std.copy_(torch.where(std > 1e-6, std, torch.ones_like(std)))
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    gen = torch.Generator().manual_seed(seed)

    hist: dict[str, Any] = {
        k: [] for k in ("log_lik", "accuracy", "loss", "grad_norm", "reward_std", "wall_time_s")
    }
    epochs: Any = range(cfg.epochs)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(epochs, desc=f"maxent-{cfg.model}", unit="epoch", leave=False)
        epochs = bar
    t_train = time.perf_counter()
    for epoch in epochs:
        perm = torch.randperm(n, generator=gen)
        sums = {"ll": 0.0, "hit": 0.0, "loss": 0.0, "gn": 0.0, "r2": 0.0, "r": 0.0, "m": 0}
        n_steps = 0
        for i in range(0, n, cfg.batch_size):
            idx = perm[i : i + cfg.batch_size]
            where = f"epoch {epoch + 1}, step {n_steps + 1}"
            phi = data.flat_phi(idx)
            ll, hit, r = root_log_likelihood(
                net,
                phi,
                data.next_state[idx],
                data.done[idx],
                data.root[idx],
                classes[idx],
                cfg.gamma,
                cfg.temperature,
                n_t,
                v_abs,
                None if look is None else (look.select(idx), data.acts[idx]),
            )
            _check_finite(r, "reward", where)
            loss = -ll.mean() + cfg.reward_l2 * (r**2).mean()
            if cfg.residual_l2 > 0:
                loss = loss + cfg.residual_l2 * (net.residual(phi) ** 2).mean()
            _check_finite(loss, "loss", where)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            grads = [p.grad for p in net.parameters() if p.grad is not None]
            gn = torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in grads]))
            _check_finite(gn, "gradient", where)
            if cfg.max_grad_norm > 0:
                torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm)
            opt.step()
            with torch.no_grad():
                b = len(idx)
                sums["ll"] += float(ll.sum())
                sums["hit"] += float(hit.float().sum())
                sums["loss"] += float(loss) * b
                sums["gn"] += float(gn)
                sums["r"] += float(r.sum())
                sums["r2"] += float((r**2).sum())
                sums["m"] += r.numel()
            n_steps += 1
        for p in net.parameters():
            _check_finite(p.detach(), "parameters", f"epoch {epoch + 1}")
        r_mean = sums["r"] / sums["m"]
        hist["log_lik"].append(sums["ll"] / n)
        hist["accuracy"].append(sums["hit"] / n)
        hist["loss"].append(sums["loss"] / n)
        hist["grad_norm"].append(sums["gn"] / n_steps)
        hist["reward_std"].append(math.sqrt(max(sums["r2"] / sums["m"] - r_mean**2, 0.0)))
        hist["wall_time_s"].append(time.perf_counter() - t_train)
        if bar is not None:
            bar.set_postfix(ll=f"{hist['log_lik'][-1]:.4f}", gn=f"{hist['grad_norm'][-1]:.3g}")
            bar.write(
                f"maxent-{cfg.model} epoch {epoch + 1}/{cfg.epochs}: "
                f"log_lik {hist['log_lik'][-1]:.4f}  acc {hist['accuracy'][-1]:.3f}  "
                f"grad_norm {hist['grad_norm'][-1]:.4g}",
                file=sys.stderr,
            )
    net.eval()
    hist.update(
        n_states=n,
        n_episodes=int(len(data.seeds)),
        seeds=list(data.seeds),
        preset=data.preset,
        build_time_s=build_time,
        train_time_s=time.perf_counter() - t_train,
        seed=int(seed),
    )
    return MaxEntResult(LearnedReward(net), net, cfg, hist)


# -- checkpoints ---------------------------------------------------------------------------------
def net_from_checkpoint(ckpt: dict[str, Any]) -> tuple[RewardNet, MaxEntConfig]:
    try:
        arch = ckpt["arch"]
        if arch.get("family") != ARCH_FAMILY:
            raise DriveILError(f"not a MaxEnt reward checkpoint (family {arch.get('family')!r})")
        if list(arch["features"]) != list(REWARD_FEATURES):
            raise DriveILError("checkpoint was trained on a different feature set")
        cfg = MaxEntConfig.from_dict(ckpt["config"])
        net = RewardNet(
            int(arch["n_features"]),
            arch["hidden_sizes"],
            float(arch["bound"]),
            bool(arch.get("linear_skip", False)),
        )
        net.load_state_dict(ckpt["state_dict"])
    except DriveILError:
        raise
    except (KeyError, TypeError, RuntimeError, ValueError, AttributeError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise DriveILError(f"corrupt maxent checkpoint: {first}") from None
    for k, v in net.state_dict().items():
        if not bool(torch.isfinite(v).all()):
            raise DriveILError(f"corrupt maxent checkpoint: non-finite {k}")
    return net.eval(), cfg


def policy_from_checkpoint(ckpt: dict[str, Any], name: str | None = None) -> TTCPlanner:
    """Rebuild the IRL policy (the planner with the learned reward) from a checkpoint."""
    net, cfg = net_from_checkpoint(ckpt)
    return TTCPlanner(
        LearnedReward(net), cfg.policy_planner(), name=name or str(ckpt.get("name", "maxent"))
    )


# -- command line glue ---------------------------------------------------------------------------
def _add(parser: argparse.ArgumentParser, *flags: str, **kw: Any) -> None:
    """Add an option unless the (shared) parser already has it."""
    if any(f in parser._option_string_actions for f in flags):
        return
    parser.add_argument(*flags, **kw)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``drive-il train maxent``."""
    _add(parser, "--expert", default="fast", help="expert to demonstrate (experts/NAME.toml)")
    _add(
        parser,
        "--episodes",
        type=int,
        default=None,
        help="expert episodes to collect (default 50), or the first N of --demos",
    )
    _add(parser, "--demos", default=None, help="use this dataset instead of collecting")
    _add(parser, "--preset", default=None, help="preset (default: the dataset's, else fast)")
    _add(parser, "--seed", type=int, default=0, help="first demonstration seed; training seed")
    _add(parser, "--linear", action="store_true", help="linear reward (classic MaxEnt)")
    _add(parser, "--epochs", type=int, default=None, help="passes over the demonstrated states")
    add_model_arguments(parser)
    _add(parser, "--workers", type=int, default=1, help="worker processes for collection")
    _add(parser, "--out", required=True, help="model checkpoint to write")
    _add(parser, "--quiet", action="store_true", help="no progress output")
    _add(parser, "--json", action="store_true", help="print one JSON object")


def add_model_arguments(parser: argparse.ArgumentParser) -> None:
    """The deep reward's architecture and regularization flags (defaults: :class:`MaxEntConfig`'s),
    shared by ``drive-il train maxent`` and ``scripts/bench_maxent.py``."""
    d = MaxEntConfig()
    _add(
        parser,
        "--hidden-sizes",
        default=None,
        help="deep reward's hidden widths, comma-separated (default "
        + ",".join(map(str, d.hidden_sizes))
        + ")",
    )
    _add(
        parser,
        "--weight-decay",
        type=float,
        default=None,
        help=f"Adam weight decay (default {d.weight_decay:g})",
    )
    _add(parser, "--linear-skip", action="store_true", help="deep reward: MLP plus a linear map")
    _add(
        parser,
        "--residual-l2",
        type=float,
        default=None,
        help="penalty on the MLP part (with --linear-skip)",
    )
    _add(
        parser,
        "--lookahead-likelihood",
        action="store_true",
        help="explain the demonstrations with the planner's lookahead values (deep and linear)",
    )


def model_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """MaxEntConfig fields set by :func:`add_model_arguments`' flags (only those given)."""
    out: dict[str, Any] = {}
    if getattr(args, "hidden_sizes", None):
        try:
            out["hidden_sizes"] = tuple(
                int(h) for h in str(args.hidden_sizes).split(",") if h.strip()
            )
        except ValueError:
            raise DriveILError(
                f"--hidden-sizes must be comma-separated integers, got {args.hidden_sizes!r}"
            ) from None
    if getattr(args, "weight_decay", None) is not None:
        out["weight_decay"] = float(args.weight_decay)
    if getattr(args, "linear_skip", False):
        out["linear_skip"] = True
    if getattr(args, "residual_l2", None) is not None:
        out["residual_l2"] = float(args.residual_l2)
    if getattr(args, "lookahead_likelihood", False):
        out["lookahead_likelihood"] = True
    return out


def run(args: argparse.Namespace) -> dict[str, Any]:
    """``drive-il train maxent``: collect (or load) demonstrations, train, save; returns the
    summary dict."""
    from drive_il.seeds import EVAL_SEED_BASE

    quiet = bool(getattr(args, "quiet", False))
    meta: dict[str, Any] = {}
    if args.demos:
        from drive_il.data import load_dataset

        demos, meta = load_dataset(args.demos)
        if args.episodes is not None and 0 < args.episodes < len(demos):
            demos = demos[: args.episodes]
        preset = args.preset or meta.get("preset") or "fast"
        source = str(args.demos)
    else:
        from drive_il.data.rollout import collect
        from drive_il.experts import load_expert

        if args.episodes is None:
            args.episodes = 50
        if args.episodes < 1:
            raise DriveILError(f"--episodes must be >= 1, got {args.episodes}")
        preset = args.preset or "fast"
        get_preset(preset)
        expert = load_expert(args.expert)
        seeds = list(range(args.seed, args.seed + args.episodes))
        if args.seed < 0 or seeds[-1] >= EVAL_SEED_BASE:
            raise DriveILError(
                f"demonstration seeds must lie in [0, {EVAL_SEED_BASE}) (the training range)"
            )
        eps = collect(
            expert,
            preset,
            seeds,
            workers=getattr(args, "workers", 1),
            progress=not quiet,
            desc=f"collect {expert.name}",
        )
        demos = [e.trajectory for e in eps]
        source = f"expert:{args.expert}"
    cfg = MaxEntConfig(
        model="linear" if args.linear else "deep",
        preset=get_preset(preset).name,
        **model_overrides(args),
    )
    if args.epochs is not None:
        cfg = dataclasses.replace(cfg, epochs=int(args.epochs))
    res = train(cfg, demos, seed=int(args.seed), progress=not quiet)
    path = res.save(args.out, extra={"demos": source, "expert": meta.get("expert", args.expert)})
    out = {"out": str(path), "demos": source, "preset": cfg.preset, **res.summary()}
    out["log_lik_curve"] = [float(x) for x in res.history["log_lik"]]
    out["grad_norm_curve"] = [float(x) for x in res.history["grad_norm"]]
    if res.reward.is_linear:
        out["weights"] = res.reward.linear_weights()
    return out


__all__ = [
    "GridDemos",
    "LearnedReward",
    "MaxEntConfig",
    "MaxEntResult",
    "RewardNet",
    "add_arguments",
    "build_grid_demos",
    "demo_feature_counts",
    "expected_feature_counts",
    "maxent_path_gradient",
    "policy_from_checkpoint",
    "reward_model",
    "root_action_gradient",
    "root_log_likelihood",
    "run",
    "absorbing_soft_value",
    "soft_policy",
    "soft_value_iteration",
    "train",
]
