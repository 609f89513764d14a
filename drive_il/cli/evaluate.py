"""``drive-il eval`` and ``drive-il video``: a policy on held-out seeds, as numbers or a video."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from drive_il.cli import common


def add_parser(sub: Any) -> None:
    from drive_il.envs import OBS_TYPES
    from drive_il.seeds import EVAL_SEED_BASE, EVALUATION, HOLDOUT, VALIDATION

    bands = "; ".join(map(str, (VALIDATION, EVALUATION, HOLDOUT)))
    p = sub.add_parser(
        "eval",
        help="evaluate a policy on held-out seeds",
        description=f"Roll POLICY out on seeds SEED .. SEED+N-1, all in one of: {bands}.",
    )
    p.add_argument("policy", metavar="POLICY", help=common.POLICY_HELP)
    common.add_preset_option(p)
    p.add_argument("--episodes", type=common.positive_int, default=10, help="number of episodes")
    p.add_argument(
        "--seed", type=common.integer, default=EVAL_SEED_BASE, help="first seed; episode i: seed+i"
    )
    p.add_argument("--workers", type=common.workers, default=1, help="worker processes")
    p.add_argument(
        "--obs-type",
        default="features",
        choices=OBS_TYPES,
        help="observation fed to the policy (a saved model uses its own)",
    )
    p.add_argument("--csv", default=None, help="also write one row per episode to this CSV")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --csv file")
    common.add_output_options(p)
    p.set_defaults(func=run_eval)

    p = sub.add_parser("video", help="render a browser-playable video of one episode")
    p.add_argument("policy", metavar="POLICY", help=common.POLICY_HELP)
    p.add_argument("--out", required=True, help="output .mp4 (H.264) or .webm (VP9)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing video")
    common.add_preset_option(p)
    p.add_argument("--seed", type=common.integer, default=EVAL_SEED_BASE, help="episode seed")
    p.add_argument("--max-steps", type=common.positive_int, default=None, help="stop early")
    common.add_output_options(p)
    p.set_defaults(func=run_video)


def run_eval(args: argparse.Namespace) -> dict[str, Any]:
    from drive_il.policies import check_policy_spec, load_policy
    from drive_il.seeds import eval_seeds

    check_policy_spec(args.policy)
    eval_seeds(args.episodes, args.seed)
    csv = None
    if args.csv:
        csv = common.check_output(args.csv, overwrite=args.overwrite)
        common.check_suffix(csv, (".csv",), "--csv")
    policy = load_policy(args.policy)

    from drive_il.eval import evaluate, summarize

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
    if csv is not None:
        common.write_text_atomic(csv, df.to_csv(index=False))
        out["csv"] = str(csv)
    return out


def run_video(args: argparse.Namespace) -> dict[str, Any]:
    from drive_il.policies import check_policy_spec, load_policy
    from drive_il.seeds import eval_seeds
    from drive_il.video import SUFFIXES

    check_policy_spec(args.policy)
    eval_seeds(1, args.seed)
    out = common.check_output(args.out, overwrite=args.overwrite)
    common.check_suffix(Path(out), SUFFIXES, "video")
    policy = load_policy(args.policy)

    from drive_il.video import render_policy_video

    return render_policy_video(
        policy,
        out,
        args.preset,
        seed=args.seed,
        obs_type=getattr(policy, "obs_type", "features"),
        max_steps=args.max_steps,
    )
