"""Off-policy evaluation on logged driving data: log a behavior, score targets, estimate values.

Three steps, one function each:

1. :func:`log_behavior` rolls out a noisy expert (softmax over the planner's Q-values at
   temperature T, epsilon-greedy around the greedy expert, or the softmax mixed with a uniform
   share epsilon, which covers every action) and records, at every step, the
   full distribution it sampled from (``Trajectory.behavior_probs``), checked by
   :func:`check_behavior`.
2. :func:`target_probs` / :func:`target_probs_many` give pi_e(. | s_t) of target policies at
   every logged state. Policies that decide from observations alone (BC / DAgger models, which
   carry an ``obs_type``, and the random policy) are evaluated on the stored observations;
   policies that need the simulator (TTC planners, planner mixtures) get it back by
   re-simulating each episode from ``reset(seed)`` and the logged actions on a fresh env of the
   preset, with the observations and rewards compared to the logged ones at every step
   (:class:`ResimulationError` otherwise). Planners that differ only in temperature (and
   epsilon wrappers of them) share one Q computation per step.
3. :func:`evaluate_offline` runs the estimators of :mod:`drive_il.ope.estimators` (coverage
   checked) and, for "dr" / "wdr", a linear FQE fit (:func:`drive_il.ope.fqe.fit_fqe`),
   cross-fitted over folds of episodes (:func:`fqe_values`).

Seed range
----------
Logged behavior data is neither training data (seeds below ``EVAL_SEED_BASE`` = 1,000,000) nor
evaluation data (on-policy truth uses ``EVAL_SEED_BASE`` upwards). It uses its own range
``[LOG_SEED_BASE, LOG_SEED_END)`` = [5,000,000, 6,000,000), far above any evaluation seed in use
and below the test range (``TEST_SEED_BASE`` = 9,000,000). ``seed`` arguments are absolute first
seeds in that range: episode i uses ``seed + i``.

FQE state features
------------------
:func:`default_fqe_features` uses the logged observation s_t when it is a feature vector (the
``features`` observation type: lanes, speeds, neighbours' gaps and speeds, lane-relative TTC
grid), plus the time-to-go ``u = (H - t) / H`` and its products with the observation. The
estimated return is finite-horizon, so Q must depend on time; a Q of the form ``a(s) + u b(s)``
lets "how much is left" scale what the state says. States are given as (T, d) rows, so the last
logged step of every episode backs up 0 (time limit or crash).

:func:`action_fqe_features` (``fqe_features="action"``) gives FQE state-action rows instead: for
each action, the lane and speed it leads into and what the observation says about them (TTC
risk, gaps, TTC grid row), with one weight vector shared by all actions. A per-action model can
only value an action from the states where the behavior took it; the shared one values a rarely
logged action by what its features have meant for the others. On the softmax-expert logs
(``reports/ope-softmax0.3-fqe-action``) it raises DR's rank correlation with the truth, not to
the point of valuing BC or DAgger right: their costly choices are the ones the observation does
not reveal.
"""

from __future__ import annotations

import copy
import dataclasses
import multiprocessing as mp
import sys
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pandas as pd

from drive_il.envs import get_preset, make_env
from drive_il.errors import DriveILError
from drive_il.features import action_features
from drive_il.ope.estimators import (
    ESTIMATORS,
    SUM_TOL,
    OPEInputError,
    estimate_from_distributions,
    log_weights,
)
from drive_il.ope.fqe import fit_fqe
from drive_il.planners.ttc_vi import TTCPlanner, q_to_probs
from drive_il.policies import (
    EpsilonGreedyPolicy,
    behavior_policy,
    behavior_spec,
    observation_probs,
)
from drive_il.seeds import LOG_SEED_BASE, LOG_SEED_END, log_seeds
from drive_il.spaces import ACTIONS, N_ACTIONS, OBS_DIM, OBS_STATE_DIM
from drive_il.types import Policy, RandomPolicy, Trajectory

