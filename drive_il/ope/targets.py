"""Target policies' action distributions at every logged state, re-simulating where needed.

:func:`target_probs` / :func:`target_probs_many` give pi_e(. | s_t) of target policies at every
logged state. Policies that decide from observations alone (BC / DAgger models, which carry an
``obs_type``, and the random policy) are evaluated on the stored observations; policies that
need the simulator (TTC planners, planner mixtures) get it back by re-simulating each episode
from ``reset(seed)`` and the logged actions on a fresh env of the preset
(:func:`drive_il.data.rollout.replay`, the one re-simulation loop: observations, rewards and
where the episode ends compared with the log, :class:`~drive_il.data.rollout.ReplayError`
naming the logged episode and step otherwise). :func:`plan_policies` groups the planners that
differ only in temperature (and epsilon wrappers of them): they share one Q computation per
step. Equivalent actions (:func:`action_classes`) have their target mass spread like the
behavior's (:func:`merge_equivalent`): the same value, a smaller variance.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from drive_il.data.rollout import replay
from drive_il.envs import get_preset
from drive_il.errors import DriveILError
from drive_il.ope.classes import merge_equivalent
from drive_il.ope.estimators import SUM_TOL
from drive_il.ope.logs import episode_name
from drive_il.ope.pool import env_for, map_episodes, shared
from drive_il.planners.config import q_to_probs
from drive_il.planners.ttc_vi import TTCPlanner
from drive_il.policies import EpsilonGreedyPolicy, observation_probs
from drive_il.spaces import ACTIONS, N_ACTIONS
from drive_il.types import Policy, RandomPolicy, Trajectory

OBS_ATOL = 1e-5
"""Largest |obs difference| accepted between re-simulated and logged observations."""
REW_ATOL = 1e-6
"""Largest |reward difference| accepted between re-simulated and logged rewards."""


def _q_source(policy: Any) -> tuple[TTCPlanner, Callable[[np.ndarray], np.ndarray]] | None:
    """(planner whose Q decides, Q -> probabilities) for policies that are a function of one
    planner's Q-values; None for any other policy."""
    if isinstance(policy, EpsilonGreedyPolicy) and _q_source(policy.base) is not None:
        return policy.base, policy.probs_from_q
    if isinstance(policy, TTCPlanner) and type(policy).action_probs is TTCPlanner.action_probs:
        temperature = policy.cfg.temperature
        return policy, lambda q: q_to_probs(q, temperature)
    return None


def _same_q(a: TTCPlanner, b: TTCPlanner) -> bool:
    """Whether two planners compute the same Q: same class, reward and config but temperature."""
    if a is b:
        return True
    if type(a) is not type(b):
        return False
    try:
        same_reward = bool(a.reward == b.reward)
    except Exception:  # a reward whose == is not a plain bool (e.g. an array)
        same_reward = a.reward is b.reward
    strip = dataclasses.replace
    return same_reward and strip(a.cfg, temperature=0.0) == strip(b.cfg, temperature=0.0)


def _decides_from_obs(policy: Any) -> bool:
    return isinstance(policy, RandomPolicy) or (
        hasattr(policy, "obs_type") and _q_source(policy) is None
    )


@dataclasses.dataclass
class SimPlan:
    """What one re-simulation pass computes: Q groups (planner, [(policy index, fn)]) and the
    other simulator-based policies (index, policy)."""

    groups: list[tuple[TTCPlanner, list[tuple[int, Callable[[np.ndarray], np.ndarray]]]]]
    env_policies: list[tuple[int, Any]]

    @property
    def empty(self) -> bool:
        return not self.groups and not self.env_policies


