"""The one demonstrations source: a saved dataset (``--demos DIR``) or episodes collected from
an expert (``--expert NAME --episodes N``), as a :class:`~drive_il.algos.base.Demos`.

Every ``train`` command and the benchmark go through here, so the rules are the same
everywhere: ``--episodes N`` with a dataset takes its first ``N`` episodes (nested budgets) and
is an error if it holds fewer; collected demonstrations of training seed ``s`` use the episode
seeds :func:`drive_il.seeds.demo_seeds` ``(s, N)``, the same as the benchmark's.

Each source is checked in two steps: ``check_*`` reads only headers and names (cheap, before any
work starts), then ``load`` / ``collect`` does the work.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

from drive_il.algos.base import Demos
from drive_il.errors import DriveILError, one_of
from drive_il.seeds import check_count, demo_seeds

PROVENANCE_KEYS = ("expert", "policy", "preset", "obs_type", "temperature", "seeds")


@dataclasses.dataclass(frozen=True)
class DatasetSource:
    """Demonstrations read from a dataset folder written by ``drive-il collect`` or ``log``."""

    path: Path
    episodes: int | None = None
    """Use the first ``episodes`` (None: all)."""
    obs_type: str | None = None
    """Required observation type (None: the dataset's)."""
    expert: str | None = None
    """The expert a learner may query (None: the dataset's recording expert, if named)."""

    def check(self) -> dict[str, Any]:
        """The dataset's metadata, after checking format, size and observation type."""
        from drive_il.data.io import dataset_header

        meta, total = dataset_header(self.path)
        if self.episodes is not None:
            check_count(self.episodes)
            if self.episodes > total:
                raise DriveILError(
                    f"--episodes {self.episodes}: dataset {self.path} holds only {total} episodes"
                )
        kind = meta.get("obs_type")
        if self.obs_type is not None and kind is not None and kind != self.obs_type:
            raise DriveILError(
                f"dataset {self.path} holds {kind} observations, not {self.obs_type!r} (--obs-type)"
            )
        return meta

    def check_rewards(self, learner: str) -> None:
        """Refuse, from the header alone, a dataset whose episodes in use lack a finite reward
        at some step (the learner checks every step again once they are read; headers written
        before the key existed say nothing)."""
        meta = self.check()
        first = meta.get("first_unrewarded_episode")
        if isinstance(first, int) and (self.episodes is None or first < self.episodes):
            raise DriveILError(
                f"{learner} learns from logged rewards: episode {first} of {self.path} has no "
                "finite reward at some step; log with drive-il log"
            )

    def load(self) -> Demos:
        from drive_il.data.io import load_dataset

        meta = self.check()
        trajs, meta = load_dataset(self.path)
        if self.episodes is not None:
            trajs = trajs[: self.episodes]
        kinds = sorted({tr.obs_type for tr in trajs})
        if len(kinds) != 1:
            raise DriveILError(f"dataset {self.path} mixes observation types {kinds}")
        if self.obs_type is not None and kinds[0] != self.obs_type:
            raise DriveILError(
                f"dataset {self.path} holds {kinds[0]} observations, not {self.obs_type!r}"
            )
        source = {"demos": str(self.path), **{k: meta[k] for k in PROVENANCE_KEYS if k in meta}}
        return Demos(
            trajectories=tuple(trajs),
            expert=self.expert or meta.get("expert"),
            preset=str(meta.get("preset", "fast")),
            obs_type=kinds[0],
            source=source,
        )


@dataclasses.dataclass(frozen=True)
class ExpertSource:
    """Demonstrations collected now from an expert, on training seed ``seed``'s episode seeds."""

    expert: str
    episodes: int
    """Demonstrations to collect (0: none, for learners that start from scratch)."""
    seed: int
    preset: str = "fast"
    obs_type: str = "features"
    temperature: float = 0.0

    def check(self) -> None:
        from drive_il.envs import OBS_TYPES, get_preset
        from drive_il.experts import check_temperature, load_spec
        from drive_il.ladder import is_ladder, load_ladder

        get_preset(self.preset)
        one_of(self.obs_type, OBS_TYPES, "observation type")
        if is_ladder(self.expert):
            load_ladder(self.expert)
            if self.temperature:
                raise DriveILError(
                    "--temperature applies to an expert; a ladder's rungs carry their own"
                )
        else:
            load_spec(self.expert)
        check_temperature(self.temperature)
        if self.episodes:
            demo_seeds(self.seed, self.episodes)

    def collect(self, *, workers: int = 1, progress: bool = False) -> Demos:
        self.check()
        if not self.episodes:
            return Demos(
                expert=self.expert,
                preset=self.preset,
                obs_type=self.obs_type,
                source={"expert": self.expert, "preset": self.preset, "obs_type": self.obs_type},
            )
        from drive_il.data.rollout import collect
        from drive_il.experts import load_expert
        from drive_il.ladder import is_ladder

        if is_ladder(self.expert):
            return self._collect_ladder(workers=workers, progress=progress)
        policy = load_expert(self.expert, temperature=self.temperature)
        seeds = demo_seeds(self.seed, self.episodes)
        t0 = time.perf_counter()
        eps = collect(
            policy,
            self.preset,
            seeds,
            obs_type=self.obs_type,
            workers=workers,
            progress=progress,
            desc=f"collect {policy.name}",
        )
        source = {
            "expert": self.expert,
            "policy": policy.name,
            "temperature": self.temperature,
            "preset": self.preset,
            "obs_type": self.obs_type,
            "seeds": seeds,
            "collect_time_s": time.perf_counter() - t0,
        }
        return Demos(
            trajectories=tuple(e.trajectory for e in eps),
            expert=self.expert,
            preset=self.preset,
            obs_type=self.obs_type,
            source=source,
        )

    def _collect_ladder(self, *, workers: int, progress: bool) -> Demos:
        """A ladder's demonstrations (:func:`drive_il.ladder.collect_ladder`); the source
        records each one's rung."""
        from drive_il.ladder import collect_ladder

        seeds = demo_seeds(self.seed, self.episodes)
        t0 = time.perf_counter()
        eps = collect_ladder(
            self.expert,
            self.preset,
            seeds,
            obs_type=self.obs_type,
            workers=workers,
            progress=progress,
        )
        source = {
            "expert": self.expert,
            "policy": f"ladder:{self.expert}",
            "preset": self.preset,
            "obs_type": self.obs_type,
            "seeds": seeds,
            "rungs": [e.rung_name for e in eps],
            "collect_time_s": time.perf_counter() - t0,
        }
        return Demos(
            trajectories=tuple(e.episode.trajectory for e in eps),
            expert=self.expert,
            preset=self.preset,
            obs_type=self.obs_type,
            source=source,
        )


Source = DatasetSource | ExpertSource


def load_demos(source: Source, *, workers: int = 1, progress: bool = False) -> Demos:
    """The demonstrations of a checked source."""
    if isinstance(source, DatasetSource):
        return source.load()
    return source.collect(workers=workers, progress=progress)
