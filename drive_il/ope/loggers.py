"""Logs from several behavior policies ("loggers"), each driving a share of the episodes.

A mixture of loggers is a list of POLICY specs (:mod:`drive_il.policies`) with shares s_l > 0
summing to 1, written ``POLICY=SHARE`` on the command line (``expert:fast@0.05=0.4``,
``expert:fast+eps=0.1=0.3``, ``bc.pt=0.3``). Episode i (seed ``seed + i``) is driven by the
logger drawn with probability s_l from a generator seeded by the episode's seed alone
(:func:`assign_loggers`): independent draws, so the episodes are i.i.d. draws from the mixture
(what the balance heuristic and the concentration bounds assume), the same command gives the
same log, and the first m episodes of a longer log are the m-episode log. With one logger the
episodes are exactly those of :func:`drive_il.ope.logs.log_behavior`.

At every step of every episode the log records every logger's full action distribution
(``logger_probs``, (T, L, N_ACTIONS)): the planners' distributions need the live simulator, so
they are computed while logging, planners that differ only in temperature sharing one Q. It
also records the equivalence classes of the actions (:func:`drive_il.ope.targets.action_classes`,
(T, N_ACTIONS)): equivalent actions have the same effect, so importance ratios can be taken
between the classes (:meth:`LoggerLog.logged_probs`). Policies that never drive can be recorded
too (``record``: targets whose distributions need the live simulator, computed once at logging
time instead of by a second re-simulation pass). A log is stored as a drive-il dataset
whose extras hold these arrays and each episode's ``logger`` (:mod:`drive_il.data.io`), with the
specs and shares in the metadata; a dataset of one behavior, written before several loggers
existed, reads as a log of one logger (:func:`load_logger_log`).

Light: importing this module imports numpy only; logging imports the simulator when it runs.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from drive_il.errors import DriveILError
from drive_il.ope.classes import lumped
from drive_il.ope.estimators import SUM_TOL
from drive_il.ope.logs import episode_name
from drive_il.ope.mixture import check_logger_probs, check_shares
from drive_il.seeds import LOG_SEED_BASE
from drive_il.spaces import N_ACTIONS
from drive_il.types import ProbsPolicy, Trajectory

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

LOGGER_STREAM = 2024
"""Entropy tag of the generator that draws an episode's logger from its seed (apart from the
generator of its actions, ``default_rng(seed)``)."""
LOGGER_FORMAT = "drive-il-loggers"
"""``metadata["loggers_format"]`` of a log written by :func:`save_logger_log`."""


# ------------------------------------------------------------------------------- specs, shares
def parse_logger(text: str) -> tuple[str, float]:
    """``POLICY=SHARE`` -> (POLICY, SHARE); the share after the last ``=`` (a spec may hold
    ``+eps=E``), a finite number in (0, 1]. The policy spec itself is checked by
    :func:`drive_il.policies.check_policy_spec`."""
    spec, eq, share_text = str(text).rpartition("=")
    if not eq or not spec or spec.endswith("+eps"):
        raise DriveILError(f"logger {text!r}: give POLICY=SHARE (e.g. expert:fast@0.05=0.4)")
    try:
        share = float(share_text)
    except ValueError:
        raise DriveILError(f"logger {text!r}: share {share_text!r} is not a number") from None
    if not math.isfinite(share) or not 0.0 < share <= 1.0:
        raise DriveILError(f"logger {text!r}: share {share_text} must be in (0, 1]")
    return spec, share


def check_loggers(specs: Sequence[str], shares: Sequence[float]) -> FloatArray:
    """Shares of distinct loggers, checked (each > 0, summing to 1 within 1e-6)."""
    if not specs:
        raise DriveILError("no logger given")
    seen = set()
    for spec in specs:
        if spec in seen:
            raise DriveILError(f"logger {spec!r} is given twice; give it once with both shares")
        seen.add(spec)
    return check_shares(shares, len(specs))


def assign_loggers(seeds: Sequence[int], shares: npt.ArrayLike) -> IntArray:
    """The logger of each episode: logger l with probability s_l, drawn independently from a
    generator seeded by (:data:`LOGGER_STREAM`, the episode's seed)."""
    cum = np.cumsum(np.asarray(shares, dtype=np.float64))
    draws = [np.random.default_rng([LOGGER_STREAM, int(s)]).random() for s in seeds]
    return np.minimum(np.searchsorted(cum, draws, side="right"), len(cum) - 1).astype(np.int64)


# ------------------------------------------------------------------------------- the log
@dataclasses.dataclass(frozen=True, eq=False)
class LoggerLog:
    """Episodes logged by several loggers, with every logger's distribution at every step."""

    trajectories: list[Trajectory]
    """The episodes; ``behavior_probs`` are those of the logger that drove each."""
    specs: tuple[str, ...]
    """The loggers' POLICY specs."""
    shares: FloatArray
    """(L,) probability of each logger driving an episode."""
    logger: IntArray
    """(n,) the logger that drove each episode."""
    logger_probs: list[FloatArray]
    """Per episode (T, L, N_ACTIONS): every logger's action distribution at every step."""
    action_classes: list[IntArray] | None = None
    """Per episode (T, N_ACTIONS): the smallest action with the same effect as each action
    (:func:`drive_il.ope.targets.action_classes`); None when not recorded."""
    recorded: tuple[str, ...] = ()
    """POLICY specs of policies that never drove but whose distributions were recorded at
    every step while logging (targets whose distributions need the live simulator)."""
    recorded_probs: list[FloatArray] | None = None
    """Per episode (T, len(recorded), N_ACTIONS), when ``recorded`` is not empty."""

    def __post_init__(self) -> None:
        n, n_loggers = len(self.trajectories), len(self.specs)
        if not n:
            raise DriveILError("no logged episodes")
        if np.shape(self.shares) != (n_loggers,) or np.shape(self.logger) != (n,):
            raise DriveILError(
                f"{n_loggers} loggers need {n_loggers} shares and {n} episodes one logger "
                f"index each, got {np.shape(self.shares)} and {np.shape(self.logger)}"
            )
        lists: list[tuple[str, Sequence[np.ndarray], tuple[int, ...]]] = [
            ("logger_probs", self.logger_probs, (n_loggers, N_ACTIONS))
        ]
        if self.action_classes is not None:
            lists.append(("action_classes", self.action_classes, (N_ACTIONS,)))
        if self.recorded:
            if self.recorded_probs is None:
                raise DriveILError(f"recorded policies {self.recorded} without their probs")
            lists.append(("recorded_probs", self.recorded_probs, (len(self.recorded), N_ACTIONS)))
        for name, arrays, tail in lists:
            if len(arrays) != n:
                raise DriveILError(f"{name} for {len(arrays)} episodes, but {n} episodes")
            for i, (tr, a) in enumerate(zip(self.trajectories, arrays)):
                if np.shape(a) != (len(tr), *tail):
                    raise DriveILError(
                        f"{name}: {episode_name(i, tr)}: shape {np.shape(a)}, expected "
                        f"{(len(tr), *tail)}"
                    )

    @property
    def n_loggers(self) -> int:
        return len(self.specs)

    def names(self) -> list[str]:
        """How errors name each episode: ``logged episode 3 (seed 5000003)``."""
        return [episode_name(i, tr) for i, tr in enumerate(self.trajectories)]

    def logged_probs(self, dists: Sequence[np.ndarray] | None = None) -> list[FloatArray]:
        """Per episode, the probability of each logged action: of every logger, (T, L), or of
        ``dists`` (per episode (T, N_ACTIONS), e.g. a target's), (T,). With recorded action
        classes, the probability of the logged action's class (summed over the actions
        equivalent to it): importance ratios between classes, which have the same value and a
        smaller variance than between actions."""
        out = []
        for i, tr in enumerate(self.trajectories):
            p = self.logger_probs[i] if dists is None else np.asarray(dists[i], np.float64)
            out.append(_logged(p, tr.acts, None if self.action_classes is None else
                               self.action_classes[i]))  # fmt: skip
        return out

    def mixture(self) -> list[FloatArray]:
        """Per episode (T, N_ACTIONS): sum_l s_l pi_l(. | s_t), the loggers' average
        distribution at each logged state."""
        return [np.einsum("l,tla->ta", self.shares, p) for p in self.logger_probs]

    def subset(self, idx: Sequence[int]) -> LoggerLog:
        """The log of episodes ``idx`` (same loggers and shares)."""
        idx = list(idx)
        return dataclasses.replace(
            self,
            trajectories=[self.trajectories[i] for i in idx],
            logger=self.logger[idx],
            logger_probs=[self.logger_probs[i] for i in idx],
            action_classes=None
            if self.action_classes is None
            else [self.action_classes[i] for i in idx],
            recorded_probs=None
            if self.recorded_probs is None
            else [self.recorded_probs[i] for i in idx],
        )

    def check(self) -> None:
        """Shares, indices and every logger's distributions valid; the driving logger's is the
        episode's ``behavior_probs``; some logger could take each logged action, and the driving
        one every action of its episode. Raises :class:`DriveILError` naming episode and step."""
        check_loggers(self.specs, list(self.shares))
        bad = (self.logger < 0) | (self.logger >= self.n_loggers)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise DriveILError(
                f"{episode_name(i, self.trajectories[i])}: logger index {self.logger[i]} not in "
                f"[0, {self.n_loggers})"
            )
        names = self.names()
        _check_dists(self.logger_probs, self.specs, "logger", names)
        if self.recorded_probs is not None:
            _check_dists(self.recorded_probs, self.recorded, "recorded policy", names)
        check_logger_probs(self.logged_probs(), self.n_loggers, self.logger, names)
        for i, (tr, p) in enumerate(zip(self.trajectories, self.logger_probs)):
            own = p[:, int(self.logger[i])]
            diff = np.abs(own - np.asarray(tr.behavior_probs, np.float64)).max(axis=1)
            if (diff > SUM_TOL).any():
                t = int(np.flatnonzero(diff > SUM_TOL)[0])
                raise DriveILError(
                    f"{names[i]}, step {t}: behavior_probs differ from the distribution of "
                    f"logger {int(self.logger[i])}, which drove the episode"
                )

    def extras(self) -> list[dict[str, Any]]:
        """Per-episode extras of the dataset (:func:`drive_il.data.io.save_dataset`)."""
        out: list[dict[str, Any]] = []
        for i in range(len(self.trajectories)):
            ex: dict[str, Any] = {"logger_probs": self.logger_probs[i]}
            ex["logger"] = int(self.logger[i])
            if self.action_classes is not None:
                ex["action_classes"] = self.action_classes[i]
            if self.recorded_probs is not None and self.recorded:
                ex["recorded_probs"] = self.recorded_probs[i]
            out.append(ex)
        return out

    def metadata(self) -> dict[str, Any]:
        """What the dataset metadata records about the loggers."""
        counts = np.bincount(self.logger, minlength=self.n_loggers)
        return {
            "loggers_format": LOGGER_FORMAT,
            "loggers": [
                {"policy": spec, "share": float(s), "episodes": int(c)}
                for spec, s, c in zip(self.specs, self.shares, counts)
            ],
            "behavior": " + ".join(f"{s:g} {spec}" for spec, s in zip(self.specs, self.shares)),
            "recorded": list(self.recorded),
        }


def _check_dists(
    probs: Sequence[np.ndarray], specs: Sequence[str], what: str, names: Sequence[str]
) -> None:
    """Every (T, K, N_ACTIONS) row a distribution; errors name episode, step and policy."""
    for i, p in enumerate(probs):
        ok = np.isfinite(p).all(axis=2)
        if not ok.all():
            t, k = (int(x) for x in np.argwhere(~ok)[0])
            raise DriveILError(
                f"{names[i]}, step {t}: {what} {k} ({specs[k]})'s probabilities are missing"
            )
        off = ((p < 0) | (p > 1)).any(axis=2) | (np.abs(p.sum(axis=2) - 1.0) > SUM_TOL)
        if off.any():
            t, k = (int(x) for x in np.argwhere(off)[0])
            raise DriveILError(
                f"{names[i]}, step {t}: {what} {k} ({specs[k]})'s probabilities are not a "
                f"distribution ({np.round(p[t, k], 8).tolist()})"
            )


def _logged(p: np.ndarray, acts: np.ndarray, classes: np.ndarray | None) -> FloatArray:
    """p[t, ..., a_t], or summed over the actions equivalent to a_t at step t."""
    if classes is not None:
        p = lumped(p, classes)
    return np.asarray(p[np.arange(len(acts)), ..., acts], dtype=np.float64)


def single_logger(trajectories: Sequence[Trajectory], spec: str) -> LoggerLog:
    """A log of one behavior (``behavior_probs``), as a log of one logger with share 1."""
    trajs = list(trajectories)
    return LoggerLog(
        trajectories=trajs,
        specs=(spec,),
        shares=np.ones(1),
        logger=np.zeros(len(trajs), dtype=np.int64),
        logger_probs=[np.asarray(tr.behavior_probs, np.float64)[:, None, :] for tr in trajs],
    )


# ------------------------------------------------------------------------------- logging
class _Recorder(ProbsPolicy):
    """Drives with one logger and records, at every state, every logger's distribution and the
    action classes (planners sharing a Q compute it once)."""

    def __init__(self, policies: Sequence[Any]) -> None:  # loggers first, then recorded ones
        from drive_il.ope.targets import plan_policies

        self.policies = list(policies)
        self.plan, self.obs_only = plan_policies(self.policies)
        self.start(0)

    def start(self, driver: int) -> None:
        self.driver = driver
        self.name = self.policies[driver].name
        self.rows: list[np.ndarray] = []
        self.classes: list[np.ndarray] = []

    def action_probs(self, obs: np.ndarray, env: Any) -> np.ndarray:
        from drive_il.ope.targets import action_classes
        from drive_il.policies import observation_probs

        d = np.empty((len(self.policies), N_ACTIONS))
        for planner, members in self.plan.groups:
            q = planner.q_values(env)
            for k, fn in members:
                d[k] = fn(q)
        for k, p in self.plan.env_policies:
            d[k] = p.action_probs(obs, env)
        for k in self.obs_only:
            d[k] = observation_probs(self.policies[k], np.asarray(obs)[None])[0]
        self.rows.append(d)
        self.classes.append(action_classes(env))
        return d[self.driver]


def _log_job(job: tuple[int, int]) -> tuple[Trajectory, np.ndarray, np.ndarray]:
    from drive_il.data.rollout import run_episode
    from drive_il.ope.pool import env_for, shared

    seed, driver = job
    rec: _Recorder = shared("recorder")
    rec.start(driver)
    ep = run_episode(rec, env_for(shared("obs_type")), seed)
    return ep.trajectory, np.stack(rec.rows), np.stack(rec.classes).astype(np.int64)


def log_loggers(
    specs: Sequence[str],
    shares: Sequence[float],
    *,
    preset: str,
    episodes: int,
    seed: int = LOG_SEED_BASE,
    workers: int = 1,
    obs_type: str = "features",
    progress: bool = False,
    record: Sequence[str] = (),
) -> LoggerLog:
    """Log ``episodes`` episodes on seeds ``seed ..`` (logging range), each driven by a logger
    drawn by :func:`assign_loggers`, recording every logger's distribution, the distributions
    of the policies ``record`` (which never drive) and the action classes at every step;
    checked (:meth:`LoggerLog.check`) before it is returned. Every input is checked before
    anything is rolled out."""
    from drive_il.envs import get_preset
    from drive_il.ope.pool import map_episodes
    from drive_il.policies import check_policy_spec, load_policy
    from drive_il.seeds import log_seeds

    s = check_loggers(specs, shares)
    record = [spec for spec in record if spec not in specs]
    for spec in [*specs, *record]:
        check_policy_spec(spec)
    get_preset(preset)
    seeds = log_seeds(episodes, seed)
    policies = [load_policy(spec) for spec in [*specs, *record]]
    for spec, pol in zip([*specs, *record], policies):
        want = getattr(pol, "obs_type", None)
        if want is not None and want != obs_type:
            raise DriveILError(
                f"logger {spec} decides from {want!r} observations; log with --obs-type {want}"
            )
    logger = assign_loggers(seeds, s)
    rows = map_episodes(
        _log_job,
        [(int(sd), int(k)) for sd, k in zip(seeds, logger)],
        preset=preset,
        workers=workers,
        progress=progress,
        desc="log " + ", ".join(specs),
        recorder=_Recorder(policies),
        obs_type=obs_type,
    )
    n_loggers = len(specs)
    log = LoggerLog(
        trajectories=[r[0] for r in rows],
        specs=tuple(specs),
        shares=s,
        logger=logger,
        logger_probs=[r[1][:, :n_loggers] for r in rows],
        action_classes=[r[2] for r in rows],
        recorded=tuple(record),
        recorded_probs=[r[1][:, n_loggers:] for r in rows] if record else None,
    )
    log.check()
    return log


def target_dists_on_log(
    log: LoggerLog,
    specs: Sequence[str],
    policies: Sequence[Any],
    *,
    preset: str,
    workers: int = 1,
    progress: bool = False,
) -> list[list[np.ndarray]]:
    """Every target's (T_i, N_ACTIONS) distributions at the logged states, not merged over
    equivalent actions (:func:`drive_il.ope.offline.evaluate_logged` takes class ratios
    itself): a target that is one of the loggers or of the recorded policies (the same spec)
    reads its distributions off the log, exactly as they were computed while logging; the
    others come from
    :func:`drive_il.ope.targets.target_probs_many` (one re-simulation pass for all)."""
    from drive_il.ope.targets import target_probs_many

    own = {spec: k for k, spec in enumerate(log.specs)}
    kept = {spec: k for k, spec in enumerate(log.recorded)}
    todo = [k for k, spec in enumerate(specs) if spec not in own and spec not in kept]
    fresh = (
        target_probs_many(
            [policies[k] for k in todo],
            log.trajectories,
            preset=preset,
            workers=workers,
            progress=progress,
            merge_equivalent_actions=False,
        )
        if todo
        else []
    )
    out: list[list[np.ndarray]] = []
    for k, spec in enumerate(specs):
        if spec in own:
            out.append([p[:, own[spec]] for p in log.logger_probs])
        elif spec in kept and log.recorded_probs is not None:
            out.append([p[:, kept[spec]] for p in log.recorded_probs])
        else:
            out.append(fresh[todo.index(k)])
    return out


# ------------------------------------------------------------------------------- storage
def save_logger_log(
    path: str | Path, log: LoggerLog, metadata: dict[str, Any] | None = None, *, overwrite: bool
) -> Path:
    """Write the log as a drive-il dataset (:func:`drive_il.data.io.save_dataset`) with the
    loggers' arrays as extras and their specs and shares in the metadata."""
    from drive_il.data.io import save_dataset

    meta = {**(metadata or {}), **log.metadata()}
    return save_dataset(path, log.trajectories, meta, overwrite=overwrite, extras=log.extras())


def logger_log_from(
    trajectories: Sequence[Trajectory], metadata: dict[str, Any], extras: Sequence[dict[str, Any]]
) -> LoggerLog:
    """The log of a loaded dataset: several loggers when its metadata says so, else one logger
    (``behavior_probs``) named by ``metadata["behavior"]``. Not yet checked."""
    trajs = list(trajectories)
    if metadata.get("loggers_format") != LOGGER_FORMAT:
        return single_logger(trajs, str(metadata.get("behavior", "behavior")))
    try:
        loggers = metadata["loggers"]
        specs = tuple(str(row["policy"]) for row in loggers)
        shares = np.array([float(row["share"]) for row in loggers])
        logger = np.array([int(ex["logger"]) for ex in extras], dtype=np.int64)
        probs = [np.asarray(ex["logger_probs"], np.float64) for ex in extras]
        classes = (
            [np.asarray(ex["action_classes"], np.int64) for ex in extras]
            if all("action_classes" in ex for ex in extras)
            else None
        )
        recorded = tuple(str(spec) for spec in metadata.get("recorded", ()))
        recorded_probs = (
            [np.asarray(ex["recorded_probs"], np.float64) for ex in extras] if recorded else None
        )
    except (KeyError, TypeError, ValueError) as e:
        raise DriveILError(f"corrupt loggers in the dataset ({type(e).__name__}: {e})") from None
    return LoggerLog(trajs, specs, shares, logger, probs, classes, recorded, recorded_probs)


def load_logger_log(path: str | Path) -> tuple[LoggerLog, dict[str, Any]]:
    """(log, metadata) of a dataset written by ``drive-il log``, checked."""
    from drive_il.data.io import load_dataset, load_extras

    trajs, meta = load_dataset(path)
    log = logger_log_from(trajs, meta, load_extras(path))
    log.check()
    return log, meta


__all__ = [
    "LOGGER_FORMAT",
    "LOGGER_STREAM",
    "LoggerLog",
    "assign_loggers",
    "check_loggers",
    "load_logger_log",
    "log_loggers",
    "logger_log_from",
    "parse_logger",
    "save_logger_log",
    "single_logger",
    "target_dists_on_log",
]
