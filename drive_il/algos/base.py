"""The learner contract: what every learner is, takes and returns.

A learner is a module with

* a frozen config dataclass (its fields' docstrings become ``drive-il train NAME --help``) with
  ``validate()`` (one-line :class:`~drive_il.errors.DriveILError` on a bad value) and a
  ``fast()`` classmethod (a tiny setting for tests);
* ``train(cfg, demos, *, seed, progress=False, workers=1) -> Result``: pure (no file I/O, no
  global seeding), deterministic given ``seed`` (a training seed, :mod:`drive_il.seeds`);
* ``load_policy(model, name) -> Policy``: rebuilds the policy from ``Result.model``.

and one line in :data:`drive_il.algos.registry.LEARNERS`. Optional hooks: ``check_demos(cfg,
demos)`` (the checks that need the demonstrations, run by the command line before training),
``for_budget(cfg, budget)`` and ``bench_curves(res)`` (how the bench sizes and plots it).
Importing a learner module must stay
cheap (stdlib, numpy and the light drive-il modules only; torch, gymnasium, highway-env, pandas
and imitation are imported inside functions), so that the command line checks every input
before anything heavy loads. A test enforces it.

:class:`Demos` is the one demonstrations source: trajectories from a dataset or collected from
an expert, plus the expert's name for learners that query it (DAgger) and the preset and
observation type they were recorded on. :class:`Result` is the one result type: the policy, a
summary with shared keys (:data:`SUMMARY_KEYS`), per-iteration records, and ``save``;
:func:`drive_il.algos.registry.load_model` loads any saved kind.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol

from drive_il.errors import DriveILError
from drive_il.types import Policy, Trajectory

SUMMARY_KEYS = ("algo", "train_time_s", "expert_labels", "env_steps", "demos", "demo_steps")
"""Keys every :meth:`Result.summary` has, in this order, before the learner's own."""


@dataclasses.dataclass(frozen=True, eq=False)
class Demos:
    """What a learner learns from.

    ``trajectories`` are demonstrations (possibly none: DAgger may start from scratch);
    ``expert`` names the expert (``experts/NAME.toml``) that recorded them or that a learner may
    query; ``preset`` and ``obs_type`` say where they were recorded, and where a learner that
    rolls out does so. ``source`` is provenance, saved with the model.
    """

    trajectories: tuple[Trajectory, ...] = ()
    expert: str | None = None
    preset: str = "fast"
    obs_type: str = "features"
    source: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "trajectories", tuple(self.trajectories))
        kinds = sorted({tr.obs_type for tr in self.trajectories})
        if len(kinds) > 1:
            raise DriveILError(f"demonstrations mix observation types {kinds}")
        if kinds and kinds[0] != self.obs_type:
            raise DriveILError(
                f"demonstrations carry {kinds[0]!r} observations, not {self.obs_type!r}"
            )

    def __len__(self) -> int:
        return len(self.trajectories)

    @property
    def steps(self) -> int:
        """Demonstrated (state, action) pairs."""
        return sum(len(tr) for tr in self.trajectories)

    def first(self, n: int) -> Demos:
        """The first ``n`` trajectories (nested budgets); an error if there are fewer."""
        if n > len(self):
            raise DriveILError(f"asked for {n} demonstrations, the source holds {len(self)}")
        return dataclasses.replace(self, trajectories=self.trajectories[:n])

    def heads(self, steps: int) -> Demos:
        """Every demonstration cut to its first ``steps`` steps (:meth:`Trajectory.head`)."""
        return dataclasses.replace(
            self, trajectories=tuple(tr.head(steps) for tr in self.trajectories)
        )

    def require(self, n: int, learner: str) -> None:
        """An error unless there are at least ``n`` demonstrations with a step each."""
        have = sum(1 for tr in self.trajectories if len(tr))
        if have < n:
            raise DriveILError(
                f"{learner} needs at least {n} non-empty demonstration(s), got {have}"
            )

    def require_expert(self, learner: str) -> str:
        """The expert's name; an error if there is none (learners that query it)."""
        if not self.expert:
            raise DriveILError(f"{learner} queries an expert: give --expert NAME")
        return self.expert


@dataclasses.dataclass
class Result:
    """A trained learner.

    ``model`` holds what ``load_policy`` rebuilds the policy from (tensors, numbers, strings,
    lists and dicts only, so the file loads with ``torch.load(weights_only=True)``).
    ``expert_labels`` counts the expert (state, action) pairs the learner saw: demonstration
    steps plus expert queries; ``env_steps`` the environment steps it simulated while training
    (its own rollouts; 0 for learners that only read data).
    """

    algo: str
    policy: Policy
    config: Any
    model: dict[str, Any]
    train_time_s: float
    demos: int = 0
    demo_steps: int = 0
    expert_labels: int = 0
    env_steps: int = 0
    stats: dict[str, Any] = dataclasses.field(default_factory=dict)
    """The learner's own summary figures (accuracies, iterations, stop reason, ...)."""
    records: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    """One plain dict per round or iteration (DAgger rounds, apprenticeship iterations, ...)."""

    def summary(self) -> dict[str, Any]:
        """:data:`SUMMARY_KEYS` first, then the learner's own ``stats``."""
        shared = {
            "algo": self.algo,
            "train_time_s": float(self.train_time_s),
            "expert_labels": int(self.expert_labels),
            "env_steps": int(self.env_steps),
            "demos": int(self.demos),
            "demo_steps": int(self.demo_steps),
        }
        clash = sorted(set(shared) & set(self.stats))
        if clash:  # a learner bug, not bad input
            raise AssertionError(f"{self.algo} stats shadow shared summary keys {clash}")
        return {**shared, **self.stats}

    def save(self, path: str | Path, *, extra: Mapping[str, Any] | None = None) -> Path:
        """Write the model atomically (a temporary file renamed into place). Non-finite
        weights or figures in ``model`` are refused: such a model could not act."""
        from drive_il.checkpoints import plain, save_checkpoint

        where = first_non_finite(self.model)
        if where is not None:
            raise DriveILError(f"{self.algo} model is not finite at {where}; nothing was saved")
        payload = {
            "config": config_dict(self.config),
            "summary": plain(self.summary()),
            "records": plain(self.records),
            "model": self.model,
            "extra": plain(dict(extra or {})),
        }
        return save_checkpoint(path, self.algo, payload)


