"""``drive-il train bc | dagger | imitation-bc | imitation-dagger``.

:func:`add_train_parser` adds the ``train`` command to the main CLI's subparsers. Every config
field becomes an option whose help text is the field's docstring (``--epochs`` is the epoch
budget); unset options keep the config's defaults. Each command's ``func(args)`` returns a
summary dict (the main CLI prints it, or its JSON with ``--json``), writes the model to
``--out`` and, unless ``--quiet``, shows progress bars and one summary line on stderr. Bad input
raises :class:`~drive_il.envs.DriveILError`.

Demonstrations for ``bc`` / ``imitation-bc`` come from a dataset (``--demos DIR``) or are
collected on the spot from an expert (``--expert NAME --episodes N [--seed S] [--preset P]
[--obs-type T]``, seeds ``S .. S+N-1``, all below the evaluation range).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import sys
import time
from pathlib import Path
from typing import Any

from drive_il.envs import OBS_TYPES, PRESETS
from drive_il.errors import DriveILError

_CHOICES: dict[str, tuple[str, ...]] = {
    "obs_type": OBS_TYPES,
    "preset": tuple(PRESETS),
    "beta": ("linear", "exponential"),
    "activation": ("relu", "tanh"),
    "monitor": ("val_acc", "val_loss"),
}
_ALIASES = {"max_epochs": ["--epochs", "--max-epochs"], "n_epochs": ["--epochs", "--n-epochs"]}


# -- config fields as options --------------------------------------------------------------------
# The fields are read from the modules' source (ast), so building the parser imports neither
# torch nor imitation: every drive-il command builds it.
_CONFIGS = {
    "BCConfig": "drive_il.algos.bc",
    "DAggerConfig": "drive_il.algos.dagger",
    "ImitationBCConfig": "drive_il.algos.peers",
    "ImitationDAggerConfig": "drive_il.algos.peers",
}


@dataclasses.dataclass(frozen=True)
class FieldSpec:
    """A config field as the parser sees it."""

    name: str
    annotation: str
    default: Any
    doc: str
    nested: tuple[str, dict[str, Any]] | None = None
    """(config class, overridden defaults) of a nested config field."""


def _literal(node: ast.AST | None) -> Any:
    try:
        return ast.literal_eval(node) if node is not None else None
    except ValueError:
        return None


def _nested(node: ast.AST | None) -> tuple[str, dict[str, Any]] | None:
    """``dataclasses.field(default_factory=Cls)`` or ``default_factory=lambda: Cls(k=v)``."""
    if not isinstance(node, ast.Call):
        return None
    for kw in node.keywords:
        if kw.arg != "default_factory":
            continue
        f = kw.value
        if isinstance(f, ast.Name):
            return f.id, {}
        if isinstance(f, ast.Lambda) and isinstance(f.body, ast.Call):
            call = f.body
            if isinstance(call.func, ast.Name):
                return call.func.id, {k.arg: _literal(k.value) for k in call.keywords if k.arg}
    return None


@functools.cache
def config_fields(cls_name: str) -> tuple[FieldSpec, ...]:
    """Fields of one of the config dataclasses, with their docstrings, read from source."""
    import importlib.util

    spec = importlib.util.find_spec(_CONFIGS[cls_name])
    assert spec is not None and spec.origin is not None
    tree = ast.parse(Path(spec.origin).read_text())
    for node in tree.body:
        if isinstance(node, ast.ClassDef) and node.name == cls_name:
            body = node.body
            break
    else:  # pragma: no cover
        raise LookupError(cls_name)
    out = []
    for i, stmt in enumerate(body):
        if not (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)):
            continue
        nxt = body[i + 1] if i + 1 < len(body) else None
        doc = ""
        if (
            isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            doc = " ".join(nxt.value.value.split())
        out.append(
            FieldSpec(
                stmt.target.id,
                ast.unparse(stmt.annotation),
                _literal(stmt.value),
                doc,
                _nested(stmt.value),
            )
        )
    return tuple(out)


def _scalar_type(annotation: str) -> Any:
    return {"int": int, "float": float, "str": str}.get(annotation)


def add_config_options(
    parser: argparse.ArgumentParser,
    cls_name: str,
    prefix: str,
    *,
    title: str | None = None,
    overrides: dict[str, Any] | None = None,
) -> None:
    """One option per scalar / bool / tuple-of-int field of config ``cls_name``; ``dest`` is
    ``prefix + field``, default ``None`` (keep the config's default, shown in the help with
    ``overrides`` applied)."""
    group = parser.add_argument_group(title or f"{cls_name} options")
    overrides = overrides or {}
    for f in config_fields(cls_name):
        flags = _ALIASES.get(f.name, ["--" + f.name.replace("_", "-")])
        default = overrides.get(f.name, f.default)
        if isinstance(default, tuple):
            default = " ".join(map(str, default))
        # argparse %-formats help texts
        help_ = f"{f.doc or f.name} (default: {default})".replace("%", "%%")
        kw: dict[str, Any] = {"dest": prefix + f.name, "default": None, "help": help_}
        if f.annotation == "bool":
            group.add_argument(*flags, action=argparse.BooleanOptionalAction, **kw)
        elif f.annotation.startswith("tuple[int"):
            group.add_argument(*flags, type=int, nargs="+", metavar="W", **kw)
        elif _scalar_type(f.annotation) is not None:
            if f.name in _CHOICES:
                kw["choices"] = _CHOICES[f.name]
            else:
                kw["metavar"] = f.name.split("_")[-1].upper()
            group.add_argument(*flags, type=_scalar_type(f.annotation), **kw)
        # nested configs get their own group (see add_train_parser)


def config_from_args(base: Any, args: argparse.Namespace, prefix: str, **fixed: Any) -> Any:
    """``base`` (a dataclass instance) with the given options and ``fixed`` replaced."""
    kw: dict[str, Any] = {}
    for f in dataclasses.fields(base):
        v = getattr(args, prefix + f.name, None)
        if v is not None:
            kw[f.name] = tuple(v) if isinstance(v, list) else v
    kw.update(fixed)
    return dataclasses.replace(base, **kw)


# -- shared pieces -------------------------------------------------------------------------------
def _positive(name: str, value: int | None) -> None:
    if value is not None and value < 1:
        raise DriveILError(f"{name} must be >= 1, got {value}")


def _check_out(args: argparse.Namespace) -> Path:
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise DriveILError(f"{out} exists; pass --overwrite to replace it")
    if out.is_dir():
        raise DriveILError(f"{out} is a directory; --out takes a model file path")
    return out


def _single_thread() -> None:
    """Small MLPs train fastest on one thread; on a shared machine torch's default (one thread
    per core) was measured slower (1.7 s vs 1.3 s for 30 epochs on 1500 samples, 2 cores)."""
    import torch

    torch.set_num_threads(1)


def _announce(args: argparse.Namespace, line: str) -> None:
    if not args.quiet:
        print(line, file=sys.stderr)


def _fmt(x: Any, spec: str = ".3f") -> str:
    return "-" if x is None else format(x, spec)


def _demos(args: argparse.Namespace) -> tuple[list[Any], dict[str, Any]]:
    """Demonstrations from ``--demos`` or collected from ``--expert`` (+ provenance)."""
    from drive_il.seeds import EVAL_SEED_BASE

    if args.demos is not None:
        if args.episodes is not None:
            raise DriveILError("--episodes applies to --expert, not to --demos")
        from drive_il.data import load_dataset

        trajs, meta = load_dataset(args.demos)
        kinds = sorted({tr.obs_type for tr in trajs})
        if args.obs_type is not None and kinds != [args.obs_type]:
            raise DriveILError(
                f"dataset {args.demos} holds {', '.join(kinds)} observations, "
                f"not {args.obs_type!r} (--obs-type)"
            )
        keep = ("expert", "policy", "preset", "obs_type", "temperature", "seeds")
        source = {"demos": str(args.demos), **{k: meta[k] for k in keep if k in meta}}
        return trajs, source
    if args.expert is None:
        raise DriveILError("give --demos DIR or --expert NAME --episodes N")
    if args.episodes is None:
        raise DriveILError("--expert needs --episodes N")
    _positive("--episodes", args.episodes)
    from drive_il.data.rollout import collect
    from drive_il.envs import get_preset
    from drive_il.experts import load_expert

    preset = args.preset or "fast"
    get_preset(preset)
    expert = load_expert(args.expert, temperature=args.temperature)
    seeds = list(range(args.seed, args.seed + args.episodes))
    if seeds[0] < 0 or seeds[-1] >= EVAL_SEED_BASE:
        raise DriveILError(
            f"demonstration seeds must lie in [0, {EVAL_SEED_BASE}) (below the evaluation range)"
        )
    t0 = time.perf_counter()
    eps = collect(
        expert,
        preset,
        seeds,
        obs_type=args.obs_type or "features",
        workers=args.workers,
        progress=not args.quiet,
        desc=f"collect {expert.name}",
    )
    source = {
        "expert": args.expert,
        "policy": expert.name,
        "temperature": args.temperature,
        "preset": preset,
        "obs_type": args.obs_type or "features",
        "seeds": seeds,
        "collect_time_s": time.perf_counter() - t0,
    }
    return [e.trajectory for e in eps], source


def _source_options(p: argparse.ArgumentParser) -> None:
    src = p.add_argument_group("demonstrations (one of)")
    x = src.add_mutually_exclusive_group(required=True)
    x.add_argument("--demos", metavar="DIR", help="dataset directory (drive-il collect)")
    x.add_argument("--expert", metavar="NAME", help="collect demonstrations from this expert")
    src.add_argument("--episodes", type=int, default=None, help="episodes to collect (--expert)")
    src.add_argument(
        "--preset", default=None, help=f"preset for --expert: {', '.join(PRESETS)} (default fast)"
    )
    src.add_argument(
        "--obs-type",
        default=None,
        choices=OBS_TYPES,
        help="observation type (default: the dataset's; features for --expert)",
    )
    src.add_argument(
        "--temperature", type=float, default=0.0, help="expert softmax temperature (--expert)"
    )


def _common_options(p: argparse.ArgumentParser, seed_help: str) -> None:
    p.add_argument("--out", required=True, metavar="MODEL", help="model file to write")
    p.add_argument("--overwrite", action="store_true", help="replace an existing model file")
    p.add_argument("--seed", type=int, default=0, help=seed_help)
    p.add_argument("--workers", type=int, default=1, help="rollout worker processes")
    p.add_argument("--quiet", action="store_true", help="no progress bars or summary line")
    p.add_argument("--json", action="store_true", help="print one JSON object")


# -- commands ------------------------------------------------------------------------------------
def cmd_bc(args: argparse.Namespace) -> dict[str, Any]:
    from drive_il.algos import bc

    _single_thread()
    _positive("--workers", args.workers)
    out = _check_out(args)
    cfg = config_from_args(bc.BCConfig(), args, "bc_")
    cfg.validate()
    trajs, source = _demos(args)
    res = bc.train(cfg, trajs, seed=args.seed, obs_type=args.obs_type, progress=not args.quiet)
    s = res.summary()
    res.policy.save(out, kind="bc", extra={"source": source, "seed": args.seed, "summary": s})
    return _bc_summary("bc", out, res.policy.obs_type, trajs, source, s, args)


def cmd_imitation_bc(args: argparse.Namespace) -> dict[str, Any]:
    from drive_il.algos import peers

    _single_thread()
    _positive("--workers", args.workers)
    out = _check_out(args)
    cfg = config_from_args(peers.ImitationBCConfig(), args, "ibc_")
    cfg.validate()
    trajs, source = _demos(args)
    res = peers.train_bc(
        cfg, trajs, seed=args.seed, obs_type=args.obs_type, progress=not args.quiet
    )
    s = res.summary()
    res.save(out, kind="imitation-bc", extra={"source": source, "seed": args.seed, "summary": s})
    return _bc_summary("imitation-bc", out, res.policy.obs_type, trajs, source, s, args)


def _bc_summary(
    algo: str,
    out: Path,
    obs_type: str,
    trajs: list[Any],
    source: dict[str, Any],
    s: dict[str, Any],
    args: argparse.Namespace,
) -> dict[str, Any]:
    result = {
        "algo": algo,
        "out": str(out),
        "obs_type": obs_type,
        "episodes": len(trajs),
        "samples": int(sum(len(t) for t in trajs)),
        **{k: v for k, v in s.items() if k != "wall_time_s"},
        "train_time_s": s["wall_time_s"],
    }
    if "collect_time_s" in source:
        result["collect_time_s"] = source["collect_time_s"]
    best = f" (best {s['best_epoch']})" if s.get("best_epoch") else ""
    _announce(
        args,
        f"{algo}: {s['epochs']} epochs{best}, train acc {_fmt(s['train_accuracy'])}, "
        f"val acc {_fmt(s.get('val_accuracy'))}, {s['wall_time_s']:.1f} s -> {out}",
    )
    return result


def _initial_demos(args: argparse.Namespace) -> tuple[list[Any] | None, str | None]:
    """``--initial-demos`` and the observation type to use (``--obs-type``, else the
    dataset's, else None: the config's default)."""
    requested = args.cfg_obs_type
    if args.initial_demos is None:
        return None, requested
    from drive_il.data import load_dataset

    trajs, _ = load_dataset(args.initial_demos)
    kinds = sorted({tr.obs_type for tr in trajs})
    if len(kinds) != 1 or (requested is not None and kinds != [requested]):
        raise DriveILError(
            f"dataset {args.initial_demos} holds {', '.join(kinds)} observations"
            + (f", not {requested!r} (--obs-type)" if requested else "")
        )
    return trajs, kinds[0]


def _dagger_summary(algo: str, out: Path, s: dict[str, Any], args: argparse.Namespace) -> dict:
    _announce(
        args,
        f"{algo}: {s['rounds']} rounds, {s['labels']} expert labels, final disagreement "
        f"{_fmt(s['final_disagreement'])}, eval return {_fmt(s['eval_return'], '.2f')}, "
        f"crash rate {_fmt(s['eval_crash_rate'], '.2f')}, {s['wall_time_s']:.1f} s -> {out}",
    )
    return {"algo": algo, "out": str(out), **s}


def cmd_dagger(args: argparse.Namespace) -> dict[str, Any]:
    from drive_il.algos import dagger
    from drive_il.experts import load_expert

    _single_thread()
    _positive("--workers", args.workers)
    out = _check_out(args)
    expert = load_expert(args.expert)
    initial, obs_type = _initial_demos(args)
    base = dagger.DAggerConfig()
    bc_cfg = config_from_args(base.bc, args, "bc_")
    fixed = {"bc": bc_cfg} | ({"obs_type": obs_type} if obs_type else {})
    cfg = config_from_args(base, args, "cfg_", **fixed)
    cfg.validate()
    res = dagger.train(
        cfg,
        expert=expert,
        seed=args.seed,
        initial_demos=initial,
        workers=args.workers,
        progress=not args.quiet,
    )
    s = res.summary()
    res.save(out, extra={"expert": args.expert, "seed": args.seed, "summary": s})
    return _dagger_summary("dagger", out, s, args)


def cmd_imitation_dagger(args: argparse.Namespace) -> dict[str, Any]:
    from drive_il.algos import peers
    from drive_il.experts import load_expert

    _single_thread()
    _positive("--workers", args.workers)
    out = _check_out(args)
    expert = load_expert(args.expert)
    initial, obs_type = _initial_demos(args)
    base = peers.ImitationDAggerConfig()
    bc_cfg = config_from_args(base.bc, args, "ibc_")
    fixed = {"bc": bc_cfg} | ({"obs_type": obs_type} if obs_type else {})
    cfg = config_from_args(base, args, "cfg_", **fixed)
    cfg.validate()
    res = peers.train_dagger(
        cfg,
        expert=expert,
        seed=args.seed,
        initial_demos=initial,
        workers=args.workers,
        progress=not args.quiet,
    )
    s = res.summary()
    res.save(out, kind="imitation-dagger", extra={"expert": args.expert, "seed": args.seed})
    return _dagger_summary("imitation-dagger", out, s, args)


# -- parser --------------------------------------------------------------------------------------
def add_legacy_parsers(sub: Any, skip: set[str]) -> None:
    """Add the learners not yet on the contract to ``drive-il train`` (``sub``: its subparsers)."""
    from drive_il.seeds import EVAL_SEED_BASE

    seed_dagger = (
        f"first training episode seed (episodes use seed, seed + 1, ... < {EVAL_SEED_BASE}) "
        "and training seed"
    )
    seed_demo = "first demonstration seed (--expert) and training seed"
    if "imitation-bc" not in skip:
        p = sub.add_parser("imitation-bc", help="imitation library's BC on the same data")
        _source_options(p)
        _common_options(p, seed_demo)
        add_config_options(p, "ImitationBCConfig", "ibc_", title="imitation BC")
        p.set_defaults(func=cmd_imitation_bc)

    for name, cls_name, bc_prefix, func, help_ in (
        ("dagger", "DAggerConfig", "bc_", cmd_dagger, "DAgger (drive-il)"),
        (
            "imitation-dagger",
            "ImitationDAggerConfig",
            "ibc_",
            cmd_imitation_dagger,
            "imitation library's DAgger with the planner expert",
        ),
    ):
        if name in skip:
            continue
        p = sub.add_parser(name, help=help_)
        p.add_argument("--expert", default="fast", help="expert name (experts/NAME.toml)")
        p.add_argument("--initial-demos", metavar="DIR", default=None, help="dataset to start from")
        _common_options(p, seed_dagger)
        add_config_options(p, cls_name, "cfg_", title=name)
        (nested,) = [f.nested for f in config_fields(cls_name) if f.nested]
        add_config_options(p, nested[0], bc_prefix, title="retraining", overrides=nested[1])
        p.set_defaults(func=func)


__all__ = [
    "FieldSpec",
    "add_config_options",
    "add_legacy_parsers",
    "config_fields",
    "config_from_args",
]
