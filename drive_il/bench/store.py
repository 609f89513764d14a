"""What a sweep is made of and where its results live: :class:`RunSpec` (one run, named by a
hash of everything it computes), :class:`RunContext` (what a run may touch) and :class:`RowStore`
(finished rows under ``OUT/runs/``, written atomically, reused on resume)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path
from typing import Any

from drive_il import __version__
from drive_il.errors import DriveILError

BENCH_FORMAT = 1

RUNNER_KEYS = (
    "run_id",
    "spec",
    "status",
    "error",
    "traceback",
    "wall_time_s",
    "env_steps_taken",
    "steps_per_s",
    "peak_rss_mb",
)
"""The keys the runner writes into every row (a run's own row must not use them)."""

MEASUREMENT_KEYS = ("wall_time_s", "steps_per_s", "peak_rss_mb")
"""Runner keys that measure the machine (time, memory), not the run: they differ between
two executions of the same spec, so a resumed sweep is compared without them."""


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run of a sweep."""

    algo: str
    """Registered algorithm name (see :data:`drive_il.bench.algos.ALGOS`)."""
    seed: int
    """Training seed; also selects the demonstration seeds."""
    budget: int
    """Expert demonstration episodes (0 where none are used)."""
    preset: str
    """Training preset."""
    eval_preset: str
    """Evaluation preset."""
    eval_episodes: int
    """Evaluation episodes (on seeds from EVAL_SEED_BASE)."""
    phase: int = 1
    """0: data and references, 1: learners, 2: evaluation of learned policies (OPE)."""
    options: tuple[tuple[str, Any], ...] = ()
    """Algorithm options as sorted (key, value) pairs (hashable)."""

    @property
    def opts(self) -> dict[str, Any]:
        return dict(self.options)

    @property
    def run_id(self) -> str:
        """Stable name of what the run computes (the phase is scheduling, not identity)."""
        ident = {k: v for k, v in dataclasses.asdict(self).items() if k != "phase"}
        payload = json.dumps(ident, sort_keys=True, default=str)
        digest = hashlib.sha1(payload.encode()).hexdigest()[:8]
        label = self.opts.get("label")
        name = f"{self.algo}-{label}" if label else self.algo
        return f"{name}-b{self.budget}-s{self.seed}-{digest}"


def make_spec(algo: str, *, phase: int = 1, **kw: Any) -> RunSpec:
    options = kw.pop("options", {})
    return RunSpec(algo=algo, phase=phase, options=tuple(sorted(options.items())), **kw)


@dataclasses.dataclass(frozen=True)
class RunContext:
    """What a run may touch: its output folder (for caches, models, artifacts)."""

    out: str
    workers: int = 1
    """Worker processes a run may use itself (the sweep's count for a run alone in its phase,
    else 1: the pool already runs several at once)."""

    @property
    def root(self) -> Path:
        return Path(self.out)

    def model_path(self, run_id: str) -> Path:
        """Where a run saves its model (the folder is created)."""
        folder = self.root / "models"
        folder.mkdir(parents=True, exist_ok=True)
        return folder / f"{run_id}.pt"


def atomic_write_json(path: Path, obj: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(obj, indent=1, default=_json_default))
    tmp.replace(path)


def _json_default(x: Any) -> Any:
    import numpy as np

    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


class RowStore:
    """Finished rows under ``OUT/runs/``; the folder's manifest pins the drive-il version."""

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.runs = self.out / "runs"

    def check_version(self) -> None:
        """Finished runs are reused only by the code that computed them: the same bench format,
        drive-il version and git commit (a run's id names its spec, not the code's defaults, so
        rows of another commit could silently be stale). Unknown commits are not compared."""
        from drive_il.data.io import git_commit

        stamp = self.out / "bench.json"
        commit = git_commit()
        if stamp.exists():
            try:
                info = json.loads(stamp.read_text())
            except (OSError, json.JSONDecodeError):
                raise DriveILError(f"{stamp} is corrupt; use a new --out folder") from None
            if info.get("format") != BENCH_FORMAT or info.get("drive_il") != __version__:
                raise DriveILError(
                    f"{self.out} holds results of drive-il {info.get('drive_il')} (bench format "
                    f"{info.get('format')}); this is {__version__} (format {BENCH_FORMAT}): "
                    "use a new --out folder"
                )
            theirs = info.get("git_commit", "unknown")
            if "unknown" not in (theirs, commit) and theirs != commit:
                raise DriveILError(
                    f"{self.out} holds results of commit {theirs}; this is {commit}: use a new "
                    "--out folder (finished runs are reused only by the code that computed them)"
                )
        else:
            atomic_write_json(
                stamp, {"format": BENCH_FORMAT, "drive_il": __version__, "git_commit": commit}
            )

    def done(self, spec: RunSpec) -> dict[str, Any] | None:
        p = self.runs / f"{spec.run_id}.json"
        if not p.exists():
            return None
        try:
            row = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError):
            return None
        return row if row.get("status") == "ok" else None

    def put(self, row: dict[str, Any]) -> None:
        atomic_write_json(self.runs / f"{row['run_id']}.json", row)

    def add_invocation(self, wall_time_s: float) -> float:
        """Record one invocation's wall time (a resumed sweep has several); return the total of
        all of them, which the report gives as the sweep's wall time."""
        log = self.out / "invocations.json"
        try:
            past = json.loads(log.read_text()) if log.exists() else []
        except (OSError, json.JSONDecodeError):
            past = []
        past = [float(x) for x in past if isinstance(x, (int, float))]
        past.append(float(wall_time_s))
        atomic_write_json(log, past)
        return float(sum(past))

    def all_rows(self) -> list[dict[str, Any]]:
        rows = []
        for p in sorted(self.runs.glob("*.json")):
            try:
                rows.append(json.loads(p.read_text()))
            except (OSError, json.JSONDecodeError):
                continue
        return rows