OBS_ATOL = 1e-5
"""Largest |obs difference| accepted between re-simulated and logged observations."""
REW_ATOL = 1e-6
"""Largest |reward difference| accepted between re-simulated and logged rewards."""

ESS_WARNING = 0.1
"""ESS / n below which an estimate is flagged as unreliable."""
MEAN_WEIGHT_WARNING = 0.5
"""Mean final importance weight below which an estimate is flagged (its expectation is 1). On
the 200-episode softmax-expert log of reports/ope an eps-greedy target (eps 0.1) had ESS/n 0.58
but mean weight 0.19, and every estimator was 12-16 % off: the episodes that carry its weight
(the random actions' crashes) are almost never logged, which ESS cannot see."""

COLUMNS = (
    "estimator",
    "value",
    "ci_lo",
    "ci_hi",
    "ess",
    "ess_over_n",
    "max_weight",
    "mean_weight",
    "uncovered_mass",
    "n",
)
"""Columns of :func:`evaluate_offline`'s DataFrame."""


class ResimulationError(DriveILError):
    """Re-simulating a logged episode did not reproduce its observations or rewards."""


# -------------------------------------------------------------------------------- behaviors
def behavior_kind(temperature: float | None, epsilon: float | None) -> str:
    """``softmax``, ``epsilon-greedy`` or ``softmax+uniform`` (for dataset metadata)."""
    if epsilon is None:
        return "softmax"
    return "softmax+uniform" if temperature else "epsilon-greedy"


def load_target(spec: str) -> Policy:
    """A target policy from its spec (:func:`drive_il.policies.load_policy`)."""
    from drive_il.policies import load_policy

    return load_policy(spec)


def check_behavior(trajectories: Sequence[Trajectory]) -> None:
    """Every behavior row is a distribution (finite, >= 0, sums to 1 within 1e-6) that gives the
    logged action positive probability; raises :class:`DriveILError` naming episode and step."""
    if not trajectories:
        raise DriveILError("no logged episodes")
    for i, tr in enumerate(trajectories):
        p = np.asarray(tr.behavior_probs, dtype=np.float64)
        where = f"logged episode {i} (seed {tr.seed})"
        bad = ~np.isfinite(p).all(axis=1) | (p < 0).any(axis=1) | (p > 1).any(axis=1)
        off = np.abs(p.sum(axis=1) - 1.0) > SUM_TOL
        zero = p[np.arange(len(tr)), tr.acts] <= 0.0 if len(tr) else np.zeros(0, bool)
        for mask, problem in (
            (bad, "behavior probabilities are not finite values in [0, 1]"),
            (off, f"behavior probabilities do not sum to 1 (tol {SUM_TOL:g})"),
            (zero, "the logged action has behavior probability 0"),
        ):
            if mask.any():
                t = int(np.flatnonzero(mask)[0])
                raise DriveILError(
                    f"{where}, step {t}: {problem} (action {int(tr.acts[t])}, "
                    f"probabilities {np.round(p[t], 8).tolist()})"
                )


def log_behavior(
    expert_name: str,
    *,
    temperature: float | None = None,
    epsilon: float | None = None,
    preset: str,
    episodes: int,
    seed: int = LOG_SEED_BASE,
    workers: int = 1,
    obs_type: str = "features",
    progress: bool = False,
) -> list[Trajectory]:
    """Log ``episodes`` episodes of the noisy expert on seeds ``seed ..`` (logging range).

    ``temperature`` gives the softmax over Q (``expert:NAME@T``), ``epsilon`` epsilon-greedy
    around the greedy expert, both the softmax mixed with a uniform share (see
    :func:`behavior_spec`). Every trajectory carries the full
    behavior distribution of every step; :func:`check_behavior` has validated it.
    """
    from drive_il.data.rollout import collect

    policy = behavior_policy(expert_name, temperature=temperature, epsilon=epsilon)
    get_preset(preset)
    seeds = log_seeds(episodes, seed)
    eps = collect(
        policy,
        preset,
        seeds,
        obs_type=obs_type,
        workers=workers,
        progress=progress,
        desc=f"log {policy.name}",
    )
    trajs = [e.trajectory for e in eps]
    check_behavior(trajs)
    return trajs


