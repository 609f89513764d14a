"""``drive-il log`` and ``drive-il ope``: log noisy-expert behavior data, estimate policies on it.

::

    drive-il log --expert fast --temperature 0.05 --episodes 200 --preset fast --out data/log-T05
    drive-il ope --logged data/log-T05 --policy expert:fast --policy random --json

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
import sys
import time
from pathlib import Path
from typing import Any

from drive_il.cli import common
from drive_il.envs import OBS_TYPES
from drive_il.errors import DriveILError
from drive_il.experts import DEFAULT_EXPERT
from drive_il.ope.estimators import ESTIMATORS, CoverageError
from drive_il.ope.fqe_features import FQE_FEATURES
from drive_il.ope.offline import parse_estimators
from drive_il.seeds import LOG_SEED_BASE, LOG_SEED_END


# -- option types --------------------------------------------------------------------------------
def unit_float(text: str) -> float:
    """A finite number in [0, 1]."""
    x = common.finite_float(text)
    if not 0.0 <= x <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {text!r}")
    return x


def estimator_names(text: str) -> tuple[str, ...]:
    """Comma-separated estimator names (:data:`drive_il.ope.estimators.ESTIMATORS`)."""
    try:
        return parse_estimators(text)
    except DriveILError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


# -- log -----------------------------------------------------------------------------------------
def cmd_log(args: argparse.Namespace) -> dict[str, Any]:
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
        "preset": args.preset,
        "obs_type": args.obs_type,
        "seeds": seeds,
        "seed_range": [LOG_SEED_BASE, LOG_SEED_END],
        "workers": args.workers,
        "wall_time_s": wall,
    }
    path = save_dataset(out, trajs, meta, overwrite=args.overwrite)
    rets = [t.ret for t in trajs]
    return {
        "out": str(path),
        "behavior": spec,
        "preset": args.preset,
        "episodes": len(trajs),
        "steps": int(sum(len(t) for t in trajs)),
        "first_seed": seeds[0],
        "mean_return": sum(rets) / len(rets),
        "crash_rate": sum(t.crashed for t in trajs) / len(trajs),
        "wall_time_s": wall,
    }


def add_log_parser(subparsers: Any) -> argparse.ArgumentParser:
    """``drive-il log``: record noisy-expert behavior data with its full action distributions."""
    p = subparsers.add_parser(
        "log",
        help="log noisy-expert behavior data for off-policy evaluation",
        description=(
            "Roll out the expert with softmax (--temperature), epsilon-greedy (--epsilon) or "
            "both (softmax mixed with a uniform share) noise and save every step's full "
            "behavior distribution. Seeds lie in the logging "
            f"range [{LOG_SEED_BASE}, {LOG_SEED_END}), apart from training and evaluation seeds."
        ),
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
    return p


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
    from drive_il.ope.logs import check_behavior
    from drive_il.ope.offline import ess_warning, evaluate_offline
    from drive_il.ope.targets import target_probs_many
    from drive_il.policies import load_policy

    trajs, meta = load_dataset(args.logged)
    check_behavior(trajs)
    preset = args.preset or meta.get("preset")
    if not preset:
        raise DriveILError(f"{args.logged} does not record its preset; pass --preset")
    policies = [load_policy(spec) for spec in args.policy]
    t0 = time.perf_counter()
    dists = target_probs_many(
        policies, trajs, preset=preset, workers=args.workers, progress=not args.quiet
    )
    rows: list[dict[str, Any]] = []
    warnings: list[str] = []
    for spec, d in zip(args.policy, dists):
        try:
            df = evaluate_offline(
                trajs,
                d,
                estimators=args.estimators,
                gamma=args.gamma,
                on_uncovered="report" if args.allow_uncovered else "raise",
                fqe_features=args.fqe_features,
                n_bootstrap=args.n_bootstrap,
                seed=args.bootstrap_seed,
            )
        except CoverageError as e:  # the command line's remedy is a flag, not a keyword
            raise DriveILError(
                f"policy {spec}: {e.problem}; pass --allow-uncovered to estimate anyway and "
                "report the uncovered target mass"
            ) from None
        for rec in df.to_dict("records"):
            rows.append({"policy": spec, **plain(rec)})
        w = ess_warning(spec, df)
        if w:
            warnings.append(w)
    wall = time.perf_counter() - t0
    table = format_table(rows)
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
    if args.json:  # stdout is the one JSON object; the warnings also go to stderr
        for w in warnings:
            print(f"drive-il: {w}", file=sys.stderr)
    else:
        print(table)
        for w in warnings:
            print(w)
        result = {k: v for k, v in result.items() if k not in ("results", "table", "warnings")}
    return result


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
    return p


__all__ = [
    "add_log_parser",
    "add_ope_parser",
    "cmd_log",
    "cmd_ope",
    "estimator_names",
    "format_table",
    "unit_float",
]
