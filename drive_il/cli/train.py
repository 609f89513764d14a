"""``drive-il train NAME``: one command per registered learner (:mod:`drive_il.algos.registry`).

Every learner takes the same demonstrations source, ``--demos DIR`` (a dataset, ``--episodes N``
its first N) or ``--expert NAME --episodes N`` (collected now on training seed ``--seed``'s
episode seeds, exactly as the benchmark collects them), the same ``--seed``, ``--out``,
``--overwrite``, ``--workers``, ``--quiet`` and ``--json``, and one option per field of its
config dataclass (:mod:`drive_il.cli.options`). Learners that query an expert while training
(DAgger) take ``--expert NAME`` with or without ``--demos``.

Every input is checked first (options, config, the output path, the dataset's header or the
expert's file); only then are demonstrations loaded or collected, the learner trained and the
model written (atomically).
"""

from __future__ import annotations

import argparse
import functools
import time
from typing import Any

from drive_il.cli import common, options


def add_parser(sub: Any) -> None:
    from drive_il.algos.registry import FAMILIES, LEARNERS

    train = sub.add_parser(
        "train",
        help="train a learner and save its model",
        description="Learners by family: "
        + "; ".join(
            f"{fam}: {', '.join(n for n, e in LEARNERS.items() if e.family == fam)}"
            for fam in FAMILIES
            if any(e.family == fam for e in LEARNERS.values())
        ),
    )
    names = train.add_subparsers(
        dest="algo", required=True, metavar="LEARNER", parser_class=common.LazyParser
    )
    for entry in LEARNERS.values():
        p = names.add_parser(entry.name, help=entry.help, description=entry.help)
        common.add_arguments_later(p, functools.partial(_learner_options, entry=entry))
        p.set_defaults(func=run, learner=entry.name)


def _learner_options(p: argparse.ArgumentParser, entry: Any) -> None:
    """``drive-il train NAME``'s arguments: its data source, the common options, one option per
    config field (added when NAME is parsed or asked for help, :class:`common.LazyParser`)."""
    _source_options(p, entry)
    _common_options(p)
    options.add_config_options(
        p, entry.default_config(), title=f"{entry.name} options", fixed=entry.fixed
    )


def _source_options(p: argparse.ArgumentParser, entry: Any) -> None:
    from drive_il.envs import OBS_TYPES

    if entry.logged:
        _logged_options(p)
        return
    g = p.add_argument_group("demonstrations")
    g.add_argument("--demos", metavar="DIR", help="dataset folder (drive-il collect)")
    expert_help = (
        "the expert to query (and to collect --episodes from without --demos)"
        if entry.queries_expert
        else "collect --episodes demonstrations from this expert (instead of --demos)"
    )
    g.add_argument("--expert", metavar="NAME", help=expert_help)
    g.add_argument(
        "--episodes",
        type=common.nonneg_int,
        default=None,
        help="demonstrations: collected from --expert, or the first N of --demos",
    )
    common.add_preset_option(g, default=None)
    g.add_argument(
        "--obs-type",
        default=None,
        choices=OBS_TYPES,
        help="observation type (default: the dataset's; features for --expert)",
    )
    g.add_argument(
        "--temperature",
        type=common.nonneg_float,
        default=0.0,
        help="softmax temperature of the expert collecting demonstrations (0: greedy)",
    )


def _logged_options(p: argparse.ArgumentParser) -> None:
    """The one data source of the offline learners: a log with rewards (``drive-il log``)."""
    g = p.add_argument_group("logged data")
    g.add_argument(
        "--logged",
        required=True,
        metavar="PATH",
        help="logged dataset with rewards (drive-il log; any drive-il dataset with rewards)",
    )
    g.add_argument(
        "--episodes",
        type=common.positive_int,
        default=None,
        help="use the first N logged episodes (default: all)",
    )