def plan_policies(policies: Sequence[Any]) -> tuple[SimPlan, list[int]]:
    """Split policies into a re-simulation plan and the indices evaluated on observations."""
    plan = SimPlan(groups=[], env_policies=[])
    obs_only = []
    for k, p in enumerate(policies):
        src = _q_source(p)
        if src is not None:
            planner, fn = src
            for rep, members in plan.groups:
                if _same_q(rep, planner):
                    members.append((k, fn))
                    break
            else:
                plan.groups.append((planner, [(k, fn)]))
        elif _decides_from_obs(p):
            obs_only.append(k)
        else:
            plan.env_policies.append((k, p))
    return plan, obs_only


def _check_dist(p: np.ndarray, name: str, where: str, t: int) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    if (
        p.shape != (N_ACTIONS,)
        or not np.isfinite(p).all()
        or (p < 0).any()
        or abs(p.sum() - 1.0) > SUM_TOL
    ):
        raise DriveILError(
            f"policy {name}: invalid action distribution at {where}, step {t}: {p!r}"
        )
    return p


def _obs_probs(policy: Any, tr: Trajectory, index: int) -> np.ndarray:
    """(T, N_ACTIONS) distributions of an observation-only policy on the logged observations."""
    t_len = len(tr)
    if isinstance(policy, RandomPolicy):
        return np.full((t_len, N_ACTIONS), 1.0 / N_ACTIONS)
    want = getattr(policy, "obs_type", None)
    if want is not None and want != tr.obs_type:
        raise DriveILError(
            f"policy {policy.name} decides from {want!r} observations but the logged episodes "
            f"store {tr.obs_type!r} ones; log the behavior with --obs-type {want}"
        )
    obs = tr.obs[:-1]
    out = observation_probs(policy, obs)
    if out.shape != (t_len, N_ACTIONS):
        raise DriveILError(f"policy {policy.name}: probabilities of shape {out.shape}")
    for t in range(t_len):
        _check_dist(out[t], policy.name, episode_name(index, tr), t)
    return out


def action_classes(env: Any) -> np.ndarray:
    """(N_ACTIONS,) label of every meta-action's equivalence class at the current state: the
    smallest action with the same effect. Two actions are equivalent when they leave the ego in
    the same control state (target lane, speed index, target speed), which is all that an action
    changes (e.g. LANE_LEFT in the leftmost lane is IDLE; FASTER at the top speed index is IDLE
    when the speed is close to its target). Equivalent actions have identical transitions and
    rewards, exactly."""
    vehicle = getattr(env, "unwrapped", env).vehicle
    states: list[tuple[Any, ...]] = []
    for a in range(N_ACTIONS):
        v = copy.copy(vehicle)  # act() only reassigns attributes; the original is untouched
        v.act(ACTIONS[a])
        states.append(
            (
                tuple(v.target_lane_index),
                int(getattr(v, "speed_index", -1)),
                float(v.target_speed),
            )
        )
    return np.array([states.index(st) for st in states], dtype=np.int64)


def resimulate(
    tr: Trajectory, env: Any, plan: SimPlan, n_policies: int, *, index: int = 0
) -> dict[int, np.ndarray]:
    """Replay logged episode ``index`` on ``env`` (:func:`drive_il.data.rollout.replay`) and
    query the plan's policies at every state.

    Returns {policy index: (T, N_ACTIONS)} and, under the key -1, the (T, N_ACTIONS)
    :func:`action_classes` of every step. Raises :class:`~drive_il.data.rollout.ReplayError`,
    naming the logged episode and the step, when an observation (within :data:`OBS_ATOL`), a
    reward (within :data:`REW_ATOL`) or where the episode ends differs from the log: then the
    preset or environment version differs from the logging one, and every target probability
    computed from the re-simulation would be wrong.
    """
    out = {k: np.zeros((len(tr), N_ACTIONS)) for k in range(n_policies)}
    out[-1] = np.zeros((len(tr), N_ACTIONS), dtype=np.int64)
    steps = replay(
        env,
        tr,
        where=episode_name(index, tr),
        check_obs=True,
        check_rewards=True,
        obs_atol=OBS_ATOL,
        rew_atol=REW_ATOL,
    )
    for t, obs in steps:
        for planner, members in plan.groups:
            q = planner.q_values(env)
            for k, fn in members:
                out[k][t] = fn(q)
        for k, p in plan.env_policies:
            out[k][t] = p.action_probs(obs, env)
        out[-1][t] = action_classes(env)
    return out


