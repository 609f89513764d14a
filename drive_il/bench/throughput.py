"""Throughput accounting of a sweep: the environment steps each run took, its steps per second,
and the sweep's wall time against its simulator bound.

Every run counts the steps of the environments it built (:func:`drive_il.envs.env_steps_taken`;
the planner's lookahead simulates on copies of the road and is not an env step). The plain
environment's step rate, measured once by the bench on the sweep's preset with random actions,
is the floor every rollout pays, so

    bound = (sum over runs of env steps) / (plain steps per second) / workers

is the shortest wall time the sweep could take on this machine; ``wall / bound`` says how far
the planner, the learners' training and the scheduling keep it from that bound.
"""

from __future__ import annotations

import resource
import sys
import time
from typing import Any

import numpy as np


def peak_rss_mb(who: int = resource.RUSAGE_SELF) -> float:
    """Peak resident set size in MB of this process (``RUSAGE_SELF``) or of its largest waited-for
    child (``RUSAGE_CHILDREN``)."""
    kb = resource.getrusage(who).ru_maxrss
    return float(kb) / (1024.0 if sys.platform != "darwin" else 1024.0 * 1024.0)


def plain_step_rate(preset: str, *, steps: int = 60, seed: int = 0) -> float:
    """Plain environment steps per second on ``preset``: uniformly random actions (seeded),
    resetting at episode ends, with the project's observation. Seed 0 is a training seed: the
    measurement uses no evaluation episode."""
    from drive_il.envs import make_env
    from drive_il.spaces import N_ACTIONS

    rng = np.random.default_rng(seed)
    env = make_env(preset)
    try:
        env.reset(seed=seed)
        t0 = time.perf_counter()
        for _ in range(steps):
            _, _, term, trunc, _ = env.step(int(rng.integers(N_ACTIONS)))
            if term or trunc:
                env.reset()
        return steps / (time.perf_counter() - t0)
    finally:
        env.close()


def throughput(
    rows: list[dict[str, Any]], *, wall: float, workers: int, plain_steps_per_s: float | None
) -> dict[str, Any]:
    """The sweep's totals: env steps, steps per second over the wall time, the simulator bound
    and the wall time's ratio to it, the largest worker's peak memory. Rows of runs made by a
    version without the step count (resumed sweeps) are left out of the totals and counted."""
    counted = [r for r in rows if isinstance(r.get("env_steps_taken"), (int, float))]
    steps = int(sum(r["env_steps_taken"] for r in counted))
    out: dict[str, Any] = {
        "runs": len(rows),
        "runs_counted": len(counted),
        "env_steps": steps,
        "wall_time_s": wall,
        "steps_per_s": steps / wall if wall > 0 else None,
        "workers": workers,
        "plain_steps_per_s": plain_steps_per_s,
        "run_peak_rss_mb_max": max(
            (float(r["peak_rss_mb"]) for r in rows if r.get("peak_rss_mb") is not None),
            default=None,
        ),
    }
    if plain_steps_per_s and steps:
        bound = steps / plain_steps_per_s / max(workers, 1)
        out["simulator_bound_s"] = bound
        out["wall_over_bound"] = wall / bound
    return out


def throughput_lines(t: dict[str, Any]) -> list[str]:
    """The report's bullet lines for :func:`throughput`'s figures."""
    lines = [
        f"env steps: {t['env_steps']:,} over {t['runs_counted']} of {t['runs']} runs"
        f" ({t['steps_per_s'] or 0:.1f} steps/s over the sweep's wall time, {t['workers']}"
        " workers)"
    ]
    if t.get("simulator_bound_s") is not None:
        lines.append(
            f"simulator bound: {t['simulator_bound_s']:.0f} s (env steps / plain env"
            f" {t['plain_steps_per_s']:.1f} steps/s / {t['workers']} workers); wall time"
            f" {t['wall_time_s']:.0f} s = {t['wall_over_bound']:.2f}x the bound"
        )
    mem = [
        f"{k} {t[v]:.0f} MB"
        for k, v in (
            ("largest run", "run_peak_rss_mb_max"),
            ("sweep process", "parent_peak_rss_mb"),
            ("largest worker", "children_peak_rss_mb"),
        )
        if t.get(v) is not None
    ]
    if mem:
        lines.append("peak resident memory: " + ", ".join(mem))
    return lines
