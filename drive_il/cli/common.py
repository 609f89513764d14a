"""What every command shares: the parser that reports errors in one line, option types that
reject bad values while parsing, output-path checks made before any work, and printing.

Every input is checked before a rollout or a training starts; a bad one is one line
``drive-il: error: ...`` on stderr and exit code 2 (:data:`drive_il.errors.EXIT_USAGE`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn, TypeVar

from drive_il.errors import EXIT_USAGE, DriveILError

PROG = "drive-il"
POLICY_HELP = "random | expert:NAME[@T][+eps=E] | rung:LADDER/RUNG | model path | greedy:POLICY"


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line ``drive-il: error: ...`` (exit code 2),
    without the usage block: the command's ``--help`` shows that."""

    def error(self, message: str) -> NoReturn:
        where = self.prog.removeprefix(PROG).strip()
        prefix = f"{where}: " if where else ""
        print(f"{PROG}: error: {prefix}{message}", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


class LazyParser(Parser):
    """A sub-command's parser whose arguments are added the first time it parses or shows its
    help. ``drive-il train`` has one sub-command per learner, and adding a learner's options
    imports its module and reads its config's field docs; a command that never names that
    learner (every other command, every other learner) does not pay for it."""

    populate: Callable[[argparse.ArgumentParser], None] | None = None

    def complete(self) -> LazyParser:
        """Add the pending arguments now (parsing and help do it first); returns the parser."""
        build, self.populate = self.populate, None
        if build is not None:
            build(self)
        return self

    def parse_known_args(self, args: Any = None, namespace: Any = None) -> Any:
        return super(LazyParser, self.complete()).parse_known_args(args, namespace)

    def format_usage(self) -> str:
        return super(LazyParser, self.complete()).format_usage()

    def format_help(self) -> str:
        return super(LazyParser, self.complete()).format_help()


def add_arguments_later(
    p: argparse.ArgumentParser, build: Callable[[argparse.ArgumentParser], None]
) -> None:
    """``build(p)`` when ``p`` first parses or shows help (a :class:`LazyParser`), else now."""
    if isinstance(p, LazyParser):
        p.populate = build
    else:
        build(p)


@dataclasses.dataclass
class Outcome:
    """A command's result with an exit code other than 0 (e.g. a sweep with failed runs: its
    report is written, then each failure is one line on stderr and the exit code is 1)."""

    result: dict[str, Any]
    code: int = 0
    messages: list[str] = dataclasses.field(default_factory=list)


# -- option types (argparse calls them; a ValueError/ArgumentTypeError is a one-line error) ------
def _number(text: str, kind: Callable[[str], Any]) -> Any:
    try:
        return kind(text)
    except ValueError:
        name = "an integer" if kind is int else "a number"
        raise argparse.ArgumentTypeError(f"must be {name}, got {text!r}") from None


def finite_float(text: str) -> float:
    """A finite float (NaN and infinities are refused)."""
    x = _number(text, float)
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return float(x)


def integer(text: str) -> int:
    return int(_number(text, int))


N = TypeVar("N", int, float)


def _bounded(parse: Callable[[str], N], low: N, *, strict: bool) -> Callable[[str], N]:
    """``parse`` with ``x > low`` (``strict``) or ``x >= low`` required."""

    def check(text: str) -> N:
        x = parse(text)
        if x < low or (strict and x == low):
            sign = ">" if strict else ">="
            raise argparse.ArgumentTypeError(f"must be {sign} {low:g}, got {text!r}")
        return x

    return check


positive_float = _bounded(finite_float, 0.0, strict=True)
nonneg_float = _bounded(finite_float, 0.0, strict=False)
positive_int = _bounded(integer, 1, strict=False)
nonneg_int = _bounded(integer, 0, strict=False)


def workers(text: str) -> int:
    """Worker processes: 1 .. the number of CPUs times 4."""
    x = positive_int(text)
    cap = 4 * (os.cpu_count() or 1)
    if x > cap:
        raise argparse.ArgumentTypeError(f"must be at most {cap} on this machine, got {x}")
    return x


def comma_names(text: str) -> tuple[str, ...]:
    """A comma-separated list of names (spaces around names and empty items dropped)."""
    return tuple(x.strip() for x in text.split(",") if x.strip())


def comma_ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in comma_names(text))
    except ValueError:
        msg = f"not a comma-separated list of integers: {text!r}"
        raise argparse.ArgumentTypeError(msg) from None


