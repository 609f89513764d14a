"""What the sample-based reward learners share (guided cost learning, GAIL and AIRL with the
planner generator): the planner driven by a learned reward as a *sampling policy* whose action
probabilities are exact, those probabilities at the demonstrated states without re-simulating,
trajectory log-densities, and the importance-weighted partition function.

**The sampler.** ``pi_theta(a | s) = softmax(Q_theta(s, .) / T)``, ``Q_theta`` the expert
planner's action values (TTC-grid value iteration plus lookahead) under the reward ``r_theta``.
Its rollouts record the full distribution each action was drawn from
(``Trajectory.behavior_probs``), so ``log q(tau) = sum_t log pi_theta(a_t | s_t)`` is exact; the
dynamics cancel in every ratio of trajectory densities used here.

**At the demonstrated states** the planner's inputs that do not depend on the reward (the TTC
grid's features and transitions, the lookahead's simulated features; :class:`GridDemos` with
lookahead, built once per dataset) give ``Q_theta`` for any reward by
:func:`cached_q_values`: the same value iteration and lookahead sums as
:class:`~drive_il.planners.ttc_vi.TTCPlanner` (up to the float32 storage of the features).

**Partition function** (Finn et al. 2016, eq. 3): for trajectories ``tau_j`` of a sample set
with proposal densities ``q(tau_j)``,
``log Z ~= logsumexp_j (R_theta(tau_j) - log q(tau_j)) - log M``; its self-normalized weights
``w_j = softmax_j(R_theta(tau_j) - log q(tau_j))`` have Kish effective sample size
``1 / sum_j w_j^2`` (:func:`log_partition`).

Heavy (torch, the simulator): import inside functions.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from drive_il.planners.config import PlannerConfig, q_to_probs
from drive_il.planners.vi import value_iteration
from drive_il.spaces import N_ACTIONS, N_FEATURES

if TYPE_CHECKING:
    from drive_il.algos.reward.maxent_grid import GridDemos
    from drive_il.data.rollout import Episode

RewardFn = Callable[[np.ndarray], np.ndarray]

MIN_PROB = 1e-12
"""Action probabilities are floored here before their log (a softmax can underflow to 0)."""


# -- the planner's values at cached states -------------------------------------------------------
def cached_q_values(reward: RewardFn, grid: GridDemos, cfg: PlannerConfig) -> np.ndarray:
    """Q (N, A) of the planner ``cfg`` under ``reward`` at the N cached states of ``grid``
    (built with ``lookahead=cfg``). See the module doc."""
    from drive_il.errors import DriveILError

    look = grid.lookahead
    n = len(grid)
    phi = grid.phi.numpy().astype(np.float64).reshape(n, -1, N_ACTIONS, N_FEATURES)
    r = np.asarray(reward(phi), dtype=np.float64)
    _, v = value_iteration(
        r,
        grid.next_state.numpy(),
        grid.done.numpy(),
        cfg.gamma,
        grid.grid_shape[2],
        cfg.soft_vi,
    )
    if cfg.lookahead_steps <= 0 or look is None or look.steps_per_rollout != cfg.lookahead_steps:
        raise DriveILError(
            "cached planner values need grid MDPs built with the planner's lookahead"
        )
    lphi = look.phi.numpy().astype(np.float64)  # (N, A, K, k)
    steps = look.steps.numpy()
    k = lphi.shape[2]
    rk = np.asarray(reward(lphi), dtype=np.float64)  # (N, A, K)
    disc = cfg.gamma ** np.arange(k)
    live = np.arange(k)[None, None, :] < steps[..., None]
    total = (rk * disc * live).sum(axis=2)
    v_end = np.take_along_axis(v, look.end.numpy(), axis=1)
    total = total + np.where(look.crashed.numpy(), 0.0, cfg.gamma**steps * v_end)
    return np.take_along_axis(total, look.rep.numpy(), axis=1)


def cached_probs(reward: RewardFn, grid: GridDemos, cfg: PlannerConfig) -> np.ndarray:
    """The sampler's action probabilities (N, A) at the cached states."""
    return q_to_probs(cached_q_values(reward, grid, cfg), cfg.temperature)


