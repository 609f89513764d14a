"""Throughput accounting: every env step counted once, in the process or through a pool, and the
sweep's totals and simulator bound computed from the runs' counts."""

from __future__ import annotations

import multiprocessing as mp

import pytest

from drive_il.bench.throughput import throughput, throughput_lines
from drive_il.envs import counted_imap, env_steps_taken


def _steps_in_worker(n: int) -> int:
    from drive_il.envs import make_env

    env = make_env("tiny")
    env.reset(seed=0)
    for _ in range(n):
        env.step(1)
    env.close()
    return n


def test_env_steps_are_counted_in_the_process_and_through_a_pool():
    before = env_steps_taken()
    _steps_in_worker(3)
    assert env_steps_taken() - before == 3
    before = env_steps_taken()
    with mp.get_context("fork").Pool(2) as pool:
        assert list(counted_imap(pool, _steps_in_worker, [2, 4, 1])) == [2, 4, 1]
    assert env_steps_taken() - before == 7


def test_rollouts_count_each_episode_step_whatever_the_worker_count():
    from drive_il.data.rollout import collect
    from drive_il.types import RandomPolicy

    counts = []
    for workers in (1, 2):
        before = env_steps_taken()
        eps = collect(RandomPolicy(), "tiny", [11, 12, 13], workers=workers)
        counts.append((env_steps_taken() - before, sum(len(e.trajectory) for e in eps)))
    assert counts[0] == counts[1] and counts[0][0] == counts[0][1] > 0


def test_sweep_totals_and_the_simulator_bound():
    rows = [
        {"env_steps_taken": 300, "peak_rss_mb": 400.0},
        {"env_steps_taken": 100, "peak_rss_mb": 650.0},
        {"status": "ok"},  # a row of a version that did not count: left out, and said so
    ]
    t = throughput(rows, wall=20.0, workers=2, plain_steps_per_s=40.0)
    assert t["env_steps"] == 400 and t["runs_counted"] == 2 and t["runs"] == 3
    assert t["steps_per_s"] == pytest.approx(20.0)
    assert t["simulator_bound_s"] == pytest.approx(400 / 40 / 2)
    assert t["wall_over_bound"] == pytest.approx(4.0)
    assert t["run_peak_rss_mb_max"] == 650.0
    lines = throughput_lines(t)
    assert "400 over 2 of 3 runs" in lines[0] and "4.00x the bound" in lines[1]


def test_no_bound_without_a_plain_rate_or_steps():
    t = throughput([{"env_steps_taken": 0}], wall=5.0, workers=1, plain_steps_per_s=None)
    assert "simulator_bound_s" not in t
    assert len(throughput_lines(t)) == 1
