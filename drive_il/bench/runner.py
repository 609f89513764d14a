"""Sweep runner: a sweep is a list of independent runs, each a pure function returning a row.

* A :class:`RunSpec` names the algorithm, its options, the seed and the demonstration budget.
  Its ``run_id`` is derived from all of that, so the same spec always maps to the same file.
* Runs execute on a local process pool (default) or as Ray tasks (``backend="ray"``; local
  ``ray.init()`` unless ``RAY_ADDRESS`` is set). Runs come in phases (demonstrations and references
  first, learners next, off-policy evaluation of the learned policies last); a phase starts when the
  previous one is done.
* Each finished run's row is written atomically to ``OUT/runs/<run_id>.json``. Rerunning the same
  command skips finished runs, so a killed sweep resumes and loses nothing. A failed run is recorded
  with its error (and retried on the next invocation); it does not stop the sweep.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import multiprocessing as mp
import os
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from drive_il.bench.store import RUNNER_KEYS, RowStore, RunContext, RunSpec
from drive_il.errors import DriveILError, one_of

BACKENDS = ("local", "ray")
COST_HINT = {
    "imitation-gail": 10,
    "ope": 9,
    "apprenticeship": 8,
    "imitation-dagger": 7,
    "dagger": 7,
    "maxent": 6,
    "maxent-linear": 6,
    "expert": 5,
    "demos": 5,
}
"""Relative run cost for ordering within a phase (unlisted algorithms: 1)."""


def execute(spec: RunSpec, ctx: RunContext) -> dict[str, Any]:
    """Run one spec: ``{"run_id", "spec", "status", "wall_time_s", "env_steps_taken",
    "steps_per_s", "peak_rss_mb", ...algorithm row}`` (the env steps the run took, the peak
    memory of the process that ran it)."""
    from drive_il.bench.runs import algorithms

    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass
    from drive_il.bench.throughput import peak_rss_mb
    from drive_il.envs import env_steps_taken

    steps0 = env_steps_taken()
    t0 = time.perf_counter()
    row: dict[str, Any] = {"run_id": spec.run_id, "spec": dataclasses.asdict(spec)}
    try:
        fn = algorithms()[spec.algo]
        result = fn(spec, ctx)
        clash = sorted(set(result) & set(RUNNER_KEYS))
        if clash:
            raise AssertionError(f"run {spec.algo} returned the runner's own keys {clash}")
        row.update(result)
        row["status"] = "ok"
    except Exception as e:  # a failed run is recorded, never fatal to the sweep
        row["status"] = "failed"
        row["error"] = f"{type(e).__name__}: {e}"
        row["traceback"] = traceback.format_exc(limit=8)
    row["wall_time_s"] = time.perf_counter() - t0
    row["env_steps_taken"] = env_steps_taken() - steps0
    row["steps_per_s"] = row["env_steps_taken"] / max(row["wall_time_s"], 1e-9)
    row["peak_rss_mb"] = peak_rss_mb()
    return row


def _local_map(specs: Sequence[RunSpec], ctx: RunContext, workers: int) -> Iterable[dict[str, Any]]:
    if workers <= 1 or len(specs) <= 1:
        for s in specs:
            yield execute(s, dataclasses.replace(ctx, workers=workers))
        return
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork")) as pool:
        futures = [pool.submit(execute, s, ctx) for s in specs]
        for f in cf.as_completed(futures):
            yield f.result()


def check_ray_address(address: str | None, timeout: float = 5.0) -> None:
    """Fail fast on an unreachable ``RAY_ADDRESS`` (``ray.init`` otherwise retries for minutes).

    ``None``, ``auto`` and ``local`` are left to Ray; ``[ray://]host:port`` must accept a TCP
    connection within ``timeout`` seconds."""
    import socket

    if not address or address in ("auto", "local"):
        return
    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    try:
        with socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout):
            return
    except (OSError, ValueError) as e:
        raise DriveILError(f"RAY_ADDRESS={address} is not reachable: {e}") from None


def _ray_map(specs: Sequence[RunSpec], ctx: RunContext, workers: int) -> Iterable[dict[str, Any]]:
    try:
        import ray
    except ImportError:
        raise DriveILError("--backend ray needs Ray: pip install 'drive-il[ray]'") from None
    if not ray.is_initialized():
        check_ray_address(os.environ.get("RAY_ADDRESS"))
        try:
            ray.init(address=os.environ.get("RAY_ADDRESS"), log_to_driver=False)
        except Exception as e:  # unreachable cluster, bad address, ...
            addr = os.environ.get("RAY_ADDRESS", "local")
            raise DriveILError(f"cannot start or reach Ray at {addr}: {e}") from None
    # A run whose worker process dies (killed, out of memory, node lost) is run again; a run
    # that raises is a failed row, not a retry. Runs are deterministic, so a retry gives the
    # same row.
    remote = ray.remote(num_cpus=1, max_retries=3, retry_exceptions=False)(execute)
    pending = [remote.remote(s, ctx) for s in specs]
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        yield ray.get(ready[0])


def run_sweep(
    specs: Sequence[RunSpec],
    out: str | Path,
    *,
    backend: str = "local",
    workers: int = 1,
    quiet: bool = False,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Execute the unfinished specs, phase by phase; return the rows of every spec."""
    one_of(backend, BACKENDS, "backend")
    store = RowStore(Path(out))
    store.check_version()
    ctx = RunContext(str(out))
    mapper = _local_map if backend == "local" else _ray_map
    todo = [s for s in specs if store.done(s) is None]
    bar = None
    if not quiet:
        from tqdm import tqdm

        bar = tqdm(total=len(specs), initial=len(specs) - len(todo), desc="sweep", unit="run")
    for phase in sorted({s.phase for s in todo}):
        # Longest runs first (a cost hint per algorithm), so the pool does not end on a straggler.
        batch = sorted(
            (s for s in todo if s.phase == phase), key=lambda s: -COST_HINT.get(s.algo, 1)
        )
        if bar is not None:
            bar.set_postfix_str(f"phase {phase}: {batch[0].run_id} ...")
        for row in mapper(batch, ctx, workers):
            store.put(row)
            if on_row is not None:
                on_row(row)
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"{row['run_id']} {row['status']}")
    if bar is not None:
        bar.close()
    rows = {r["run_id"]: r for r in store.all_rows()}
    return [rows[s.run_id] for s in specs if s.run_id in rows]
