"""Ladders of suboptimal demonstrators: one TOML file per ladder, ``experts/ladder-NAME.toml``.

A ladder lists *rungs*, each a noisy or weakened version of a declared expert (the planner with
some reward weights changed, a softmax temperature, an epsilon-greedy share), from the worst
intended to the best::

    name = "ladder-fast"
    description = "..."
    max_steps = 18                      # optional: demonstrations are each episode's first
                                        # max_steps decisions (partial demonstrations)
    [[rung]]
    name = "eps-0.9"                    # unique within the ladder
    expert = "fast"                     # an expert of experts/ (its planner and weights)
    epsilon = 0.9                       # in [0, 1]: (1 - eps) planner + eps uniform
    temperature = 0.0                   # >= 0: softmax(Q / T) instead of the greedy planner
    [rung.reward]                       # optional: weights replacing the expert's (by name)
    collision = 0.0
    [rung.planner_params]               # optional: the experts' planner parameters
    lookahead_steps = 0

With ``max_steps`` every demonstration is the first ``max_steps`` decisions of its episode
(partial demonstrations, as T-REX's Atari demonstrations are): the same cut for every rung.

Demonstration ``i`` of a budget of ``N`` comes from rung ``i mod K`` (``K`` rungs) on episode
seed ``seeds[i]``: a smaller budget is a prefix, and every rung appears in it as evenly as the
budget allows. The ranking learners (T-REX, MWAL, ...) rank the demonstrations by their true
return (the environment's reward), not by rung: the declared order is the intent, the returns
are the truth.

Every field is checked (:func:`load_ladder`): unknown keys, wrong types, values out of range,
unknown experts or features, duplicate rung names and fewer than two rungs are one-line errors
naming the file and the field. Ladder files sit beside the experts and are not experts
(:func:`drive_il.experts.available_experts` skips them).

Light: the planner is imported when a rung's policy is built.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from drive_il.errors import DriveILError

if TYPE_CHECKING:
    from drive_il.data.rollout import Episode
    from drive_il.types import Policy

PREFIX = "ladder-"
"""File names (stems) of ladders start with this."""
TOP_KEYS = ("name", "description", "max_steps", "rung")
RUNG_KEYS = ("name", "expert", "epsilon", "temperature", "reward", "planner_params")


@dataclasses.dataclass(frozen=True)
class Rung:
    """One suboptimal demonstrator: ``expert``'s planner with ``reward`` weights replaced,
    acting with softmax ``temperature`` mixed with a uniform share ``epsilon``."""

    name: str
    expert: str
    epsilon: float = 0.0
    temperature: float = 0.0
    reward: tuple[tuple[str, float], ...] = ()
    planner_params: tuple[tuple[str, Any], ...] = ()
    """Planner parameters replacing the expert's (the experts' ``[planner_params]`` keys)."""

    def policy(self, ladder: str = "ladder") -> Policy:
        """The rung as a policy (named ``LADDER/RUNG``)."""
        from drive_il.experts import load_spec
        from drive_il.planners.config import LinearReward
        from drive_il.planners.noisy import EpsilonGreedyPolicy
        from drive_il.planners.ttc_vi import TTCPlanner

        spec = load_spec(self.expert)
        weights = {**spec.weights(), **dict(self.reward)}
        cfg = dataclasses.replace(
            spec.planner_config, temperature=self.temperature, **dict(self.planner_params)
        )
        name = f"{ladder}/{self.name}"
        base = TTCPlanner(LinearReward.from_dict(weights), cfg, name=name)
        if self.epsilon <= 0:
            return base
        return EpsilonGreedyPolicy(base, self.epsilon, name=name, temperature=self.temperature)


@dataclasses.dataclass(frozen=True)
class LadderSpec:
    name: str
    description: str
    rungs: tuple[Rung, ...]
    source: str
    max_steps: int | None = None
    """Demonstrations stop after this many decisions (None: at the episode's end)."""

    def rung_of(self, i: int) -> int:
        """The rung of demonstration ``i``."""
        return i % len(self.rungs)


def is_ladder(name: str) -> bool:
    """Whether a demonstrator name names a ladder (``ladder-NAME`` or a ladder file's path)."""
    return isinstance(name, str) and Path(name).stem.startswith(PREFIX)


def available_ladders() -> list[str]:
    from drive_il.experts import experts_dir

    d = experts_dir()
    return sorted(p.stem for p in d.glob(f"{PREFIX}*.toml")) if d.is_dir() else []


def _resolve(name: str) -> Path:
    from drive_il.experts import find_toml

    return find_toml(name, "ladder", available_ladders())


def _number(v: Any, where: str, path: Path) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise DriveILError(f"{path}: {where} must be a finite number, got {v!r}")
    return float(v)


def _rung(raw: Any, i: int, path: Path) -> Rung:
    from drive_il.experts import _planner_params, load_spec
    from drive_il.planners.config import PlannerConfig
    from drive_il.spaces import FEATURE_INDEX

    where = f"rung {i + 1}"
    if not isinstance(raw, dict):
        raise DriveILError(f"{path}: {where} must be a table")
    unknown = sorted(set(raw) - set(RUNG_KEYS))
    if unknown:
        raise DriveILError(f"{path}: {where}: unknown key(s) {unknown}; known: {RUNG_KEYS}")
    for key in ("name", "expert"):
        if not isinstance(raw.get(key), str) or not raw[key].strip():
            raise DriveILError(f"{path}: {where}: {key} must be a non-empty string")
    try:
        load_spec(raw["expert"])
    except DriveILError as e:
        raise DriveILError(f"{path}: {where}: {e}") from None
    eps = _number(raw.get("epsilon", 0.0), f"{where}: epsilon", path)
    if not 0.0 <= eps <= 1.0:
        raise DriveILError(f"{path}: {where}: epsilon must lie in [0, 1], got {eps}")
    temp = _number(raw.get("temperature", 0.0), f"{where}: temperature", path)
    if temp < 0:
        raise DriveILError(f"{path}: {where}: temperature must be >= 0, got {temp}")
    reward = raw.get("reward", {})
    if not isinstance(reward, dict):
        raise DriveILError(f"{path}: {where}: reward must be a table of feature weights")
    bad = sorted(set(reward) - set(FEATURE_INDEX))
    if bad:
        raise DriveILError(f"{path}: {where}: unknown reward feature(s) {bad}")
    weights = tuple((k, _number(v, f"{where}: reward.{k}", path)) for k, v in reward.items())
    params = raw.get("planner_params", {})
    if not isinstance(params, dict):
        raise DriveILError(f"{path}: {where}: planner_params must be a table")
    try:
        checked = _planner_params(params, path)
        dataclasses.replace(PlannerConfig(), **checked).validate()
    except DriveILError as e:
        raise DriveILError(f"{where}: {e}") from None
    return Rung(raw["name"], raw["expert"], eps, temp, weights, tuple(checked.items()))


def load_ladder(name: str) -> LadderSpec:
    """Parse and validate a ladder file (see the module docstring for the schema)."""
    path = _resolve(name)
    try:
        data: dict[str, Any] = tomllib.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError:
        raise DriveILError(f"cannot read ladder file {path}: not UTF-8 text") from None
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise DriveILError(f"cannot read ladder file {path}: {e}") from None
    unknown = sorted(set(data) - set(TOP_KEYS))
    if unknown:
        raise DriveILError(f"{path}: unknown top-level key(s) {unknown}; known: {TOP_KEYS}")
    for key in ("name", "description"):
        if key in data and not isinstance(data[key], str):
            raise DriveILError(f"{path}: {key} must be a string, got {data[key]!r}")
    raw = data.get("rung", [])
    if not isinstance(raw, list) or len(raw) < 2:
        raise DriveILError(f"{path}: a ladder needs at least two [[rung]] tables")
    rungs = tuple(_rung(r, i, path) for i, r in enumerate(raw))
    names = [r.name for r in rungs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise DriveILError(f"{path}: duplicate rung name(s) {dup}")
    max_steps = data.get("max_steps")
    if max_steps is not None and (
        isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1
    ):
        raise DriveILError(f"{path}: max_steps must be an integer >= 1, got {max_steps!r}")
    return LadderSpec(
        str(data.get("name", path.stem)),
        str(data.get("description", "")),
        rungs,
        str(path),
        max_steps,
    )


@dataclasses.dataclass(frozen=True, eq=False)
class LadderEpisode:
    """A demonstration of the ladder and where it came from."""

    rung: int
    rung_name: str
    episode: Episode


def collect_ladder(
    ladder: str | LadderSpec,
    preset: str,
    seeds: Sequence[int],
    *,
    obs_type: str = "features",
    workers: int = 1,
    progress: bool = False,
) -> list[LadderEpisode]:
    """Demonstration ``i`` from rung ``i mod K`` on ``seeds[i]`` (see the module doc), in the
    order of ``seeds``."""
    from drive_il.data.rollout import collect

    spec = ladder if isinstance(ladder, LadderSpec) else load_ladder(ladder)
    seeds = [int(s) for s in seeds]
    out: dict[int, LadderEpisode] = {}
    for k, rung in enumerate(spec.rungs):
        idx = [i for i in range(len(seeds)) if spec.rung_of(i) == k]
        if not idx:
            continue
        eps = collect(
            rung.policy(spec.name),
            preset,
            [seeds[i] for i in idx],
            obs_type=obs_type,
            workers=workers,
            max_steps=spec.max_steps,
            progress=progress,
            desc=f"{spec.name}/{rung.name}",
        )
        for i, e in zip(idx, eps):
            out[i] = LadderEpisode(k, rung.name, e)
    return [out[i] for i in range(len(seeds))]


def ladder_rows(spec: LadderSpec, episodes: Sequence[LadderEpisode]) -> list[dict[str, Any]]:
    """One row per demonstration: index, rung, seed, true return, length, crashed."""
    return [
        {
            "demo": i,
            "rung": e.rung_name,
            "seed": int(e.episode.trajectory.seed),
            "return": float(e.episode.trajectory.ret),
            "length": len(e.episode.trajectory),
            "crashed": bool(e.episode.trajectory.crashed),
        }
        for i, e in enumerate(episodes)
    ]
