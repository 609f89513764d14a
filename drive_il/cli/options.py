"""A learner's config dataclass as command-line options (cleanrl's and tyro's habit).

Every field becomes ``--field-name`` whose help is the field's docstring; unset options keep the
config's defaults. Types map to parsers that reject bad values while parsing:

=================================  =============================================================
``int``, ``float``, ``str``         one value (floats must be finite)
``bool``                            ``--name`` / ``--no-name``
``Literal[...]``                    one of the choices
``tuple[int, ...]``                 several values: ``--hidden-sizes 64 64``
``tuple[str, ...]``                 a comma-separated list: ``--features speed,collision``
``tuple[tuple[str, float], ...]``   comma-separated ``NAME=VALUE`` pairs: ``collision=26,speed=2``
a nested config dataclass           its fields, in a group of their own (DAgger's ``bc``)
``X | None``                        as ``X``; unset keeps the default
=================================  =============================================================

A field's flag is ``--field-name`` (or an alias in :data:`ALIASES`); its
``dataclasses.field(metadata=...)`` can say otherwise: ``{"flags": ("--mu-episodes",)}`` names
the field's flags (when ``--field-name`` belongs to the train command, e.g. ``--episodes``), and
on a nested config ``{"flag_prefix": "planner-"}`` prefixes its fields' flags
(``--planner-gamma``: the nested config's fields may share names with the outer one's);
``{"metavar": "PATH"}`` names the value in ``--help``.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import inspect
import sys
import types
import typing
from collections.abc import Callable, Collection
from typing import Any

from drive_il.cli.common import finite_float, integer
from drive_il.errors import DriveILError

ALIASES = {"max_epochs": ["--epochs", "--max-epochs"], "n_epochs": ["--epochs", "--n-epochs"]}
"""Extra flags of some fields (``--epochs`` is every learner's epoch budget)."""

_FLAG_COLLISIONS = {
    "seed",
    "out",
    "overwrite",
    "workers",
    "quiet",
    "json",
    "demos",
    "expert",
    "episodes",
    "preset",
    "obs_type",
    "temperature",
}
"""Flags the train command owns; a config field may not take one of them (name its flags in
the field's metadata instead)."""
_OWNED_FLAGS = {"--" + n.replace("_", "-") for n in _FLAG_COLLISIONS}


@functools.cache
def _class_nodes(module: str) -> dict[str, ast.ClassDef]:
    """Every class of ``module``'s source by qualified name, from one parse of the module
    (``inspect.getsource`` of a class parses its whole module again for each class)."""
    try:
        tree = ast.parse(inspect.getsource(sys.modules[module]))
    except (KeyError, OSError, TypeError):
        return {}
    nodes: dict[str, ast.ClassDef] = {}

    def visit(body: list[ast.stmt], prefix: str) -> None:
        for stmt in body:
            if isinstance(stmt, ast.ClassDef):
                nodes[prefix + stmt.name] = stmt
                visit(stmt.body, f"{prefix}{stmt.name}.")

    visit(tree.body, "")
    return nodes


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """The docstring under each field of a dataclass and of the dataclasses it derives from,
    read from their modules' source."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if dataclasses.is_dataclass(klass):
            docs.update(_own_field_docs(klass))
    return docs


def _own_field_docs(cls: type) -> dict[str, str]:
    body = _class_nodes(cls.__module__).get(cls.__qualname__)
    if body is None:
        return {}
    docs: dict[str, str] = {}
    stmts = body.body
    for stmt, nxt in zip(stmts, [*stmts[1:], None]):
        if (
            isinstance(stmt, ast.AnnAssign)
            and isinstance(stmt.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[stmt.target.id] = " ".join(nxt.value.value.split())
    return docs


def _strip_optional(hint: Any) -> Any:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return hint


def pairs(text: str) -> tuple[tuple[str, float], ...]:
    """``NAME=VALUE,NAME=VALUE`` as ((name, value), ...); values finite."""
    out = []
    for item in (x.strip() for x in text.split(",")):
        if not item:
            continue
        name, eq, value = item.partition("=")
        if not eq or not name.strip():
            raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {item!r}")
        out.append((name.strip(), finite_float(value.strip())))
    return tuple(out)


def names(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def _kwargs(hint: Any) -> dict[str, Any] | None:
    """argparse keywords of a field type (None: not an option, e.g. a nested config)."""
    hint = _strip_optional(hint)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is bool:
        return {"action": argparse.BooleanOptionalAction}
    if hint is int:
        return {"type": integer, "metavar": "N"}
    if hint is float:
        return {"type": finite_float, "metavar": "X"}
    if hint is str:
        return {"type": str, "metavar": "S"}
    if origin is typing.Literal:
        return {"choices": args, "type": type(args[0])}
    if origin is tuple and args[-1:] == (Ellipsis,):
        inner = _strip_optional(args[0])
        if inner is int:
            return {"type": integer, "nargs": "+", "metavar": "N"}
        if inner is float:
            return {"type": finite_float, "nargs": "+", "metavar": "X"}
        if inner is str:
            return {"type": names, "metavar": "A,B"}
        if typing.get_origin(inner) is tuple:
            return {"type": pairs, "metavar": "NAME=X,..."}
    return None


def _nested(hint: Any) -> type | None:
    hint = _strip_optional(hint)
    return hint if isinstance(hint, type) and dataclasses.is_dataclass(hint) else None


def _show(v: Any) -> str:
    if isinstance(v, tuple):
        if v and isinstance(v[0], tuple):
            return ",".join(f"{a}={b:g}" for a, b in v)
        return " ".join(map(str, v)) if v and isinstance(v[0], (int, float)) else ",".join(v)
    return str(v)


def field_flags(f: dataclasses.Field[Any], flag_prefix: str = "") -> list[str]:
    """The command-line flags of a config field (see the module doc)."""
    own = f.metadata.get("flags")
    if own:
        return list(own)
    if flag_prefix:
        return ["--" + flag_prefix + f.name.replace("_", "-")]
    return ALIASES.get(f.name, ["--" + f.name.replace("_", "-")])


def add_config_options(
    parser: argparse.ArgumentParser,
    cfg: Any,
    *,
    prefix: str = "cfg.",
    title: str | None = None,
    flag_prefix: str = "",
    fixed: Collection[str] = (),
) -> None:
    """One option per field of the config instance ``cfg`` (its values are the defaults shown)
    but the top-level fields named in ``fixed``; ``dest`` is ``prefix + field``, default None
    (unset). Nested configs get their own group with ``dest`` ``prefix + field + '.' +
    subfield`` (and flags prefixed by the field's ``flag_prefix`` metadata, if any; its
    ``fixed`` metadata names subfields that get no option)."""
    cls: type = type(cfg)
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    group = parser.add_argument_group(title or f"{cls.__name__} options")
    for f in dataclasses.fields(cls):
        if not f.init or f.name in fixed:
            continue
        hint = hints[f.name]
        value = getattr(cfg, f.name)
        nested = _nested(hint)
        if nested is not None:
            add_config_options(
                parser,
                value,
                prefix=f"{prefix}{f.name}.",
                title=docs.get(f.name) or f.name,
                flag_prefix=flag_prefix + f.metadata.get("flag_prefix", ""),
                fixed=f.metadata.get("fixed", ()),
            )
            continue
        kw = _kwargs(hint)
        if kw is None:  # pragma: no cover - a config type this table does not cover
            raise TypeError(f"{cls.__name__}.{f.name}: no option for type {hint}")
        flags = field_flags(f, flag_prefix)
        if set(flags) & _OWNED_FLAGS:
            raise TypeError(f"{cls.__name__}.{f.name} collides with a train option: {flags}")
        if "metavar" in f.metadata:
            kw = {**kw, "metavar": f.metadata["metavar"]}
        doc = docs.get(f.name, f.name)
        help_ = f"{doc} (default: {_show(value)})".replace("%", "%%")
        group.add_argument(*flags, dest=prefix + f.name, default=None, help=help_, **kw)


def config_from_args(cfg: Any, args: argparse.Namespace, *, prefix: str = "cfg.") -> Any:
    """``cfg`` with every option the user set replaced (nested configs too), not validated."""
    cls: type = type(cfg)
    hints = typing.get_type_hints(cls)
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        value = getattr(cfg, f.name)
        if _nested(hints[f.name]) is not None:
            new = config_from_args(value, args, prefix=f"{prefix}{f.name}.")
            if new != value:
                changes[f.name] = new
            continue
        v = getattr(args, prefix + f.name, None)
        if v is not None:
            changes[f.name] = tuple(v) if isinstance(v, list) else v
    try:
        return dataclasses.replace(cfg, **changes)
    except (TypeError, ValueError) as e:
        raise DriveILError(f"{cls.__name__}: {e}") from None


def field_value(cfg: Any, name: str, text: str) -> Any:
    """``text`` as the value of ``cfg``'s top-level field ``name`` (bool: ``true`` or
    ``false``; int, float, str; a tuple of words, comma-separated), for ``FIELD=VALUE``
    overrides; a one-line error for an unknown field, one of another type, or a value of the
    wrong type."""
    cls = type(cfg).__name__
    if name not in {f.name for f in dataclasses.fields(cfg)}:
        raise DriveILError(f"{cls} has no field {name!r}")
    cur = getattr(cfg, name)
    if isinstance(cur, bool):
        if text not in ("true", "false"):
            raise DriveILError(f"{cls}.{name} is true or false, got {text!r}")
        return text == "true"
    if isinstance(cur, tuple) and all(isinstance(x, str) for x in cur):
        return names(text)  # a list of words, comma-separated
    if not isinstance(cur, (int, float, str)):
        raise DriveILError(
            f"{cls}.{name} is not a number, a word or a list of words: it cannot be set here"
        )
    try:
        return type(cur)(text)
    except ValueError:
        kind = "an integer" if isinstance(cur, int) else "a number"
        raise DriveILError(f"{cls}.{name}: {text!r} is not {kind}") from None


def with_overrides(cfg: Any, items: Collection[str]) -> Any:
    """``cfg`` with each ``FIELD=VALUE`` of ``items`` applied (:func:`field_value`), checked."""
    changes: dict[str, Any] = {}
    for item in items:
        name, eq, text = item.partition("=")
        if not eq:
            raise DriveILError(f"{item!r}: use FIELD=VALUE")
        changes[name] = field_value(cfg, name, text)
    cfg = dataclasses.replace(cfg, **changes)
    cfg.validate()
    return cfg


OptionAdder = Callable[[argparse.ArgumentParser], None]
