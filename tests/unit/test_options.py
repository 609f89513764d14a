"""drive_il.cli.options: a config dataclass as command-line options (flags named in a field's
metadata, prefixed nested configs, the train command's own flags refused)."""

from __future__ import annotations

import argparse
import dataclasses

import pytest

from drive_il.cli.common import Parser
from drive_il.cli.options import add_config_options, config_from_args, field_flags, pairs
from drive_il.errors import DriveILError


@dataclasses.dataclass(frozen=True)
class Inner:
    gamma: float = 0.9
    """Inner discount."""
    steps: int = 3
    """Inner steps."""


@dataclasses.dataclass(frozen=True)
class Outer:
    gamma: float = 0.99
    """Outer discount."""
    episodes: int = dataclasses.field(default=12, metadata={"flags": ("--mu-episodes",)})
    """Rollouts per estimate."""
    scales: tuple[tuple[str, float], ...] = (("collision", 26.0),)
    """NAME=VALUE pairs."""
    inner: Inner = dataclasses.field(default=Inner(), metadata={"flag_prefix": "inner-"})
    """The nested config."""


def _parser() -> Parser:
    p = Parser(prog="drive-il test")
    p.add_argument("--episodes", type=int)  # the command's own flag, as train's --episodes
    add_config_options(p, Outer())
    return p


def test_metadata_names_flags_and_prefixes_nested_ones():
    fields = {f.name: f for f in dataclasses.fields(Outer)}
    assert field_flags(fields["episodes"]) == ["--mu-episodes"]
    assert field_flags(fields["gamma"]) == ["--gamma"]
    assert field_flags(dataclasses.fields(Inner)[0], "inner-") == ["--inner-gamma"]
    args = _parser().parse_args(
        ["--episodes", "4", "--mu-episodes", "7", "--gamma", "0.5", "--inner-gamma", "0.8",
         "--inner-steps", "2", "--scales", "collision=8,speed=2"]
    )  # fmt: skip
    cfg = config_from_args(Outer(), args)
    assert args.episodes == 4  # the command's option, untouched by the config's
    assert cfg == Outer(
        gamma=0.5, episodes=7, scales=(("collision", 8.0), ("speed", 2.0)), inner=Inner(0.8, 2)
    )
    assert config_from_args(Outer(), _parser().parse_args([])) == Outer()
    help_ = _parser().format_help()
    assert "--mu-episodes N" in help_ and "(default: collision=26)" in help_


def test_a_field_may_not_take_a_flag_of_the_train_command():
    @dataclasses.dataclass(frozen=True)
    class Clash:
        temperature: float = 1.0
        """Would shadow the expert's --temperature."""

    with pytest.raises(TypeError, match="collides with a train option"):
        add_config_options(argparse.ArgumentParser(), Clash())


@pytest.mark.parametrize("bad", ["collision", "=2", "collision=abc", "collision=nan", "a=inf"])
def test_pairs_refuse_bad_items(bad):
    with pytest.raises(argparse.ArgumentTypeError):
        pairs(bad)


def test_bad_values_are_one_line_parser_errors(capsys):
    for argv in (["--scales", "collision=nan"], ["--inner-steps", "x"], ["--mu-episodes", "1.5"]):
        with pytest.raises(SystemExit) as e:
            _parser().parse_args(argv)
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("drive-il: error:")


@dataclasses.dataclass(frozen=True)
class Scalars:
    lr: float = 0.1
    steps: int = 3
    greedy: bool = False
    kind: str = "a"
    inner: Inner = Inner()

    def validate(self) -> None:
        if self.steps < 1:
            raise DriveILError(f"steps must be >= 1, got {self.steps}")


def test_overrides_convert_each_scalar_field_and_validate():
    from drive_il.cli.options import with_overrides

    cfg = with_overrides(Scalars(), ["lr=0.5", "steps=7", "greedy=true", "kind=b"])
    assert cfg == Scalars(lr=0.5, steps=7, greedy=True, kind="b")
    assert with_overrides(Scalars(), []) == Scalars()
    with pytest.raises(DriveILError, match="steps must be >= 1"):
        with_overrides(Scalars(), ["steps=0"])


@pytest.mark.parametrize(
    ("item", "needle"),
    [
        ("nope=1", "has no field 'nope'"),
        ("lr=x", "'x' is not a number"),
        ("steps=0.5", "'0.5' is not an integer"),
        ("greedy=yes", "true or false"),
        ("inner=1", "cannot be set here"),
        ("lr", "use FIELD=VALUE"),
    ],
)
def test_bad_overrides_are_one_line_errors(item, needle):
    from drive_il.cli.options import with_overrides

    with pytest.raises(DriveILError) as e:
        with_overrides(Scalars(), [item])
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_a_nested_configs_fixed_subfields_get_no_option():
    @dataclasses.dataclass(frozen=True)
    class Holder:
        inner: Inner = dataclasses.field(
            default=Inner(), metadata={"flag_prefix": "in-", "fixed": ("steps",)}
        )

    p = Parser(prog="drive-il test")
    add_config_options(p, Holder())
    assert config_from_args(Holder(), p.parse_args(["--in-gamma", "0.5"])).inner.gamma == 0.5
    with pytest.raises(SystemExit):
        p.parse_args(["--in-steps", "4"])
