"""``drive-il log`` and ``drive-il ope``: log noisy-expert behavior data, estimate policies on it.

::

    drive-il log --expert fast --temperature 0.05 --episodes 200 --preset fast --out data/log-T05
    drive-il ope --logged data/log-T05 --policy expert:fast --policy random --json
    drive-il log --logger expert:fast@0.05=0.5 --logger expert:fast+eps=0.3=0.3 \
        --logger random=0.2 --episodes 200 --out data/log-mix
    drive-il ope --logged data/log-mix --policy expert:fast --weighting balance --delta 0.05

``log --logger POLICY=SHARE`` (repeated) logs a mixture of loggers (:mod:`drive_il.ope.loggers`):
each episode driven by one logger drawn with its share, every logger's full action distribution
recorded at every step. ``ope`` reads either kind of log; on a log of several loggers it weights
each episode by the balance heuristic (``--weighting balance``), by its own logger (``own``),
or by the balance heuristic with the loggers' density ratios as control variates
(``balance-cv``, :mod:`drive_il.ope.control_variates`), and ``--delta`` adds the
high-confidence lower bounds of :mod:`drive_il.ope.bounds`.

``add_log_parser`` / ``add_ope_parser`` add the sub-commands to the ``drive-il`` parser; each sets
``func`` (args -> result dict). Every input is checked before work starts: option values while
parsing (numbers finite and in range, estimator names, presets), then the expert, the policies,
the seeds and the output path; a logged dataset is checked (its behavior probabilities) before
any target is scored. Bad input, a target that puts mass where the behavior never goes, or a
re-simulation that does not reproduce the log is a :class:`~drive_il.errors.DriveILError`: one
line, exit code 2.

``ope`` prints its table (value, 95% bootstrap CI, ESS) on stdout unless ``--json`` is given, in
which case stdout holds exactly one JSON object (the returned dict, with the table rows under
``results`` and the rendered table under ``table``). Warnings (ESS/n below
:data:`~drive_il.ope.offline.ESS_WARNING`, or a mean importance weight below
:data:`~drive_il.ope.offline.MEAN_WEIGHT_WARNING` where its expectation is 1) follow the table,
or with ``--json`` go to stderr and into ``warnings``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

from drive_il.cli import common
from drive_il.errors import DriveILError
from drive_il.seeds import LOG_SEED_BASE, LOG_SEED_END


# -- option types --------------------------------------------------------------------------------
def unit_float(text: str) -> float:
    """A finite number in [0, 1]."""
    x = common.finite_float(text)
    if not 0.0 <= x <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {text!r}")
    return x


def open_unit_float(text: str) -> float:
    """A finite number strictly between 0 and 1 (a bound's delta)."""
    x = common.finite_float(text)
    if not 0.0 < x < 1.0:
        raise argparse.ArgumentTypeError(f"must lie in (0, 1), got {text!r}")
    return x


def logger_share(text: str) -> tuple[str, float]:
    """``POLICY=SHARE`` (:func:`drive_il.ope.loggers.parse_logger`)."""
    from drive_il.ope.loggers import parse_logger

    try:
        return parse_logger(text)
    except DriveILError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def estimator_names(text: str) -> tuple[str, ...]:
    """Comma-separated estimator names (:data:`drive_il.ope.estimators.ESTIMATORS`)."""
    from drive_il.ope.offline import parse_estimators

    try:
        return parse_estimators(text)
    except DriveILError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


# -- log -----------------------------------------------------------------------------------------
def cmd_log(args: argparse.Namespace) -> dict[str, Any]:
    if args.logger:
        return _log_loggers(args)
    if args.record:
        raise DriveILError("--record needs --logger (it records beside several loggers)")
    from drive_il.experts import load_spec
    from drive_il.policies import behavior_spec
    from drive_il.seeds import log_seeds

    # Every input first: nothing is rolled out before they all pass.
    spec = behavior_spec(args.expert, temperature=args.temperature, epsilon=args.epsilon)
    load_spec(args.expert)
    seeds = log_seeds(args.episodes, args.seed)
    out = common.check_dataset_output(args.out, overwrite=args.overwrite)

    from drive_il.data import save_dataset
    from drive_il.ope.logs import behavior_kind, log_behavior

    t0 = time.perf_counter()
    trajs = log_behavior(
        args.expert,
        temperature=args.temperature,
        epsilon=args.epsilon,
        preset=args.preset,
        episodes=args.episodes,
        seed=args.seed,
        workers=args.workers,
        obs_type=args.obs_type,
        progress=not args.quiet,
    )
    wall = time.perf_counter() - t0
    meta = {
        "kind": "ope-behavior",
        "expert": args.expert,
        "behavior": spec,
        "behavior_kind": behavior_kind(args.temperature, args.epsilon),
        "temperature": args.temperature,
        "epsilon": args.epsilon,
        **_log_meta(args, seeds, wall),
    }
    path = save_dataset(out, trajs, meta, overwrite=args.overwrite)
    return _log_result(path, spec, trajs, args, seeds, wall)


def _log_meta(args: argparse.Namespace, seeds: list[int], wall: float) -> dict[str, Any]:
    """The metadata every log records about how it was made."""
    return {
        "preset": args.preset,
        "obs_type": args.obs_type,
        "seeds": seeds,
        "seed_range": [LOG_SEED_BASE, LOG_SEED_END],
        "workers": args.workers,
        "wall_time_s": wall,
    }


def _log_result(
    path: Path, behavior: str, trajs: list[Any], args: argparse.Namespace, seeds: list[int],
    wall: float,
) -> dict[str, Any]:  # fmt: skip
    """What ``drive-il log`` prints: where, what, how much, and the logged returns."""
    return {
        "out": str(path),
        "behavior": behavior,
        "preset": args.preset,
        "episodes": len(trajs),
        "steps": int(sum(len(t) for t in trajs)),
        "first_seed": seeds[0],
        "mean_return": sum(t.ret for t in trajs) / len(trajs),
        "crash_rate": sum(t.crashed for t in trajs) / len(trajs),
        "wall_time_s": wall,
    }


def _log_loggers(args: argparse.Namespace) -> dict[str, Any]:
    """``drive-il log --logger POLICY=SHARE ...``: a log of several loggers."""
    from drive_il.envs import get_preset
    from drive_il.ope.loggers import check_loggers
    from drive_il.policies import check_policy_spec
    from drive_il.seeds import log_seeds

    # Every input first: nothing is rolled out before they all pass.
    if args.temperature is not None or args.epsilon is not None:
        raise DriveILError(
            "give either --logger POLICY=SHARE (several loggers) or --temperature / --epsilon "
            "(one noisy expert), not both"
        )
    specs = [spec for spec, _ in args.logger]
    shares = check_loggers(specs, [share for _, share in args.logger])
    for spec in [*specs, *args.record]:
        check_policy_spec(spec)
    get_preset(args.preset)
    seeds = log_seeds(args.episodes, args.seed)
    out = common.check_dataset_output(args.out, overwrite=args.overwrite)

    from drive_il.ope.loggers import log_loggers, save_logger_log

    t0 = time.perf_counter()
    log = log_loggers(
        specs,
        list(shares),
        preset=args.preset,
        episodes=args.episodes,
        seed=args.seed,
        workers=args.workers,
        obs_type=args.obs_type,
        progress=not args.quiet,
        record=args.record,
    )
    wall = time.perf_counter() - t0
    meta = {"kind": "ope-loggers", **_log_meta(args, seeds, wall)}
    path = save_logger_log(out, log, meta, overwrite=args.overwrite)
    about = log.metadata()
    result = _log_result(path, about["behavior"], log.trajectories, args, seeds, wall)
    return {**result, "loggers": about["loggers"], "recorded": about["recorded"]}


def add_log_parser(subparsers: Any) -> argparse.ArgumentParser:
    """``drive-il log``: record noisy-expert behavior data with its full action distributions."""
    p = subparsers.add_parser(
        "log",
        help="log noisy-expert behavior data for off-policy evaluation",
        description=(
            "Roll out the expert with softmax (--temperature), epsilon-greedy (--epsilon) or "
            "both (softmax mixed with a uniform share) noise and save every step's full "
            "behavior distribution; or, with --logger POLICY=SHARE repeated, a mixture of "
            "loggers, each episode driven by one drawn with its share and every logger's "
            "distribution recorded at every step. Seeds lie in the logging "
            f"range [{LOG_SEED_BASE}, {LOG_SEED_END}), apart from training and evaluation seeds."
        ),
    )
    common.add_arguments_later(p, _log_arguments)
    return p


def _log_arguments(p: argparse.ArgumentParser) -> None:
    from drive_il.envs import OBS_TYPES
    from drive_il.experts import DEFAULT_EXPERT

    p.add_argument(
        "--logger",
        type=logger_share,
        action="append",
        default=[],
        metavar="POLICY=SHARE",
        help=f"a logger ({common.POLICY_HELP}) and the share of episodes it drives, in (0, 1]; "
        "repeat for several (the shares sum to 1); replaces --expert/--temperature/--epsilon",
    )
    p.add_argument(
        "--record",
        action="append",
        default=[],
        metavar="POLICY",
        help="with --logger: also record this policy's distribution at every step without it "
        "driving (a target that needs the simulator, e.g. a planner); repeat for several",
    )
    p.add_argument("--expert", default=DEFAULT_EXPERT, help="expert name (experts/NAME.toml)")
    p.add_argument(
        "--temperature",
        type=common.nonneg_float,
        default=None,
        help="softmax temperature over Q, >= 0 (expert@T)",
    )
    p.add_argument(
        "--epsilon",
        type=unit_float,
        default=None,
        help="uniform share in [0, 1]: epsilon-greedy around the greedy expert, or with "
        "--temperature the softmax mixed with it (expert@T+eps=E)",
    )
    p.add_argument("--episodes", type=common.positive_int, default=100, help="number of episodes")
    p.add_argument(
        "--seed",
        type=common.integer,
        default=LOG_SEED_BASE,
        help=f"first seed (episode i uses seed + i), in [{LOG_SEED_BASE}, {LOG_SEED_END})",
    )
    common.add_preset_option(p)
    p.add_argument("--workers", type=common.workers, default=1, help="worker processes")
    p.add_argument("--obs-type", default="features", choices=OBS_TYPES, help="observation stored")
    p.add_argument("--out", required=True, help="dataset folder to write (Minari format)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing dataset")
    common.add_output_options(p)
    p.set_defaults(func=cmd_log)


# -- ope -----------------------------------------------------------------------------------------
def format_table(rows: list[dict[str, Any]]) -> str:
    """Plain-text table: policy, estimator, value [95% CI], ESS, ESS/n, max and mean weight."""
    head = (
        f"{'policy':<26}{'estimator':>10}{'value':>11}{'95% CI':>22}{'ESS':>9}{'ESS/n':>8}"
        f"{'max w':>8}{'mean w':>10}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        ci = f"[{r['ci_lo']:.3f}, {r['ci_hi']:.3f}]"
        lines.append(
            f"{str(r['policy'])[:25]:<26}{r['estimator']:>10}{r['value']:>11.3f}{ci:>22}"
            f"{r['ess']:>9.1f}{r['ess_over_n']:>8.3f}{r['max_weight']:>8.3f}"
            f"{r['mean_weight']:>10.3g}"
        )
    return "\n".join(lines)


def cmd_ope(args: argparse.Namespace) -> dict[str, Any]:
    from drive_il.policies import check_policy_spec

    # Every input first: the policies' specs and the dataset's presence, then its contents.
    for spec in args.policy:
        check_policy_spec(spec)
    if not Path(args.logged).exists():
        raise DriveILError(f"logged dataset not found: {args.logged}")

    from drive_il.checkpoints import plain
    from drive_il.data import load_dataset
    from drive_il.data.io import load_extras
    from drive_il.ope.loggers import LOGGER_FORMAT, logger_log_from, single_logger
    from drive_il.ope.logs import check_behavior
    from drive_il.ope.offline import ess_warning, logged_bounds
    from drive_il.policies import load_policy

    trajs, meta = load_dataset(args.logged)
    several = meta.get("loggers_format") == LOGGER_FORMAT
    if several:
        log = logger_log_from(trajs, meta, load_extras(args.logged))
        log.check()
    else:
        if args.weighting != "balance":
            raise DriveILError(
                f"{args.logged} was logged by one behavior; --weighting applies to logs of "
                "several loggers (drive-il log --logger)"
            )
        check_behavior(trajs)
        log = single_logger(trajs, str(meta.get("behavior", "behavior")))
    preset = args.preset or meta.get("preset")
    if not preset:
        raise DriveILError(f"{args.logged} does not record its preset; pass --preset")
    policies = [load_policy(spec) for spec in args.policy]
    t0 = time.perf_counter()
    dists = _target_dists(args, log, policies, preset, several)
    rows: list[dict[str, Any]] = []
    bounds: list[dict[str, Any]] = []
    warnings: list[str] = []
    for spec, d in zip(args.policy, dists):
        df = _estimates(args, log, d, spec, several)
        for rec in df.to_dict("records"):
            rows.append({"policy": spec, **plain(rec)})
        w = ess_warning(spec, df)
        if w:
            warnings.append(w)
        if args.model_k is not None:
            rows.append(_model_row(log, d, spec, args.model_k, args.gamma))
        if args.delta is not None:
            for b in logged_bounds(
                log, d, args.delta, target_spec=spec, weighting=args.weighting,
                n_bootstrap=max(args.n_bootstrap, 1000), seed=args.bootstrap_seed,
            ):  # fmt: skip
                bounds.append({"policy": spec, **plain(dataclasses.asdict(b))})
    wall = time.perf_counter() - t0
    table = format_table(rows)
    if bounds:
        table += "\n\n" + format_bounds(bounds)
    result: dict[str, Any] = {
        "logged": str(args.logged),
        "behavior": meta.get("behavior", meta.get("policy")),
        "preset": preset,
        "episodes": len(trajs),
        "gamma": args.gamma,
        "policies": list(args.policy),
        "estimators": list(args.estimators),
        "results": rows,
        "warnings": warnings,
        "table": table,
        "wall_time_s": wall,
    }
    if several:
        result["loggers"] = meta["loggers"]
        result["weighting"] = args.weighting
    if args.delta is not None:
        result["delta"] = args.delta
        result["bounds"] = bounds
    if args.json:  # stdout is the one JSON object; the warnings also go to stderr
        for w in warnings:
            print(f"drive-il: {w}", file=sys.stderr)
    else:
        print(table)
        for w in warnings:
            print(w)
        drop = ("results", "table", "warnings", "bounds")
        result = {k: v for k, v in result.items() if k not in drop}
    return result


def _target_dists(
    args: argparse.Namespace, log: Any, policies: list[Any], preset: str, several: bool
) -> list[list[Any]]:
    """The targets' distributions at the logged states: merged over equivalent actions for a
    log of one behavior (as before), raw for a log of several loggers (evaluate_logged takes
    class ratios itself)."""
    if several:
        from drive_il.ope.loggers import target_dists_on_log

        return target_dists_on_log(
            log, args.policy, policies, preset=preset, workers=args.workers,
            progress=not args.quiet,
        )  # fmt: skip
    from drive_il.ope.targets import target_probs_many

    return target_probs_many(
        policies, log.trajectories, preset=preset, workers=args.workers, progress=not args.quiet
    )


def _estimates(args: argparse.Namespace, log: Any, dists: Any, spec: str, several: bool) -> Any:
    from drive_il.ope.estimators import CoverageError
    from drive_il.ope.offline import evaluate_logged, evaluate_offline

    options: dict[str, Any] = {
        "estimators": args.estimators,
        "gamma": args.gamma,
        "on_uncovered": "report" if args.allow_uncovered else "raise",
        "fqe_features": args.fqe_features,
        "n_bootstrap": args.n_bootstrap,
        "seed": args.bootstrap_seed,
    }
    try:
        if several:
            return evaluate_logged(log, dists, weighting=args.weighting, **options)
        return evaluate_offline(log.trajectories, dists, **options)
    except CoverageError as e:  # the command line's remedy is a flag, not a keyword
        raise DriveILError(
            f"policy {spec}: {e.problem}; pass --allow-uncovered to estimate anyway and "
            "report the uncovered target mass"
        ) from None


def _model_row(log: Any, dists: Any, spec: str, k: int, gamma: float) -> dict[str, Any]:
    """The model-based estimate (:func:`drive_il.ope.model_based.knn_model_value`) as a row
    of the table; the weight columns do not apply (nan)."""
    from drive_il.ope.model_based import knn_model_value
    from drive_il.ope.offline import COLUMNS

    trajs = log.trajectories
    value = knn_model_value(
        [tr.obs[:-1] for tr in trajs], [tr.acts for tr in trajs], [tr.rews for tr in trajs],
        dists, classes=log.action_classes, k=k, gamma=gamma,
    )  # fmt: skip
    row: dict[str, Any] = {c: float("nan") for c in COLUMNS}
    row.update(estimator="model", value=value, n=len(trajs))
    return {"policy": spec, **row}


def format_bounds(rows: list[dict[str, Any]]) -> str:
    """Plain-text table of the lower bounds: policy, bound, delta, lower, threshold."""
    head = f"{'policy':<26}{'bound':>11}{'delta':>8}{'lower':>11}{'c or b':>11}"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{str(r['policy'])[:25]:<26}{r['name']:>11}{r['delta']:>8.3g}{r['lower']:>11.3f}"
            f"{r['threshold']:>11.4g}"
        )
    return "\n".join(lines)


def add_ope_parser(subparsers: Any) -> argparse.ArgumentParser:
    """``drive-il ope``: off-policy estimates of target policies from logged behavior data."""
    p = subparsers.add_parser(
        "ope",
        help="estimate policies' values from logged behavior data (off-policy evaluation)",
        description=(
            "Importance-sampling and doubly robust estimates, with 95% bootstrap intervals and "
            "the effective sample size, of each --policy from a dataset written by 'drive-il "
            "log'. Planner targets are queried by re-simulating the logged episodes."
        ),
    )
    common.add_arguments_later(p, _ope_arguments)
    return p


def _ope_arguments(p: argparse.ArgumentParser) -> None:
    from drive_il.ope.estimators import ESTIMATORS
    from drive_il.ope.fqe_features import FQE_FEATURES
    from drive_il.ope.mixture import WEIGHTINGS

    p.add_argument("--logged", required=True, help="dataset folder written by 'drive-il log'")
    p.add_argument(
        "--policy",
        required=True,
        action="append",
        metavar="POLICY",
        help=f"{common.POLICY_HELP}; repeat for several",
    )
    p.add_argument(
        "--estimators",
        type=estimator_names,
        default=",".join(ESTIMATORS),
        help=f"comma-separated, from {','.join(ESTIMATORS)} (default: all)",
    )
    p.add_argument("--gamma", type=unit_float, default=1.0, help="discount in [0, 1]")
    p.add_argument(
        "--fqe-features",
        default="state",
        choices=tuple(FQE_FEATURES),
        help="FQE model of dr/wdr: per-action weights on the logged observation (state) or "
        "shared weights on per-action features (action: the lane and speed each action leads "
        "into)",
    )
    p.add_argument(
        "--weighting",
        default="balance",
        choices=WEIGHTINGS,
        help="a log of several loggers: the balance heuristic (the share-weighted mixture of "
        "every logger's probability of each episode), each episode by its own logger, or the "
        "balance heuristic with every logger's density ratio as a control variate (its lower "
        "bounds are the balance heuristic's)",
    )
    p.add_argument(
        "--model-k",
        type=common.positive_int,
        default=None,
        help="also give the model-based estimate: a K-nearest-neighbour model of the logged "
        "dynamics solved under the target (drive_il.ope.model_based)",
    )
    p.add_argument(
        "--delta",
        type=open_unit_float,
        default=None,
        help="also give the high-confidence lower bounds (thomas, bernstein, t, bootstrap) "
        "that hold with probability 1 - delta, delta in (0, 1)",
    )
    common.add_preset_option(p, default=None)
    p.add_argument("--workers", type=common.workers, default=1, help="re-simulation processes")
    p.add_argument(
        "--n-bootstrap",
        type=common.positive_int,
        default=200,
        help="bootstrap resamples for the 95%% CI (>= 1)",
    )
    p.add_argument(
        "--bootstrap-seed", type=common.nonneg_int, default=0, help="seed of the bootstrap (>= 0)"
    )
    p.add_argument(
        "--allow-uncovered",
        action="store_true",
        help="estimate even where the target uses actions the behavior never takes (biased)",
    )
    common.add_output_options(p)
    p.set_defaults(func=cmd_ope)


__all__ = [
    "add_log_parser",
    "add_ope_parser",
    "cmd_log",
    "cmd_ope",
    "estimator_names",
    "format_bounds",
    "format_table",
    "logger_share",
    "open_unit_float",
    "unit_float",
]