# -------------------------------------------------------------------------------- targets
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
class _SimPlan:
    """What one re-simulation pass computes: Q groups (planner, [(policy index, fn)]) and the
    other simulator-based policies (index, policy)."""

    groups: list[tuple[TTCPlanner, list[tuple[int, Callable[[np.ndarray], np.ndarray]]]]]
    env_policies: list[tuple[int, Any]]

    @property
    def empty(self) -> bool:
        return not self.groups and not self.env_policies


def _plan(policies: Sequence[Any]) -> tuple[_SimPlan, list[int]]:
    """Split policies into a re-simulation plan and the indices evaluated on observations."""
    plan = _SimPlan(groups=[], env_policies=[])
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


def _check_dist(p: np.ndarray, name: str, tr: Trajectory, t: int) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    if (
        p.shape != (N_ACTIONS,)
        or not np.isfinite(p).all()
        or (p < 0).any()
        or abs(p.sum() - 1.0) > SUM_TOL
    ):
        raise DriveILError(
            f"policy {name}: invalid action distribution at seed {tr.seed}, step {t}: {p!r}"
        )
    return p


def _obs_probs(policy: Any, tr: Trajectory) -> np.ndarray:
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
        _check_dist(out[t], policy.name, tr, t)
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


def merge_equivalent(target: np.ndarray, behavior: np.ndarray, classes: np.ndarray) -> np.ndarray:
    """Spread the target's mass on each class of equivalent actions in proportion to the
    behavior's probabilities within the class (unchanged where the behavior gives the class 0).

    Rows (T, N_ACTIONS) each. The result is another policy with exactly the same value
    (equivalent actions have the same effect) whose importance ratio is the class ratio
    pi_e(class) / pi_b(class): e.g. a greedy target that picks IDLE where FASTER is the same
    action no longer gets weight 0 from every episode whose behavior took FASTER there.
    """
    out = np.array(target, dtype=np.float64, copy=True)
    for t in range(out.shape[0]):
        for c in np.unique(classes[t]):
            members = classes[t] == c
            if members.sum() < 2:
                continue
            mass_b = behavior[t, members].sum()
            if mass_b > 0:
                out[t, members] = out[t, members].sum() * behavior[t, members] / mass_b
    return out


def resimulate(
    tr: Trajectory, env: Any, plan: _SimPlan, n_policies: int, *, index: int = 0
) -> dict[int, np.ndarray]:
    """Replay one logged episode on ``env`` and query the plan's policies at every state.

    Returns {policy index: (T, N_ACTIONS)} and, under the key -1, the (T, N_ACTIONS)
    :func:`action_classes` of every step. Raises :class:`ResimulationError` when an
    observation, reward or the episode's end differs from the log.
    """
    where = f"logged episode {index} (seed {tr.seed})"
    hint = (
        "the preset or environment version differs from the one used for logging, so every "
        "target probability computed from it would be wrong"
    )
    out = {k: np.zeros((len(tr), N_ACTIONS)) for k in range(n_policies)}
    out[-1] = np.zeros((len(tr), N_ACTIONS), dtype=np.int64)
    obs, _ = env.reset(seed=int(tr.seed))
    done = False
    for t, a in enumerate(tr.acts):
        logged = tr.obs[t]
        obs_arr = np.asarray(obs, dtype=np.float64)
        if obs_arr.shape != logged.shape or done:
            raise ResimulationError(
                f"re-simulating {where}: step {t} "
                + ("is past the episode's end" if done else f"obs shape {obs_arr.shape}")
                + f" (logged {logged.shape}); {hint}"
            )
        diff = float(np.max(np.abs(obs_arr - logged))) if obs_arr.size else 0.0
        if not diff <= OBS_ATOL:
            raise ResimulationError(
                f"re-simulating {where} diverges from the log at step {t} (max |obs difference| "
                f"{diff:.3g}); {hint}"
            )
        for planner, members in plan.groups:
            q = planner.q_values(env)
            for k, fn in members:
                out[k][t] = fn(q)
        for k, p in plan.env_policies:
            out[k][t] = p.action_probs(obs, env)
        out[-1][t] = action_classes(env)
        obs, r, terminated, truncated, _ = env.step(int(a))
        if not abs(float(r) - float(tr.rews[t])) <= REW_ATOL:
            raise ResimulationError(
                f"re-simulating {where}: reward at step {t} is {float(r):.6g}, logged "
                f"{float(tr.rews[t]):.6g}; {hint}"
            )
        done = bool(terminated or truncated)
    final = np.asarray(obs, dtype=np.float64)
    if final.shape != tr.obs[-1].shape or not np.max(np.abs(final - tr.obs[-1])) <= OBS_ATOL:
        raise ResimulationError(f"re-simulating {where}: the final observation differs; {hint}")
    if done != bool(tr.terminated or tr.truncated):
        raise ResimulationError(
            f"re-simulating {where}: the episode {'ends' if done else 'does not end'} after "
            f"{len(tr)} steps, unlike the log; {hint}"
        )
    return out


