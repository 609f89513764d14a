"""Declarative experts: one TOML file per driving style under ``experts/``.

A file names the planner kind, its parameters (:class:`drive_il.planners.PlannerConfig` fields),
the reward weights over :data:`drive_il.spaces.REWARD_FEATURES`, and the softmax temperature
used when the expert logs noisy behavior data::

    name = "fast"
    description = "Fast and safe: ..."
    planner = "ttc_vi_lookahead"        # or "ttc_vi" (value iteration alone)
    [planner_params]
    gamma = 0.9                         # in (0, 1)
    lookahead_steps = 3                 # integer >= 0
    lookahead_radius = 50.0             # metres, > 0
    [reward]
    collision = -5.0                    # finite numbers, known feature names
    speed = 0.4
    [behavior]
    temperature = 0.05                  # >= 0

Every field is checked (:func:`load_spec`): unknown keys, wrong types, values out of range and
files that are not UTF-8 TOML are one-line errors naming the file and the field.

Experts are looked up in ``$DRIVE_IL_EXPERTS`` if set, else in the repository's ``experts/``
(the source of truth) when drive-il runs from a checkout, else in the copy the package ships
(``drive_il/_experts``, the same files); a path to a ``.toml`` file works too.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING, Any

from drive_il.errors import DriveILError
from drive_il.planners.config import LinearReward, PlannerConfig

if TYPE_CHECKING:
    from drive_il.planners.ttc_vi import TTCPlanner

DEFAULT_EXPERT = "fast"
PLANNER_KINDS = ("ttc_vi_lookahead", "ttc_vi")
TOP_KEYS = ("name", "description", "planner", "planner_params", "reward", "behavior")
BEHAVIOR_KEYS = ("temperature",)
PLANNER_PARAM_TYPES: dict[str, type] = {
    "gamma": float,
    "lookahead_steps": int,
    "lookahead_radius": float,
    "soft_vi": float,
}
"""The planner parameters a file may set, with their types (the logging temperature lives under
``[behavior]``; the acting temperature is chosen per use, e.g. ``expert:NAME@T``)."""


def experts_dir() -> Path:
    """Where expert files are looked up (see the module docstring)."""
    env = os.environ.get("DRIVE_IL_EXPERTS")
    if env:
        return Path(env)
    checkout = Path(__file__).resolve().parent.parent
    if (checkout / "experts").is_dir() and (checkout / "pyproject.toml").is_file():
        return checkout / "experts"
    return Path(__file__).resolve().parent / "_experts"


def available_experts() -> list[str]:
    """Expert names (ladders of suboptimal demonstrators, ``ladder-*.toml``, are not experts:
    :mod:`drive_il.ladder`)."""
    d = experts_dir()
    if not d.is_dir():
        return []
    return sorted(p.stem for p in d.glob("*.toml") if not p.stem.startswith("ladder-"))


@dataclasses.dataclass(frozen=True)
class ExpertSpec:
    name: str
    description: str
    planner: str
    planner_config: PlannerConfig
    reward: LinearReward
    behavior_temperature: float
    source: str

    def weights(self) -> dict[str, float]:
        from drive_il.spaces import REWARD_FEATURES

        return dict(zip(REWARD_FEATURES, self.reward.weights))


def find_toml(name: str, what: str, available: list[str]) -> Path:
    """``name`` as a path to a ``.toml`` file, or ``experts_dir()/NAME.toml`` when ``name`` is
    one of ``available`` (the experts, or the ladders of :mod:`drive_il.ladder`); a one-line
    error naming ``what`` otherwise."""
    if not isinstance(name, str) or not name.strip():
        raise DriveILError(f"{what} name is empty")
    p = Path(name)
    if p.suffix == ".toml":
        if not p.is_file():
            raise DriveILError(f"{what} file not found: {p}")
        return p
    if name not in available:
        known = ", ".join(available) or "(none found)"
        raise DriveILError(f"unknown {what} {name!r}; available: {known}")
    return experts_dir() / f"{name}.toml"


def _resolve(name: str) -> Path:
    if isinstance(name, str) and name.startswith("ladder-"):
        raise DriveILError(f"{name!r} is a ladder of demonstrators, not an expert")
    return find_toml(name, "expert", available_experts())


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _table(data: dict[str, Any], key: str, path: Path, *, required: bool = False) -> dict:
    v = data.get(key, {})
    if not isinstance(v, dict):
        raise DriveILError(f"{path}: [{key}] must be a table, got {type(v).__name__}")
    if required and not v:
        raise DriveILError(f"{path}: missing [{key}] weights")
    return v


def _check_keys(table: dict[str, Any], allowed: tuple[str, ...], where: str, path: Path) -> None:
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise DriveILError(f"{path}: unknown {where} key(s) {unknown}; known: {', '.join(allowed)}")


def _planner_params(raw: dict[str, Any], path: Path) -> dict[str, Any]:
    _check_keys(raw, tuple(PLANNER_PARAM_TYPES), "planner_params", path)
    out: dict[str, Any] = {}
    for k, v in raw.items():
        want = PLANNER_PARAM_TYPES[k]
        ok = isinstance(v, int) and not isinstance(v, bool) if want is int else _is_number(v)
        if not ok:
            kind = "an integer" if want is int else "a number"
            raise DriveILError(f"{path}: planner_params.{k} must be {kind}, got {v!r}")
        out[k] = want(v)
    return out


def load_spec(name: str) -> ExpertSpec:
    """Parse and validate an expert definition (see the module docstring for the schema)."""
    path = _resolve(name)
    try:
        text = path.read_bytes().decode("utf-8")
        data: dict[str, Any] = tomllib.loads(text)
    except UnicodeDecodeError:
        raise DriveILError(f"cannot read expert file {path}: not UTF-8 text") from None
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise DriveILError(f"cannot read expert file {path}: {e}") from None
    _check_keys(data, TOP_KEYS, "top-level", path)
    for key in ("name", "description", "planner"):
        if key in data and not isinstance(data[key], str):
            raise DriveILError(f"{path}: {key} must be a string, got {data[key]!r}")
    kind = data.get("planner", "ttc_vi_lookahead")
    if kind not in PLANNER_KINDS:
        raise DriveILError(f"{path}: unknown planner {kind!r}; choose from {PLANNER_KINDS}")
    params = _planner_params(_table(data, "planner_params", path), path)
    if kind == "ttc_vi":
        params["lookahead_steps"] = 0
    cfg = PlannerConfig(**params)
    try:
        cfg.validate()
    except DriveILError as e:
        raise DriveILError(f"{path}: planner_params: {e}") from None
    weights = _table(data, "reward", path, required=True)
    for k, v in weights.items():
        if not _is_number(v) or not math.isfinite(float(v)):
            raise DriveILError(f"{path}: reward.{k} must be a finite number, got {v!r}")
    try:
        reward = LinearReward.from_dict({k: float(v) for k, v in weights.items()})
    except DriveILError as e:
        raise DriveILError(f"{path}: {e}") from None
    behavior = _table(data, "behavior", path)
    _check_keys(behavior, BEHAVIOR_KEYS, "behavior", path)
    temp = behavior.get("temperature", 0.05)
    if not _is_number(temp):
        raise DriveILError(f"{path}: behavior.temperature must be a number, got {temp!r}")
    try:
        check_temperature(float(temp))
    except DriveILError as e:
        raise DriveILError(f"{path}: behavior.{e}") from None
    return ExpertSpec(
        name=str(data.get("name", path.stem)),
        description=str(data.get("description", "")),
        planner=kind,
        planner_config=cfg,
        reward=reward,
        behavior_temperature=float(temp),
        source=str(path),
    )


def check_temperature(temperature: float) -> float:
    """A softmax temperature: finite and >= 0 (0 is the greedy expert)."""
    if isinstance(temperature, bool) or not _is_number(temperature):
        raise DriveILError(f"temperature must be a number, got {temperature!r}")
    if not (math.isfinite(temperature) and temperature >= 0):
        raise DriveILError(f"temperature must be finite and >= 0, got {temperature}")
    return float(temperature)


def load_expert(name: str = DEFAULT_EXPERT, *, temperature: float = 0.0) -> TTCPlanner:
    """The expert as a policy: greedy (one-hot) at ``temperature=0``, softmax over Q otherwise."""
    from drive_il.planners.ttc_vi import TTCPlanner

    spec = load_spec(name)
    cfg = dataclasses.replace(spec.planner_config, temperature=check_temperature(temperature))
    label = spec.name if temperature <= 0 else f"{spec.name}@T={temperature:g}"
    return TTCPlanner(spec.reward, cfg, name=f"expert:{label}")
