"""``drive-il`` command line: collect | eval | video (and the commands later issues add).

Bad input (unknown expert or preset, missing or corrupt file, ...) prints one line
``drive-il: error: ...`` on stderr and exits with code 2, without a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from drive_il.envs import OBS_TYPES, PRESETS
from drive_il.errors import DriveILError

EXIT_USAGE = 2

POLICY_HELP = "random | expert:NAME[@T] | model path | greedy:POLICY"


def _common_rollout(p: argparse.ArgumentParser, *, seed_default: int | None) -> None:
    p.add_argument("--preset", default="fast", help=f"environment preset: {', '.join(PRESETS)}")
    p.add_argument("--episodes", type=int, default=10, help="number of episodes")
    p.add_argument(
        "--seed",
        type=int,
        default=seed_default,
        help="first seed; episode i uses seed + i",
    )
    p.add_argument("--workers", type=int, default=1, help="worker processes")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def comma_names(text: str) -> tuple[str, ...]:
    """A comma-separated list of names (empty items dropped)."""
    return tuple(x.strip() for x in text.split(",") if x.strip())


def comma_ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in comma_names(text))
    except ValueError:
        msg = f"not a comma-separated list of integers: {text!r}"
        raise argparse.ArgumentTypeError(msg) from None


def _positive(name: str, value: int) -> None:
    if value < 1:
        raise DriveILError(f"{name} must be >= 1, got {value}")


# -- collect -------------------------------------------------------------------------------------
def cmd_collect(args: argparse.Namespace) -> dict[str, Any]:
    from drive_il.data import save_dataset
    from drive_il.data.rollout import collect
    from drive_il.envs import get_preset
    from drive_il.experts import load_expert
    from drive_il.seeds import EVAL_SEED_BASE

    _positive("--episodes", args.episodes)
    get_preset(args.preset)
    expert = load_expert(args.expert, temperature=args.temperature)
    seeds = list(range(args.seed, args.seed + args.episodes))
    if seeds[-1] >= EVAL_SEED_BASE:
        raise DriveILError(
            f"demonstration seeds must stay below {EVAL_SEED_BASE} (the evaluation range)"
        )
    if Path(args.out).exists() and not args.overwrite:
        raise DriveILError(f"{args.out} exists; pass --overwrite to replace it")
    t0 = time.perf_counter()
    eps = collect(
        expert,
        args.preset,
        seeds,
        obs_type=args.obs_type,
        workers=args.workers,
        progress=not args.quiet,
        desc=f"collect {expert.name}",
    )
    wall = time.perf_counter() - t0
    meta = {
        "expert": args.expert,
        "policy": expert.name,
        "temperature": args.temperature,
        "preset": args.preset,
        "obs_type": args.obs_type,
        "seeds": seeds,
        "workers": args.workers,
        "wall_time_s": wall,
    }
    path = save_dataset(args.out, [e.trajectory for e in eps], meta, overwrite=args.overwrite)
    rets = [e.stats["return"] for e in eps]
    crashes = sum(bool(e.stats["crashed"]) for e in eps)
    return {
        "out": str(path),
        "episodes": len(eps),
        "steps": int(sum(e.stats["length"] for e in eps)),
        "mean_return": sum(rets) / len(rets),
        "crash_rate": crashes / len(eps),
        "wall_time_s": wall,
    }


# -- eval ----------------------------------------------------------------------------------------
def cmd_eval(args: argparse.Namespace) -> dict[str, Any]:
    from drive_il.envs import get_preset
    from drive_il.eval import evaluate, summarize
    from drive_il.policies import load_policy

    _positive("--episodes", args.episodes)
    get_preset(args.preset)
    policy = load_policy(args.policy)
    obs_type = getattr(policy, "obs_type", args.obs_type)
    t0 = time.perf_counter()
    df = evaluate(
        policy,
        args.preset,
        args.episodes,
        args.seed,
        obs_type=obs_type,
        workers=args.workers,
        progress=not args.quiet,
    )
    wall = time.perf_counter() - t0
    s = summarize(df).iloc[0].to_dict()
    out = {
        "policy": policy.name,
        "preset": args.preset,
        "episodes": int(s["episodes"]),
        "first_seed": args.seed,
        "return": s["return"],
        "return_ci": [s["return_lo"], s["return_hi"]],
        "crash_rate": s["crashed"],
        "crash_rate_ci": [s["crashed_lo"], s["crashed_hi"]],
        "mean_speed": s["mean_speed"],
        "lane_changes": s["lane_changes"],
        "right_lane_share": s["right_lane_share"],
        "distance": s["distance"],
        "wall_time_s": wall,
    }
    timings = getattr(policy, "timings", None)
    if timings is not None and timings.decisions > 0 and args.workers <= 1:
        out["vi_ms"] = 1000 * timings.vi / timings.decisions
        out["lookahead_ms"] = 1000 * timings.lookahead / timings.decisions
    if args.csv:
        df.to_csv(args.csv, index=False)
        out["csv"] = args.csv
    return out


# -- video ---------------------------------------------------------------------------------------
def cmd_video(args: argparse.Namespace) -> dict[str, Any]:
    from drive_il.envs import get_preset
    from drive_il.policies import load_policy
    from drive_il.video import render_policy_video

    get_preset(args.preset)
    policy = load_policy(args.policy)
    obs_type = getattr(policy, "obs_type", "features")
    return render_policy_video(
        policy,
        args.out,
        args.preset,
        seed=args.seed,
        obs_type=obs_type,
        max_steps=args.max_steps,
    )


# -- bench ---------------------------------------------------------------------------------------
def _show(v: Any) -> str:
    return ",".join(map(str, v)) if isinstance(v, tuple) else str(v)


def cmd_bench(args: argparse.Namespace) -> dict[str, Any]:
    from drive_il.bench.report import write_report
    from drive_il.bench.runner import run_sweep
    from drive_il.bench.sweeps import OVERRIDABLE, skipped_learners, sweep_preset, sweep_runs

    overrides = {k: getattr(args, k) for k in OVERRIDABLE if getattr(args, k) is not None}
    sw = sweep_preset(args.preset, overrides)
    specs = sweep_runs(sw)
    _positive("--workers", args.workers)
    out = args.out or f"reports/{args.preset}"
    label = args.preset
    if overrides:
        label += " (" + "; ".join(f"{k}={_show(v)}" for k, v in overrides.items()) + ")"
    t0 = time.perf_counter()
    rows = run_sweep(specs, out, backend=args.backend, workers=args.workers, quiet=args.quiet)
    wall = time.perf_counter() - t0
    notes = [
        f"learners not in this version (left out): {', '.join(s)}"
        for s in [skipped_learners(sw)]
        if s
    ]
    summary = write_report(
        rows,
        out,
        sweep=label,
        wall=wall,
        videos=not args.no_videos,
        video_preset=sw.eval_presets[0],
        notes=notes,
    )
    summary["wall_time_s"] = wall
    if not args.json:
        summary = {k: v for k, v in summary.items() if k != "main_table"}
        summary["summary"] = str(Path(out) / "summary.md")
    return summary


# -- parser --------------------------------------------------------------------------------------
Command = Callable[[argparse.Namespace], dict[str, Any]]


def build_parser() -> argparse.ArgumentParser:
    from drive_il.seeds import EVAL_SEED_BASE

    parser = argparse.ArgumentParser(
        prog="drive-il", description="Autonomous-driving imitation benchmark on highway-env."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("collect", help="record expert demonstrations to a dataset")
    p.add_argument("--expert", default="fast", help="expert name (experts/NAME.toml)")
    _common_rollout(p, seed_default=0)
    p.add_argument("--obs-type", default="features", choices=OBS_TYPES, help="observation stored")
    p.add_argument(
        "--temperature", type=float, default=0.0, help="0: greedy expert; > 0: softmax over Q"
    )
    p.add_argument("--out", required=True, help="dataset directory (Minari format)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing dataset")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_collect)

    p = sub.add_parser("eval", help="evaluate a policy on held-out seeds")
    p.add_argument("policy", metavar="POLICY", help=POLICY_HELP)
    _common_rollout(p, seed_default=EVAL_SEED_BASE)
    p.add_argument("--obs-type", default="features", choices=OBS_TYPES)
    p.add_argument("--csv", default=None, help="also write one row per episode to this CSV")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("video", help="render a browser-playable video of one episode")
    p.add_argument("policy", metavar="POLICY", help=POLICY_HELP)
    p.add_argument("--out", required=True, help="output .mp4 (H.264) or .webm (VP9)")
    p.add_argument("--preset", default="fast")
    p.add_argument("--seed", type=int, default=EVAL_SEED_BASE)
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_video)
    from drive_il.algos.train_cli import add_train_parser
    from drive_il.ope.cli import add_log_parser, add_ope_parser

    add_train_parser(sub)
    add_log_parser(sub)
    add_ope_parser(sub)

    p = sub.add_parser("bench", help="run a benchmark sweep and write its report")
    p.add_argument("--preset", default="smoke", help="smoke | quick | full")
    p.add_argument("--backend", default="local", help="local (process pool) | ray")
    p.add_argument("--workers", type=int, default=2, help="parallel runs")
    p.add_argument("--out", default=None, help="report folder (default reports/PRESET)")
    p.add_argument("--no-videos", action="store_true", help="skip the videos")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    g = p.add_argument_group("sweep overrides (default: the preset's)")
    g.add_argument("--learners", type=comma_names, default=None, help="comma-separated learners")
    g.add_argument(
        "--budgets", type=comma_ints, default=None, help="demonstration budgets, e.g. 1,5,50"
    )
    g.add_argument("--seeds", type=comma_ints, default=None, help="training seeds, e.g. 0,1,2")
    g.add_argument(
        "--styles",
        type=comma_names,
        default=None,
        help="reference expert styles (the demonstrator always runs: it normalizes scores)",
    )
    g.add_argument(
        "--expert",
        default=None,
        help="the demonstrator: demonstrations, DAgger labels, OPE behavior and the normalizing "
        "reference (default: fast)",
    )
    g.add_argument("--eval-episodes", type=int, default=None, help="evaluation episodes per run")
    p.set_defaults(func=cmd_bench)
    return parser


def _print(result: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(result, default=float))
        return
    for k, v in result.items():
        if isinstance(v, float):
            v = f"{v:.4g}"
        elif isinstance(v, list) and v and isinstance(v[0], float):
            v = "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
        print(f"{k:>18}: {v}")


def exit_code(run: Callable[[], int | None], prog: str = "drive-il") -> int:
    """``run()``'s exit code; bad input (:class:`DriveILError`) is one line on stderr and code 2,
    Ctrl-C one line and code 130. The scripts under ``scripts/`` end with
    ``sys.exit(exit_code(main, "NAME"))``. The git commit is read first (:func:`git_commit`),
    so what a run reports is the code it started with."""
    from drive_il.data.io import git_commit

    git_commit()
    try:
        return run() or 0
    except DriveILError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    def run() -> int:
        _print(args.func(args), getattr(args, "json", False))
        return 0

    return exit_code(run)


if __name__ == "__main__":
    sys.exit(main())