_WORKER: dict[str, Any] = {}


def _resim_job(job: tuple[int, Trajectory]) -> dict[int, np.ndarray]:
    i, tr = job
    envs = _WORKER["envs"]
    if tr.obs_type not in envs:
        envs[tr.obs_type] = make_env(_WORKER["preset"], obs_type=tr.obs_type)
    return resimulate(tr, envs[tr.obs_type], _WORKER["plan"], _WORKER["n"], index=i)


def _init_resim_worker() -> None:
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    _WORKER["envs"] = {}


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
    share one Q computation per step. Raises :class:`ResimulationError` if the re-simulation
    does not reproduce the log (e.g. a wrong ``preset``).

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
    plan, obs_only = _plan(policies)
    n = len(policies)
    out: list[list[np.ndarray]] = [[] for _ in range(n)]
    for k in obs_only:
        out[k] = [_obs_probs(policies[k], tr) for tr in trajs]
    if plan.empty:
        return out
    _WORKER.update(preset=preset, plan=plan, n=n)
    jobs = list(enumerate(trajs))
    try:
        if workers <= 1 or len(jobs) == 1:
            _WORKER["envs"] = {}
            it: Any = map(_resim_job, jobs)
            results = _progress(it, len(jobs), progress)
        else:
            with mp.get_context("fork").Pool(
                min(workers, len(jobs)), initializer=_init_resim_worker
            ) as pool:
                results = _progress(pool.imap(_resim_job, jobs), len(jobs), progress)
    finally:
        for env in _WORKER.pop("envs", {}).values():
            env.close()
        for key in ("preset", "plan", "n"):
            _WORKER.pop(key, None)
    sim_ks = [k for _, members in plan.groups for k, _ in members] + [
        k for k, _ in plan.env_policies
    ]
    for res, tr in zip(results, trajs):
        for k in sim_ks:
            for t in range(len(tr)):
                _check_dist(res[k][t], policies[k].name, tr, t)
            p = res[k]
            if merge_equivalent_actions:
                p = merge_equivalent(p, np.asarray(tr.behavior_probs, np.float64), res[-1])
            out[k].append(p)
    return out


def _progress(it: Any, total: int, show: bool) -> list[Any]:
    if show:
        from tqdm import tqdm

        it = tqdm(it, total=total, desc="re-simulate", unit="ep", leave=False)
    return list(it)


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


# -------------------------------------------------------------------------------- estimates
FQEFeatures = Callable[[Sequence[Trajectory]], list[np.ndarray]]
"""Maps episodes to per-episode FQE rows: (T, d) state features (a weight vector per action) or
(T, N_ACTIONS, d) state-action features (one shared weight vector)."""


def _with_time(x: np.ndarray, horizon: int) -> np.ndarray:
    """[x, u, u x] on the last axis, u = (H - t) / H along the first (the time step)."""
    u = (horizon - np.arange(len(x))) / horizon
    u = u.reshape((-1,) + (1,) * (x.ndim - 1)) * np.ones(x.shape[:-1] + (1,))
    return np.concatenate([x, u, u * x], axis=-1)


