"""Seeded rollouts of any :class:`~drive_il.types.Policy`, in parallel worker processes.

Episode ``i`` is a pure function of ``(policy, preset, obs_type, seed_i)``: the env is reset with
``seed_i`` and actions are sampled from ``np.random.default_rng(seed_i)``. Episodes are collected
in seed order whatever the worker count, so the same seeds give byte-identical datasets with 1
or N workers.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol

import numpy as np

from drive_il.envs import EnvPreset, counted_imap, get_preset, make_env
from drive_il.errors import DriveILError
from drive_il.features import reward_features
from drive_il.spaces import N_ACTIONS, N_FEATURES
from drive_il.types import Policy, Trajectory


class Labeler(Protocol):
    """What labels the visited states of a rollout: a policy's ``action_probs``, or None where it
    declines to label a state (DAgger's selective queries)."""

    def action_probs(self, obs: Any, env: Any) -> np.ndarray | None: ...


@dataclasses.dataclass(frozen=True)
class Episode:
    """A trajectory, its summary statistics, and (when asked) the labeler's action distributions."""

    trajectory: Trajectory
    stats: dict[str, Any]
    labels: np.ndarray | None = None
    """(T, N_ACTIONS) action distributions of the labeling policy at each visited state; a row of
    NaN where the labeler declined to label the state (its ``action_probs`` returned None)."""


def validate_probs(p: np.ndarray, where: str) -> np.ndarray:
    p = np.asarray(p, dtype=float)
    if p.shape != (N_ACTIONS,) or not np.isfinite(p).all() or (p < 0).any():
        raise ValueError(f"{where}: invalid action distribution {p!r}")
    if abs(p.sum() - 1.0) > 1e-6:
        raise ValueError(f"{where}: action probabilities sum to {p.sum():.6f}, not 1")
    return p


def step_with_features(env: Any, action: int) -> tuple[Any, float, bool, bool, dict, np.ndarray]:
    """``env.step(action)`` and the step's features phi(s, a): :func:`~drive_il.features.
    reward_features` of the simulator state the action reached, its lane change measured against
    the target lane before the step. Every recorded step's features come from here (rollouts,
    replays, the PPO generator's steps). Returns ``(obs, reward, terminated, truncated, info,
    phi)``."""
    u = env.unwrapped
    prev_lane = int(u.vehicle.target_lane_index[2])
    obs, r, terminated, truncated, info = env.step(action)
    return (
        obs,
        float(r),
        bool(terminated),
        bool(truncated),
        info,
        reward_features(u, action, prev_lane),
    )


def run_episode(
    policy: Policy,
    env: Any,
    seed: int,
    *,
    labeler: Labeler | None = None,
    max_steps: int | None = None,
) -> Episode:
    """Roll ``policy`` out for one episode from ``env.reset(seed=seed)``."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    u = env.unwrapped
    obs_l: list[Any] = [obs]
    acts: list[int] = []
    rews: list[float] = []
    feats: list[np.ndarray] = []
    probs: list[np.ndarray] = []
    labels: list[np.ndarray] = []
    speeds, lane_changes, right_share, x0 = [], 0, [], float(u.vehicle.position[0])
    terminated = truncated = False
    while not (terminated or truncated):
        if max_steps is not None and len(acts) >= max_steps:
            truncated = True
            break
        if labeler is not None:
            lab = labeler.action_probs(obs, env)
            labels.append(
                np.full(N_ACTIONS, np.nan)
                if lab is None
                else validate_probs(lab, f"seed {seed} labeler")
            )
        p = validate_probs(policy.action_probs(obs, env), f"{policy.name} at seed {seed}")
        a = int(p.argmax()) if p.max() >= 1.0 - 1e-12 else int(rng.choice(N_ACTIONS, p=p))
        obs, r, terminated, truncated, info, phi = step_with_features(env, a)
        obs_l.append(obs)
        acts.append(a)
        rews.append(float(r))
        feats.append(phi)
        probs.append(p)
        speeds.append(float(info.get("speed", u.vehicle.speed)))
        lane_changes += int(phi[10] > 0)
        right_share.append(float(phi[9]))
    traj = Trajectory(
        obs=np.asarray(obs_l, dtype=np.float32),
        acts=np.asarray(acts, dtype=np.int64),
        rews=np.asarray(rews, dtype=np.float64),
        features=np.asarray(feats, dtype=np.float64).reshape(-1, N_FEATURES),
        behavior_probs=np.asarray(probs, dtype=np.float64).reshape(-1, N_ACTIONS),
        terminated=bool(terminated),
        truncated=bool(truncated),
        seed=int(seed),
        obs_type=_obs_type(env),
    )
    stats = {
        "policy": policy.name,
        "seed": int(seed),
        "return": traj.ret,
        "length": len(traj),
        "crashed": traj.crashed,
        "mean_speed": float(np.mean(speeds)) if speeds else float("nan"),
        "lane_changes": lane_changes,
        "right_lane_share": float(np.mean(right_share)) if right_share else float("nan"),
        "distance": float(u.vehicle.position[0]) - x0,
    }
    lab = np.asarray(labels).reshape(-1, N_ACTIONS) if labeler is not None else None
    return Episode(traj, stats, lab)


class ReplayError(DriveILError):
    """Re-simulating a stored trajectory did not reproduce it (another preset, observation type,
    seed or environment version than the one that recorded it)."""


REPLAY_HINT = "another preset, observation type or environment version than the trajectory's"


def replay(
    env: Any,
    traj: Trajectory,
    *,
    where: str | None = None,
    check_obs: bool = True,
    check_rewards: bool = False,
    check_features: bool = False,
    obs_atol: float = 1e-4,
    rew_atol: float = 1e-6,
    feat_atol: float = 1e-6,
) -> Iterator[tuple[int, Any]]:
    """Re-simulate ``traj`` in ``env``: highway-env is deterministic given the reset seed and the
    actions. Yields ``(t, obs)`` with ``env`` in the state of step ``t``, before its action,
    which the generator takes when resumed (callers may query planners on ``env`` meanwhile:
    they search on copies).

    Checked along the way, as asked: every observation against ``traj.obs`` (``check_obs``;
    off when ``env`` observes another type than the one stored), every reward
    (``check_rewards``) and every step's features phi(s_t, a_t) (``check_features``) against
    the stored ones, and that the episode ends exactly where the stored one ends. A difference
    raises :class:`ReplayError` naming the trajectory (``where``) and the step.
    """
    name = where or f"trajectory (seed {traj.seed})"

    def fail(msg: str) -> ReplayError:
        return ReplayError(f"re-simulating {name}: {msg} ({REPLAY_HINT})")

    def same_obs(obs: Any, t: int) -> None:
        ref = traj.obs[t]
        arr = np.asarray(obs, dtype=np.float64)
        if arr.shape != ref.shape:
            raise fail(f"observation shape {arr.shape} at step {t}, stored {ref.shape}")
        diff = float(np.max(np.abs(arr - ref))) if arr.size else 0.0
        if not diff <= obs_atol:
            raise fail(f"diverged at step {t} (max |observation difference| {diff:.3g})")

    obs, _ = env.reset(seed=int(traj.seed))
    done = False
    n = len(traj)
    for t, a in enumerate(np.asarray(traj.acts, dtype=int)):
        if done:
            raise fail(f"the episode ended after {t} of {n} steps")
        if check_obs:
            same_obs(obs, t)
        yield t, obs
        f = None
        if check_features:
            obs, r, terminated, truncated, _, f = step_with_features(env, int(a))
        else:
            obs, r, terminated, truncated, _ = env.step(int(a))
        done = bool(terminated or truncated)
        if check_rewards and not abs(float(r) - float(traj.rews[t])) <= rew_atol:
            raise fail(f"reward {float(r):.6g} at step {t}, stored {float(traj.rews[t]):.6g}")
        if f is not None and not np.allclose(f, traj.features[t], atol=feat_atol, equal_nan=True):
            raise fail(f"features diverged at step {t}")
    if check_obs:
        same_obs(obs, n)
    if done != bool(traj.terminated or traj.truncated):
        ends = "ends" if done else "does not end"
        raise fail(f"the episode {ends} after {n} steps, unlike the stored one")


def _obs_type(env: Any) -> str:
    return getattr(env, "drive_il_obs_type", "features")


# -- parallel collection ------------------------------------------------------------------------
_WORKER: dict[str, Any] = {}


def _init_worker(preset: EnvPreset, obs_type: str) -> None:
    if "torch" in sys.modules:  # one thread per worker process; never import torch just for this
        sys.modules["torch"].set_num_threads(1)
    _WORKER["env"] = make_env(preset, obs_type=obs_type)


def _work(job: tuple[Policy, int, Labeler | None, int | None]) -> Episode:
    policy, seed, labeler, max_steps = job
    return run_episode(policy, _WORKER["env"], seed, labeler=labeler, max_steps=max_steps)


def iter_episodes(
    policy: Policy,
    preset: str | EnvPreset,
    seeds: Sequence[int],
    *,
    obs_type: str = "features",
    workers: int = 1,
    labeler: Labeler | None = None,
    max_steps: int | None = None,
) -> Iterator[Episode]:
    """Yield one :class:`Episode` per seed, in seed order, from ``workers`` processes."""
    p = get_preset(preset)
    jobs = [(policy, int(s), labeler, max_steps) for s in seeds]
    if workers <= 1 or len(jobs) <= 1:
        _init_worker(p, obs_type)
        try:
            for job in jobs:
                yield _work(job)
        finally:
            _WORKER.pop("env").close()
        return
    ctx = mp.get_context("fork")
    with ctx.Pool(
        min(workers, len(jobs)), initializer=_init_worker, initargs=(p, obs_type)
    ) as pool:
        yield from counted_imap(pool, _work, jobs)


def collect(
    policy: Policy,
    preset: str | EnvPreset,
    seeds: Sequence[int],
    *,
    obs_type: str = "features",
    workers: int = 1,
    labeler: Labeler | None = None,
    max_steps: int | None = None,
    progress: bool = False,
    desc: str | None = None,
    on_episode: Callable[[Episode], None] | None = None,
) -> list[Episode]:
    """All episodes of :func:`iter_episodes` as a list, with an optional tqdm progress bar."""
    it = iter_episodes(
        policy,
        preset,
        seeds,
        obs_type=obs_type,
        workers=workers,
        labeler=labeler,
        max_steps=max_steps,
    )
    if progress:
        from tqdm import tqdm

        it = tqdm(it, total=len(seeds), desc=desc or policy.name, unit="ep", leave=False)
    out = []
    for ep in it:
        if on_episode is not None:
            on_episode(ep)
        out.append(ep)
    return out
