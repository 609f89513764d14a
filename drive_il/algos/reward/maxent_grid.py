"""The MDPs MaxEnt IRL learns on: every demonstrated state comes with its own small MDP, the TTC
grid (speed index, lane, time) that the planner builds at that state, with highway-env's known
deterministic transition model.

:func:`build_grid_demos` re-simulates each demonstration from its seed and actions
(:func:`drive_il.data.rollout.replay`, checking the stored per-step features and where the episode
ends) and stores, per state, the grid features ``phi_grid (V, L, T, A, k)``
(:func:`drive_il.features.grid_features`), the next-state table, the done mask (a certain
collision or the last time cell, as :meth:`TTCPlanner.grid_values` builds it), the root index
``(speed_index, target lane, time 0)`` and the demonstrated action; with a planner configuration,
also the planner's lookahead rollouts of every action (:class:`LookaheadDemos`; they do not depend
on the reward). This is the only environment cost of training, paid once per dataset.

Heavy (torch, the simulator): import inside functions.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from drive_il.errors import DriveILError
from drive_il.planners.config import PlannerConfig
from drive_il.spaces import N_ACTIONS, N_FEATURES
from drive_il.types import Trajectory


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

    def select(self, idx: torch.Tensor) -> GridDemos:
        """The states ``idx`` (with their lookahead rollouts)."""
        return dataclasses.replace(
            self,
            phi=self.phi[idx],
            next_state=self.next_state[idx],
            done=self.done[idx],
            root=self.root[idx],
            acts=self.acts[idx],
            episode=self.episode[idx],
            step=self.step[idx],
            lookahead=self.lookahead.select(idx) if self.lookahead is not None else None,
        )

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


def check_demo(tr: Any, i: int) -> None:
    """A demonstration can be re-simulated: an integer reset seed, actions, per-step features."""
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
    """Re-simulate every demonstration on ``preset`` and record the grid MDP of each visited
    state (see :class:`GridDemos`) and, with a ``lookahead`` planner configuration, its
    lookahead rollouts (:class:`LookaheadDemos`; they run on copies and leave the replay
    untouched). The replay must reproduce the stored features step by step and end where the
    stored episode ends, and every state's grid must have the first one's shape (one preset):
    otherwise :class:`~drive_il.errors.DriveILError`."""
    from drive_il.data.rollout import replay
    from drive_il.envs import get_preset, make_env
    from drive_il.features import grid_features, ttc_grid
    from drive_il.planners.ttc_vi import candidate_groups, grid_transitions, lookahead_rollouts

    demos = list(demos)
    if not demos:
        raise DriveILError("empty dataset: no demonstrations")
    for i, tr in enumerate(demos):
        check_demo(tr, i)
    if sum(len(tr.acts) for tr in demos) == 0:
        raise DriveILError("empty dataset: no demonstration steps to learn from")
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
            where = f"demonstration {i} (seed {tr.seed}) on preset {p.name!r}"
            for t, _ in replay(env, tr, where=where, check_obs=False, check_features=True):
                u: Any = env.unwrapped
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
                acts.append(int(tr.acts[t]))
                eps.append(i)
                steps.append(t)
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
