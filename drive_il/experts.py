"""Declarative experts: one TOML file per driving style under ``experts/``.

A file names the planner kind, its parameters (:class:`drive_il.planners.PlannerConfig` fields),
the reward weights over :data:`drive_il.features.REWARD_FEATURES`, and the softmax temperature
used when the expert logs noisy behavior data::

    name = "fast"
    planner = "ttc_vi_lookahead"
    [planner_params]
    gamma = 0.9
    lookahead_steps = 3
    [reward]
    collision = -5.0
    speed = 0.4
    [behavior]
    temperature = 0.05

Experts are looked up in ``$DRIVE_IL_EXPERTS`` if set, else in the repository's ``experts/``;
a path to a ``.toml`` file works too.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import tomllib

from drive_il.errors import DriveILError
from drive_il.planners.ttc_vi import LinearReward, PlannerConfig, TTCPlanner

DEFAULT_EXPERT = "fast"
PLANNER_KINDS = ("ttc_vi_lookahead", "ttc_vi")


def experts_dir() -> Path:
    env = os.environ.get("DRIVE_IL_EXPERTS")
    return Path(env) if env else Path(__file__).resolve().parent.parent / "experts"


def available_experts() -> list[str]:
    d = experts_dir()
    return sorted(p.stem for p in d.glob("*.toml")) if d.is_dir() else []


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


def _resolve(name: str) -> Path:
    p = Path(name)
    if p.suffix == ".toml":
        if not p.is_file():
            raise DriveILError(f"expert file not found: {p}")
        return p
    candidate = experts_dir() / f"{name}.toml"
    if not candidate.is_file():
        known = ", ".join(available_experts()) or "(none found)"
        raise DriveILError(f"unknown expert {name!r}; available: {known}")
    return candidate


def load_spec(name: str) -> ExpertSpec:
    """Parse and validate an expert definition."""
    path = _resolve(name)
    try:
        data: dict[str, Any] = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise DriveILError(f"cannot read expert file {path}: {e}") from None
    kind = data.get("planner", "ttc_vi_lookahead")
    if kind not in PLANNER_KINDS:
        raise DriveILError(f"{path}: unknown planner {kind!r}; choose from {PLANNER_KINDS}")
    params = dict(data.get("planner_params", {}))
    if kind == "ttc_vi":
        params["lookahead_steps"] = 0
    fields = {f.name for f in dataclasses.fields(PlannerConfig)}
    unknown = set(params) - fields
    if unknown:
        raise DriveILError(f"{path}: unknown planner_params {sorted(unknown)}")
    if "reward" not in data or not data["reward"]:
        raise DriveILError(f"{path}: missing [reward] weights")
    try:
        reward = LinearReward.from_dict({k: float(v) for k, v in data["reward"].items()})
    except DriveILError as e:
        raise DriveILError(f"{path}: {e}") from None
    temp = float(data.get("behavior", {}).get("temperature", 0.05))
    return ExpertSpec(
        name=str(data.get("name", path.stem)),
        description=str(data.get("description", "")),
        planner=kind,
        planner_config=PlannerConfig(**params),
        reward=reward,
        behavior_temperature=temp,
        source=str(path),
    )


def load_expert(name: str = DEFAULT_EXPERT, *, temperature: float = 0.0) -> TTCPlanner:
    """The expert as a policy: greedy (one-hot) at ``temperature=0``, softmax over Q otherwise."""
    spec = load_spec(name)
    cfg = dataclasses.replace(spec.planner_config, temperature=temperature)
    label = spec.name if temperature <= 0 else f"{spec.name}@T={temperature:g}"
    return TTCPlanner(spec.reward, cfg, name=f"expert:{label}")