class LearnerModule(Protocol):
    """What :mod:`drive_il.algos.registry` expects of a learner module."""

    def train(
        self, cfg: Any, demos: Demos, *, seed: int, progress: bool = False, workers: int = 1
    ) -> Result: ...

    def load_policy(self, model: dict[str, Any], name: str) -> Policy: ...


def records_curve(
    res: Result, plot: str, x: str, y: str, *, xlabel: str, ylabel: str, label: str = ""
) -> list[dict[str, Any]]:
    """A learner's ``bench_curves``: one curve of ``res.records``' field ``y`` against ``x``."""
    return [
        {
            "plot": plot,
            "label": label,
            "x": [r[x] for r in res.records],
            "y": [r[y] for r in res.records],
            "xlabel": xlabel,
            "ylabel": ylabel,
        }
    ]


def config_dict(cfg: Any) -> dict[str, Any]:
    """A config dataclass as plain data (tuples as lists; nested configs as dicts)."""
    from drive_il.checkpoints import plain

    return plain(dataclasses.asdict(cfg))


def config_from_dict(cls: type, d: Mapping[str, Any]) -> Any:
    """Rebuild a config from :func:`config_dict` output: lists become tuples again, nested
    configs their classes; unknown keys are an error (a model from another version)."""
    import typing

    if not isinstance(d, Mapping):
        raise DriveILError(f"{cls.__name__}: expected a mapping of fields, got {type(d).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise DriveILError(f"{cls.__name__}: unknown field(s) {unknown}")
    kw: dict[str, Any] = {}
    for k, v in d.items():
        hint = hints.get(k)
        if dataclasses.is_dataclass(hint) and isinstance(hint, type):
            kw[k] = config_from_dict(hint, v)
        elif isinstance(v, list):
            kw[k] = tuple(tuple(x) if isinstance(x, list) else x for x in v)
        else:
            kw[k] = v
    try:
        return cls(**kw)
    except TypeError as e:
        raise DriveILError(f"{cls.__name__}: {e}") from None


def first_non_finite(x: Any, where: str = "model") -> str | None:
    """The path of the first NaN or infinite number (or tensor entry) in ``x``, else None."""
    if isinstance(x, Mapping):
        for k, v in x.items():
            found = first_non_finite(v, f"{where}.{k}")
            if found:
                return found
        return None
    if isinstance(x, (list, tuple)):
        for i, v in enumerate(x):
            found = first_non_finite(v, f"{where}[{i}]")
            if found:
                return found
        return None
    if isinstance(x, bool) or x is None or isinstance(x, str):
        return None
    if isinstance(x, (int, float)):
        return None if math.isfinite(x) else where
    if hasattr(x, "is_floating_point"):  # a torch tensor
        import torch

        if x.is_floating_point() and not bool(torch.isfinite(x).all()):
            return where
        return None
    if hasattr(x, "dtype"):  # a numpy array or scalar
        import numpy as np

        arr = np.asarray(x)
        if np.issubdtype(arr.dtype, np.floating) and not np.isfinite(arr).all():
            return where
    return None


def check_finite_fields(cfg: Any) -> None:
    """Every float in a config (nested configs and tuples included) is finite."""
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v):
            check_finite_fields(v)
        elif first_non_finite(v) is not None:
            raise DriveILError(f"{f.name} must be finite, got {v}")


def require(ok: bool, message: str) -> None:
    """Raise a one-line :class:`DriveILError` unless ``ok`` (configs' ``validate`` use it)."""
    if not ok:
        raise DriveILError(message)


def at_least(cfg: Any, lo: int, *names: str) -> None:
    """Each field ``names`` of ``cfg`` is at least ``lo`` (NaN never is): the one-line error
    ``NAME must be >= LO, got VALUE`` for the first that is not."""
    for name in names:
        v = getattr(cfg, name)
        require(v >= lo, f"{name} must be >= {lo}, got {v}")


def in_range(
    name: str, value: float, lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False
) -> None:
    """``value`` lies between ``lo`` and ``hi`` (ends open as flagged); NaN never does."""
    ok_lo = value > lo if lo_open else value >= lo
    ok_hi = value < hi if hi_open else value <= hi
    if not (ok_lo and ok_hi):
        left, right = "(" if lo_open else "[", ")" if hi_open else "]"
        raise DriveILError(f"{name} must lie in {left}{lo:g}, {hi:g}{right}, got {value}")