# -- output paths --------------------------------------------------------------------------------
def check_output(path: str | Path, *, overwrite: bool, kind: str = "file") -> Path:
    """Check, before any work, that ``path`` can be written: its parent is an existing, writable
    folder (a probe file is created and removed there), and ``path`` does not exist unless
    ``overwrite`` (and then is of the same ``kind``: ``file`` or ``dir``)."""
    out = Path(path)
    if str(path).strip() == "":
        raise DriveILError("the output path is empty")
    if out.exists() or out.is_symlink():
        if not overwrite:
            raise DriveILError(f"{out} exists; pass --overwrite to replace it")
        if kind == "file" and out.is_dir():
            raise DriveILError(f"{out} is a folder; give a file path")
        if kind == "dir" and not out.is_dir():
            raise DriveILError(f"{out} is a file; give a folder path")
    parent = out.absolute().parent
    if not parent.is_dir():
        raise DriveILError(f"cannot write {out}: folder {parent} does not exist")
    try:
        with tempfile.NamedTemporaryFile(dir=parent, prefix=".drive-il-probe-"):
            pass
    except OSError as e:
        raise DriveILError(f"cannot write {out}: {e.strerror or e}") from None
    return out


def check_dataset_output(path: str | Path, *, overwrite: bool) -> Path:
    """:func:`check_output` for a dataset, which is a folder (Minari format), not an HDF5 file."""
    out = check_output(path, overwrite=overwrite, kind="dir")
    if out.suffix.lower() in (".hdf5", ".h5"):
        raise DriveILError(
            f"{out}: a dataset is a folder (Minari format); pass e.g. {out.with_suffix('')}"
        )
    return out


def check_suffix(path: Path, suffixes: tuple[str, ...], what: str) -> None:
    if path.suffix.lower() not in suffixes:
        raise DriveILError(
            f"{what} {path}: unsupported extension {path.suffix or '(none)'!r}; "
            f"use {' or '.join(suffixes)}"
        )


def write_text_atomic(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file renamed into place."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text)
        tmp.replace(path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise DriveILError(f"cannot write {path}: {e.strerror or e}") from None
    return path


# -- options shared by several commands ----------------------------------------------------------
def add_output_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", action="store_true", help="no progress bars or summary line")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def preset_name(text: str) -> str:
    """An environment preset's name (:data:`drive_il.envs.PRESETS`)."""
    from drive_il.envs import PRESETS

    if text not in PRESETS:
        raise argparse.ArgumentTypeError(
            f"unknown preset {text!r}; choose from {', '.join(PRESETS)}"
        )
    return text


def add_preset_option(p: Any, default: str | None = "fast") -> None:
    from drive_il.envs import PRESETS

    p.add_argument(
        "--preset",
        default=default,
        type=preset_name,
        metavar="{" + ",".join(PRESETS) + "}",
        help=f"environment preset (default: {default or 'the data source'})",
    )


def announce(args: argparse.Namespace, line: str) -> None:
    """One summary line on stderr, unless ``--quiet``."""
    if not getattr(args, "quiet", False):
        print(line, file=sys.stderr)


def single_thread() -> None:
    """Small MLPs train fastest on one thread (torch's default uses every core)."""
    import torch

    torch.set_num_threads(1)


def print_result(result: dict[str, Any], as_json: bool) -> None:
    if as_json:  # strict JSON: NaN and infinities become null
        print(json.dumps(_finite_or_null(result), default=_json_default, allow_nan=False))
        return
    for k, v in result.items():
        if isinstance(v, float):
            v = f"{v:.4g}"
        elif isinstance(v, list) and v and isinstance(v[0], float):
            v = "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
        elif isinstance(v, dict):
            v = json.dumps(v, default=_json_default)
        print(f"{k:>18}: {v}")


def _finite_or_null(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite_or_null(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite_or_null(v) for v in x]
    if hasattr(x, "item") and getattr(x, "ndim", 1) == 0:
        return _finite_or_null(x.item())
    if hasattr(x, "tolist"):
        return _finite_or_null(x.tolist())
    return x


def _json_default(x: Any) -> Any:
    if hasattr(x, "item"):
        return x.item()
    if hasattr(x, "tolist"):
        return x.tolist()
    return str(x)


def exit_code(run: Callable[[], int | None], prog: str = PROG) -> int:
    """``run()``'s exit code; bad input (:class:`DriveILError`) is one line on stderr and code 2,
    Ctrl-C one line and code 130; a reader that closes the pipe early (``drive-il eval ... --json |
    head``) ends the command quietly with code 141, as a shell's SIGPIPE would. The scripts under
    ``scripts/`` end with ``sys.exit(exit_code(main, "NAME"))``."""
    try:
        return run() or 0
    except DriveILError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # stdout's reader is gone: point stdout at devnull so the interpreter's final flush
        # does not raise again (the Python documentation's recipe for SIGPIPE)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