def _logged_obs(tr: Trajectory) -> np.ndarray:
    return np.asarray(tr.obs[:-1], dtype=np.float64).reshape(len(tr), -1)


def default_fqe_features(trajectories: Sequence[Trajectory]) -> list[np.ndarray]:
    """State features [s_t, u_t, u_t s_t] per logged step, with u_t = (H - t) / H the
    time-to-go fraction and H the longest episode; s_t is the stored observation, flattened (see
    the module doc). FQE fits one weight vector per action on them."""
    horizon = max(len(tr) for tr in trajectories)
    return [_with_time(_logged_obs(tr), horizon) for tr in trajectories]


def action_fqe_features(trajectories: Sequence[Trajectory]) -> list[np.ndarray]:
    """State-action features (T, N_ACTIONS, d) per episode: [psi, u psi, u] with psi(s_t, a) =
    :func:`drive_il.features.action_features` of the stored observation beside its state part
    (speed, lane, TTC risks), u as in :func:`default_fqe_features`. FQE fits one shared weight
    vector on them, so the risk of the lane and speed an action leads into is valued the same
    whichever action leads there, including actions the behavior seldom takes."""
    horizon = max(len(tr) for tr in trajectories)
    out = []
    for i, tr in enumerate(trajectories):
        obs = _logged_obs(tr)
        if obs.shape[1] != OBS_DIM:
            raise OPEInputError(
                f"episode {i}: action FQE features need the 'features' observation "
                f"({OBS_DIM} values), got {obs.shape[1]}"
            )
        state = np.repeat(obs[:, None, :OBS_STATE_DIM], N_ACTIONS, axis=1)
        out.append(_with_time(np.concatenate([action_features(obs), state], axis=2), horizon))
    return out


FQE_FEATURES: dict[str, FQEFeatures] = {
    "state": default_fqe_features,
    "action": action_fqe_features,
}
"""FQE feature maps by name: per-action weights on state features, or shared weights on
state-action features."""


def fqe_feature_map(spec: FQEFeatures | str | None) -> FQEFeatures:
    """A feature map from :data:`FQE_FEATURES` by name (None: "state"), or ``spec`` itself."""
    if spec is None or isinstance(spec, str):
        name = spec or "state"
        if name not in FQE_FEATURES:
            raise DriveILError(f"unknown FQE features {name!r}; valid: {', '.join(FQE_FEATURES)}")
        return FQE_FEATURES[name]
    return spec


def parse_estimators(spec: str | Sequence[str]) -> tuple[str, ...]:
    """``"is,wdr"`` (or a sequence) -> validated tuple; DriveILError on an unknown name."""
    names = [s.strip() for s in spec.split(",")] if isinstance(spec, str) else list(spec)
    names = [s for s in names if s]
    if not names:
        raise DriveILError(f"no estimator given; valid: {', '.join(ESTIMATORS)}")
    for s in names:
        if s not in ESTIMATORS:
            raise DriveILError(f"unknown estimator {s!r}; valid: {', '.join(ESTIMATORS)}")
    return tuple(dict.fromkeys(names))