def _common_options(p: argparse.ArgumentParser) -> None:
    from drive_il.seeds import MAX_TRAINING_SEED

    p.add_argument("--out", required=True, metavar="MODEL", help="model file to write")
    p.add_argument("--overwrite", action="store_true", help="replace an existing model file")
    p.add_argument(
        "--seed",
        type=common.nonneg_int,
        default=0,
        help=f"training seed, 0 .. {MAX_TRAINING_SEED} (also picks the demonstration seeds)",
    )
    p.add_argument("--workers", type=common.workers, default=1, help="rollout worker processes")
    common.add_output_options(p)


def source_from_args(args: argparse.Namespace, entry: Any) -> Any:
    """The demonstrations source the options name, checked (headers and names only)."""
    from drive_il.data.demos import DatasetSource, ExpertSource
    from drive_il.errors import DriveILError

    if entry.logged:  # rewards: from the header here, every step by the learner on load
        logged = DatasetSource(args.logged, episodes=args.episodes)
        logged.check_rewards(entry.name)
        return logged
    if args.demos is not None:
        if args.temperature:
            raise DriveILError("--temperature applies to --expert, not to --demos")
        if args.preset is not None:
            raise DriveILError("--preset applies to --expert; a dataset carries its own")
        if args.expert is not None and not entry.queries_expert:
            raise DriveILError(f"give --demos or --expert, not both ({entry.name} asks no expert)")
        src: Any = DatasetSource(
            args.demos, episodes=args.episodes, obs_type=args.obs_type, expert=args.expert
        )
        meta = src.check()
        if entry.queries_expert:
            from drive_il.experts import load_spec

            # The expert to query: --expert, else the one that recorded the dataset.
            load_spec(src.expert or meta.get("expert") or _missing_expert(entry))
        return src
    expert = args.expert
    if expert is None:
        if entry.min_demos > 0 or entry.queries_expert:
            raise DriveILError("give --demos DIR or --expert NAME --episodes N")
        from drive_il.experts import DEFAULT_EXPERT

        expert = DEFAULT_EXPERT  # a learner that needs no demonstration: only the preset counts
    episodes = args.episodes
    if episodes is None:
        if entry.min_demos > 0:
            raise DriveILError("--expert needs --episodes N (demonstrations to collect)")
        episodes = 0
    if episodes < entry.min_demos:
        raise DriveILError(f"{entry.name} needs --episodes >= {entry.min_demos}, got {episodes}")
    src = ExpertSource(
        expert,
        episodes,
        args.seed,
        preset=args.preset or "fast",
        obs_type=args.obs_type or "features",
        temperature=args.temperature,
    )
    src.check()
    return src


def _missing_expert(entry: Any) -> str:
    from drive_il.errors import DriveILError

    raise DriveILError(
        f"{entry.name} queries an expert and the dataset names none: give --expert NAME"
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    from drive_il.algos.registry import get
    from drive_il.seeds import check_training_seed

    entry = get(args.learner)
    entry.check_available()
    cfg = options.config_from_args(entry.default_config(), args)
    cfg.validate()
    check_training_seed(args.seed)
    out = common.check_output(args.out, overwrite=args.overwrite)
    source = source_from_args(args, entry)

    from drive_il.data.demos import load_demos

    t0 = time.perf_counter()
    demos = load_demos(source, workers=args.workers, progress=not args.quiet)
    entry.check_demos(cfg, demos)
    common.single_thread()
    res = entry.load().train(
        cfg, demos, seed=args.seed, progress=not args.quiet, workers=args.workers
    )
    res.save(out, extra={"source": dict(demos.source), "seed": args.seed})
    summary = {"out": str(out), **res.summary(), "wall_time_s": time.perf_counter() - t0}
    describe = getattr(entry.load(), "describe", None)  # a learner's own report lines, if any
    for line in describe(res) if describe is not None else ():
        common.announce(args, line)
    common.announce(
        args,
        f"{entry.name}: {res.demos} demonstrations, {res.expert_labels} expert labels, "
        f"trained in {res.train_time_s:.1f} s -> {out}",
    )
    return summary
