"""One episode-level process pool for the OPE steps that need the simulator: logging several
loggers (:mod:`drive_il.ope.loggers`) and re-simulating logged episodes
(:mod:`drive_il.ope.targets`).

:func:`map_episodes` runs a job function over a list of jobs, in order, in this process or in
``workers`` forked processes. What every job shares (the policies, a plan) is passed once as
keyword arguments and read back with :func:`shared`; :func:`env_for` gives the calling process
its own environment of the preset for an observation type, made once and closed at the end.
"""

from __future__ import annotations

import multiprocessing as mp
import sys
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from drive_il.envs import counted_imap, make_env

J = TypeVar("J")
R = TypeVar("R")

_STATE: dict[str, Any] = {}


def shared(key: str) -> Any:
    """What :func:`map_episodes` was given as ``key`` (inside a job)."""
    return _STATE[key]


def env_for(obs_type: str) -> Any:
    """This process's environment of the pool's preset observing ``obs_type``."""
    envs = _STATE["envs"]
    if obs_type not in envs:
        envs[obs_type] = make_env(_STATE["preset"], obs_type=obs_type)
    return envs[obs_type]


def _init_worker() -> None:
    if "torch" in sys.modules:  # one thread per worker process; never import torch just for this
        sys.modules["torch"].set_num_threads(1)
    _STATE["envs"] = {}


def map_episodes(
    job: Callable[[J], R],
    jobs: Sequence[J],
    *,
    preset: str,
    workers: int = 1,
    progress: bool = False,
    desc: str = "episodes",
    **state: Any,
) -> list[R]:
    """``[job(j) for j in jobs]``, in order, from ``workers`` forked processes (here when 1),
    with ``state`` readable by :func:`shared` and envs by :func:`env_for` inside ``job``."""
    _STATE.clear()
    _STATE.update(state, preset=preset, envs={})
    try:
        if workers <= 1 or len(jobs) <= 1:
            return _progress(map(job, jobs), len(jobs), progress, desc)
        with mp.get_context("fork").Pool(min(workers, len(jobs)), initializer=_init_worker) as pool:
            # counted: the workers' env steps are added to this process's count
            return _progress(counted_imap(pool, job, jobs), len(jobs), progress, desc)
    finally:
        for env in _STATE.get("envs", {}).values():
            env.close()
        _STATE.clear()


def _progress(it: Any, total: int, show: bool, desc: str) -> list[Any]:
    if show:
        from tqdm import tqdm

        it = tqdm(it, total=total, desc=desc, unit="ep", leave=False)
    return list(it)


__all__ = ["env_for", "map_episodes", "shared"]