def _resim_job(job: tuple[int, Trajectory]) -> dict[int, np.ndarray]:
    i, tr = job
    return resimulate(tr, env_for(tr.obs_type), shared("plan"), shared("n"), index=i)


def target_probs_many(
    policies: Sequence[Policy],
    trajectories: Sequence[Trajectory],
    *,
    preset: str,
    workers: int = 1,
    progress: bool = False,
    merge_equivalent_actions: bool = True,
) -> list[list[np.ndarray]]:
    """pi_e(. | s_t) of every policy at every logged state: ``out[k][i]`` is (T_i, N_ACTIONS)
    for policy k and episode i.

    Observation-only policies are evaluated on the stored observations. All the others are
    queried on one re-simulation pass over the episodes (``workers`` processes), in which
    planners that differ only in temperature (or are epsilon-greedy around the same planner)
    share one Q computation per step. Raises :class:`~drive_il.data.rollout.ReplayError` if
    the re-simulation does not reproduce the log (e.g. a wrong ``preset``).

    With ``merge_equivalent_actions`` (default), the distributions of simulator-based policies
    go through :func:`merge_equivalent` with the exact :func:`action_classes` of each step: the
    same value, a far smaller variance for greedy targets (a one-hot on IDLE where FASTER has
    the same effect would zero the weight of every episode whose behavior took FASTER there).
    Observation-only policies are not merged (that would need the simulator).
    """
    trajs = list(trajectories)
    if not trajs:
        raise DriveILError("no logged episodes")
    if any(len(tr) == 0 for tr in trajs):
        raise DriveILError("a logged episode has no steps")
    get_preset(preset)
    plan, obs_only = plan_policies(policies)
    n = len(policies)
    out: list[list[np.ndarray]] = [[] for _ in range(n)]
    for k in obs_only:
        out[k] = [_obs_probs(policies[k], tr, i) for i, tr in enumerate(trajs)]
    if plan.empty:
        return out
    results = map_episodes(
        _resim_job,
        list(enumerate(trajs)),
        preset=preset,
        workers=workers,
        progress=progress,
        desc="re-simulate",
        plan=plan,
        n=n,
    )
    sim_ks = [k for _, members in plan.groups for k, _ in members] + [
        k for k, _ in plan.env_policies
    ]
    for i, (res, tr) in enumerate(zip(results, trajs)):
        for k in sim_ks:
            for t in range(len(tr)):
                _check_dist(res[k][t], policies[k].name, episode_name(i, tr), t)
            p = res[k]
            if merge_equivalent_actions:
                p = merge_equivalent(p, np.asarray(tr.behavior_probs, np.float64), res[-1])
            out[k].append(p)
    return out


def target_probs(
    policy: Policy,
    trajectories: Sequence[Trajectory],
    *,
    preset: str,
    workers: int = 1,
    progress: bool = False,
    merge_equivalent_actions: bool = True,
) -> list[np.ndarray]:
    """pi_e(. | s_t) of one policy at every logged state, (T_i, N_ACTIONS) per episode; see
    :func:`target_probs_many`."""
    return target_probs_many(
        [policy],
        trajectories,
        preset=preset,
        workers=workers,
        progress=progress,
        merge_equivalent_actions=merge_equivalent_actions,
    )[0]


__all__ = [
    "OBS_ATOL",
    "REW_ATOL",
    "SimPlan",
    "action_classes",
    "merge_equivalent",
    "plan_policies",
    "resimulate",
    "target_probs",
    "target_probs_many",
]
