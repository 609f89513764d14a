"""Property-based checks of the input schemas: whatever values an expert file or a learner config
holds, validation either accepts them (and then they are usable: finite, in range) or refuses
them with one DriveILError line - never another exception, never a silently wrong value."""

from __future__ import annotations

import dataclasses
import math
import typing

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drive_il.errors import DriveILError

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

_scalar = st.one_of(
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.text(max_size=5),
    st.booleans(),
)
_value = st.one_of(_scalar, st.lists(_scalar, max_size=3))


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return (
            "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        )
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    assert isinstance(v, list)
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


_keys = {
    "planner_params": ("gamma", "lookahead_steps", "lookahead_radius", "soft_vi", "temperature"),
    "reward": ("collision", "speed", "right_lane", "ttc_risk", "lane_change", "nope"),
    "behavior": ("temperature", "epsilon"),
}


@st.composite
def expert_files(draw) -> str:
    lines = []
    if draw(st.booleans()):
        lines.append(
            f"planner = {_toml_value(draw(st.sampled_from(['ttc_vi', 'ttc_vi_lookahead', 'x'])))}"
        )
    for table, keys in _keys.items():
        chosen = draw(st.lists(st.sampled_from(keys), unique=True, max_size=len(keys)))
        if table == "reward" and not chosen and draw(st.booleans()):
            continue
        lines.append(f"[{table}]")
        lines += [f"{k} = {_toml_value(draw(_value))}" for k in chosen]
    return "\n".join(lines) + "\n"


@SETTINGS
@given(text=expert_files())
def test_expert_schema_accepts_only_usable_files(text, tmp_path_factory):
    from drive_il.experts import load_spec

    path = tmp_path_factory.mktemp("experts") / "probe.toml"
    path.write_text(text)
    try:
        spec = load_spec(str(path))
    except DriveILError as e:
        assert "\n" not in str(e)
        return
    cfg = spec.planner_config
    assert 0 < cfg.gamma < 1 and cfg.lookahead_radius > 0
    assert isinstance(cfg.lookahead_steps, int) and cfg.lookahead_steps >= 0
    assert all(math.isfinite(w) for w in spec.reward.weights)
    assert math.isfinite(spec.behavior_temperature) and spec.behavior_temperature >= 0


def _strategy(hint: object) -> st.SearchStrategy:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, __import__("types").UnionType):
        return st.one_of(*(_strategy(a) for a in args))
    if hint is type(None):
        return st.none()
    if hint is bool:
        return st.booleans()
    if hint is int:
        return st.integers(-5, 10**6)
    if hint is float:
        return st.floats(allow_nan=True, allow_infinity=True, width=64)
    if hint is str:
        return st.text(max_size=8)
    if origin is typing.Literal:
        return st.one_of(st.sampled_from(args), st.text(max_size=4))
    if origin is tuple:
        inner = args[0] if args[-1:] == (Ellipsis,) else args[0]
        return st.lists(_strategy(inner), max_size=3).map(tuple)
    if dataclasses.is_dataclass(hint):
        return st.just(hint())  # nested configs: their own defaults (checked on their own)
    return st.nothing()


def _config_classes() -> list[type]:
    from drive_il.algos.registry import LEARNERS
    from drive_il.planners.config import PlannerConfig

    classes = {e.config_class() for e in LEARNERS.values()} | {PlannerConfig}
    return sorted(classes, key=lambda c: c.__name__)


@pytest.mark.parametrize("cls", _config_classes(), ids=lambda c: c.__name__)
def test_config_validation_refuses_in_one_line_or_accepts_finite(cls):
    hints = typing.get_type_hints(cls)
    fields = [f for f in dataclasses.fields(cls) if f.init]
    strategy = st.fixed_dictionaries({f.name: _strategy(hints[f.name]) for f in fields})

    @SETTINGS
    @given(values=strategy)
    def check(values):
        try:
            cfg = cls(**values)
            cfg.validate()
        except DriveILError as e:
            assert "\n" not in str(e)
            return
        from drive_il.algos.base import check_finite_fields

        check_finite_fields(cfg)

    check()