def demo_grid(demos: Any, preset: str, cfg: PlannerConfig, progress: bool = False) -> GridDemos:
    """The cached planner inputs of every demonstrated state (one replay per demonstration)."""
    from drive_il.algos.reward.maxent_grid import build_grid_demos

    return build_grid_demos(demos, preset, lookahead=cfg, progress=progress)


# -- sampling ------------------------------------------------------------------------------------
def sample_episodes(
    reward: RewardFn,
    cfg: PlannerConfig,
    preset: str,
    seeds: Sequence[int],
    *,
    name: str,
    progress: bool = False,
) -> list[Episode]:
    """One rollout per seed of the planner ``cfg`` (a softmax at ``cfg.temperature``) driven by
    ``reward``."""
    from drive_il.algos.reward.planner_policy import planner_policy
    from drive_il.data.rollout import collect

    policy = planner_policy(reward, cfg, name)
    return collect(policy, preset, seeds, progress=progress, desc=name)


def log_density(probs: np.ndarray, acts: np.ndarray) -> np.ndarray:
    """``log pi(a_t | s_t)`` per step from the (T, A) distributions the actions were drawn from."""
    p = np.asarray(probs, dtype=np.float64)[np.arange(len(acts)), np.asarray(acts, dtype=int)]
    return np.log(np.maximum(p, MIN_PROB))


# -- the partition function ----------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class PartitionEstimate:
    """``log Z`` (differentiable in the returns), the self-normalized weights and their Kish
    effective sample size."""

    log_z: torch.Tensor
    weights: np.ndarray
    ess: float
    logits: np.ndarray
    """``R_j - log q_j``."""


def log_partition(returns: torch.Tensor, log_q: torch.Tensor) -> PartitionEstimate:
    """The importance-sampling estimate of ``log Z = log sum_tau exp R(tau)`` from M sampled
    trajectories with returns ``R_j`` and proposal log-densities ``log q_j``:
    ``logsumexp_j (R_j - log q_j) - log M`` (Finn et al. 2016)."""
    logits = returns - log_q
    log_z = torch.logsumexp(logits, 0) - float(np.log(len(returns)))
    lg = logits.detach().double().numpy()
    w = np.exp(lg - lg.max())
    w = w / w.sum()
    return PartitionEstimate(log_z, w, float(1.0 / np.sum(w**2)), lg)


def kish_ess(logits: np.ndarray) -> float:
    """Kish effective sample size ``(sum w)^2 / sum w^2`` of weights ``exp(logits)`` (0: none)."""
    lg = np.asarray(logits, dtype=np.float64)
    if lg.size == 0:
        return 0.0
    w = np.exp(lg - lg.max())
    return float(w.sum() ** 2 / np.sum(w**2))


def mixture_log_density(
    samples_q: Sequence[float], demos_q: Sequence[float], demos_qd: Sequence[float]
) -> list[float]:
    """``log q`` of each trajectory of a set of M samples then N demonstrations under the
    mixture ``(M q_theta + N q_D) / (M + N)``: ``samples_q`` and ``demos_q`` are
    ``log q_theta`` of the samples and of the demonstrations, ``demos_qd`` ``log q_D`` of the
    demonstrations; ``q_D`` of a sample is taken as 0 (see :mod:`~drive_il.algos.reward.gcl`)."""
    m, n = len(samples_q), len(demos_q)
    lm, ln = np.log(m / (m + n)) if m else -np.inf, np.log(n / (m + n))
    out = [float(lm + x) for x in samples_q]
    out += [float(np.logaddexp(lm + a, ln + b)) for a, b in zip(demos_q, demos_qd)]
    return out


def segment_sums(values: torch.Tensor, lengths: Sequence[int]) -> torch.Tensor:
    """Per-trajectory sums of concatenated per-step ``values`` (sum_j lengths[j] entries)."""
    idx = torch.repeat_interleave(torch.arange(len(lengths)), torch.as_tensor(list(lengths)))
    out = torch.zeros(len(lengths), dtype=values.dtype)
    return out.index_add(0, idx, values)


def standardization(arrays: Sequence[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and standard deviation over the rows of ``arrays`` (a constant column: std 1)."""
    x = torch.as_tensor(np.concatenate([np.asarray(a, dtype=np.float32) for a in arrays]))
    mean = x.mean(0)
    std = x.std(0, unbiased=False)
    return mean, torch.where(std > 1e-6, std, torch.ones_like(std))