def fqe_values(
    features: Sequence[np.ndarray],
    actions: Sequence[np.ndarray],
    rewards: Sequence[np.ndarray],
    dones: Sequence[np.ndarray],
    target_dists: Sequence[np.ndarray],
    *,
    gamma: float = 1.0,
    n_iterations: int,
    ridge: float,
    folds: int = 2,
    fit_intercept: bool = True,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(Q(s_t, a_t), V(s_t)) per episode from FQE, cross-fitted over ``folds`` folds.

    Episode i belongs to fold i % folds; its Q comes from an FQE fitted on the other folds, so
    the Q a doubly robust estimator corrects is independent of the episode it is applied to.
    Fitted in-sample, Q overfits the very rewards it is subtracted from, and DR inherits a bias
    that is large at small n (measured on the tabular MDP: -3.0 on a value of 3.9 at n = 10,
    with one-hot (time, state) features). ``folds <= 1`` fits in-sample.
    """
    n = len(actions)
    folds = int(folds)
    if folds <= 1 or n < 2:
        res = fit_fqe(
            features,
            actions,
            rewards,
            dones,
            target_dists,
            gamma=gamma,
            n_iterations=n_iterations,
            ridge=ridge,
            fit_intercept=fit_intercept,
        )
        return res.q_values, res.v_values
    folds = min(folds, n)
    q_out: list[np.ndarray] = [np.zeros(0)] * n
    v_out: list[np.ndarray] = [np.zeros(0)] * n
    for k in range(folds):
        train = [i for i in range(n) if i % folds != k]
        res = fit_fqe(
            [features[i] for i in train],
            [actions[i] for i in train],
            [rewards[i] for i in train],
            [dones[i] for i in train],
            [target_dists[i] for i in train],
            gamma=gamma,
            n_iterations=n_iterations,
            ridge=ridge,
            fit_intercept=fit_intercept,
        )
        for i in range(k, n, folds):
            q_all = res.q(features[i])
            a = np.asarray(actions[i], dtype=np.int64)
            q_out[i] = q_all[np.arange(len(a)), a]
            v_out[i] = np.sum(np.asarray(target_dists[i], np.float64) * q_all, axis=1)
    return q_out, v_out


def evaluate_offline(
    trajectories: Sequence[Trajectory],
    target_dists: Sequence[np.ndarray],
    *,
    estimators: Sequence[str] = ESTIMATORS,
    gamma: float = 1.0,
    fqe_features: FQEFeatures | str | None = None,
    fqe_ridge: float = 1.0,
    fqe_iterations: int | None = None,
    fqe_folds: int = 2,
    on_uncovered: str = "raise",
    n_bootstrap: int = 200,
    seed: int = 0,
) -> pd.DataFrame:
    """Off-policy estimates of one target from logged episodes: one row per estimator with the
    columns :data:`COLUMNS`.

    ``target_dists`` are the target's (T_i, N_ACTIONS) distributions at the logged states
    (:func:`target_probs`). "dr" and "wdr" use a linear FQE fit of the target's Q on
    ``fqe_features(trajectories)`` (a callable or a name in :data:`FQE_FEATURES`; default
    :func:`default_fqe_features`), ``fqe_ridge`` its L2
    penalty, ``fqe_iterations`` its backups (default: the longest episode, which reaches the
    fixed point of a time-indexed Q), cross-fitted over ``fqe_folds`` folds of episodes
    (:func:`fqe_values`; 1 fits in-sample).

    Diagnostics, the same on every row: ``ess`` (Kish, of the final trajectory weights),
    ``ess_over_n``, ``max_weight`` (largest share of the total weight) and ``mean_weight``
    ((1/n) sum_i w_i). The behavior expectation of w is exactly 1 for any target it covers, so a
    mean weight far below 1 says the log lacks the episodes the target would produce, which the
    ESS (a measure of how concentrated the weights are, not of how large) cannot see.

    Raises :class:`OPEInputError` on invalid input or, with
    ``on_uncovered="raise"``, when the target puts mass on an action the behavior never takes.
    """
    names = parse_estimators(estimators)
    trajs = list(trajectories)
    dists = [np.asarray(d, dtype=np.float64) for d in target_dists]
    if len(dists) != len(trajs):
        raise OPEInputError(
            f"target_dists has {len(dists)} episodes but there are {len(trajs)} trajectories"
        )
    rewards = [tr.rews for tr in trajs]
    behavior = [tr.behavior_probs for tr in trajs]
    actions = [tr.acts for tr in trajs]
    q_values = v_values = None
    if any(e in ("dr", "wdr") for e in names):
        feats = fqe_feature_map(fqe_features)(trajs)
        dones = []
        for tr in trajs:
            d = np.zeros(len(tr), dtype=bool)
            d[-1] = bool(tr.terminated)
            dones.append(d)
        q_values, v_values = fqe_values(
            feats,
            actions,
            rewards,
            dones,
            dists,
            gamma=gamma,
            n_iterations=fqe_iterations or max(len(tr) for tr in trajs),
            ridge=fqe_ridge,
            folds=fqe_folds,
        )
    mean_weight = _mean_final_weight(behavior, dists, actions)
    rows = []
    for name in names:
        res = estimate_from_distributions(
            rewards,
            behavior,
            dists,
            actions,
            estimator=name,
            gamma=gamma,
            on_uncovered=on_uncovered,  # type: ignore[arg-type]
            q_values=q_values if name in ("dr", "wdr") else None,
            v_values=v_values if name in ("dr", "wdr") else None,
            n_bootstrap=n_bootstrap,
            seed=seed,
        )
        rows.append(
            {
                "estimator": name,
                "value": res.value,
                "ci_lo": res.ci[0],
                "ci_hi": res.ci[1],
                "ess": res.ess,
                "ess_over_n": res.ess / res.n,
                "max_weight": res.max_weight,
                "mean_weight": mean_weight,
                "uncovered_mass": res.uncovered_mass,
                "n": res.n,
            }
        )
    return pd.DataFrame(rows, columns=list(COLUMNS))


def _mean_final_weight(
    behavior: Sequence[np.ndarray], target: Sequence[np.ndarray], actions: Sequence[np.ndarray]
) -> float:
    """(1/n) sum_i w_{i,0:T-1}, computed in log space; nan if the inputs are not valid yet."""
    try:
        idx = [np.arange(len(a)) for a in actions]
        pb = [np.asarray(b, np.float64)[i, a] for b, i, a in zip(behavior, idx, actions)]
        pe = [np.asarray(t, np.float64)[i, a] for t, i, a in zip(target, idx, actions)]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            final = log_weights(pb, pe)[:, -1]
            top = np.max(final)
            if not np.isfinite(top):
                return 0.0 if top == -np.inf else float("nan")
            return float(np.exp(top) * np.mean(np.exp(final - top)))
    except (IndexError, ValueError):
        return float("nan")


def ess_warning(policy_name: str, df: pd.DataFrame) -> str | None:
    """A one-line warning when the estimates rest on few effective episodes (ESS / n < 0.1) or
    the mean importance weight is far below its expectation 1 (< :data:`MEAN_WEIGHT_WARNING`:
    the log holds few of the episodes the target would produce, which ESS alone cannot see)."""
    if df.empty:
        return None
    r = df.iloc[0]
    problems = []
    if not r["ess_over_n"] >= ESS_WARNING:
        problems.append(
            f"ESS/n = {r['ess_over_n']:.3g} < {ESS_WARNING:g} (ESS {r['ess']:.3g} of "
            f"{int(r['n'])} episodes)"
        )
    mean_w = r.get("mean_weight", float("nan"))
    if np.isfinite(mean_w) and mean_w < MEAN_WEIGHT_WARNING:
        problems.append(f"mean importance weight {mean_w:.3g} (expected 1)")
    if not problems:
        return None
    return (
        f"warning: {policy_name}: {'; '.join(problems)}: the target is far from the behavior "
        "and these estimates are unreliable"
    )


__all__ = [
    "COLUMNS",
    "ESS_WARNING",
    "MEAN_WEIGHT_WARNING",
    "LOG_SEED_BASE",
    "LOG_SEED_END",
    "EpsilonGreedyPolicy",
    "ResimulationError",
    "action_classes",
    "behavior_policy",
    "behavior_spec",
    "check_behavior",
    "FQE_FEATURES",
    "action_fqe_features",
    "default_fqe_features",
    "fqe_feature_map",
    "ess_warning",
    "evaluate_offline",
    "fqe_values",
    "log_behavior",
    "load_target",
    "log_seeds",
    "merge_equivalent",
    "parse_estimators",
    "resimulate",
    "target_probs",
    "target_probs_many",
]
