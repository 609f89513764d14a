"""``drive-il collect``: record expert demonstrations to a dataset."""

from __future__ import annotations

import argparse
import time
from typing import Any

from drive_il.cli import common
from drive_il.errors import DriveILError


def add_parser(sub: Any) -> None:
    from drive_il.seeds import TRAINING

    p = sub.add_parser(
        "collect",
        help="record expert demonstrations to a dataset",
        description=f"Roll the expert out on episode seeds SEED .. SEED+N-1 ({TRAINING}) and "
        "save the trajectories (Minari format).",
    )
    common.add_arguments_later(p, _arguments)


def _arguments(p: argparse.ArgumentParser) -> None:
    from drive_il.envs import OBS_TYPES
    from drive_il.experts import DEFAULT_EXPERT

    p.add_argument(
        "--expert",
        default=DEFAULT_EXPERT,
        help="expert name (experts/NAME.toml), or a ladder of suboptimal demonstrators "
        "(experts/ladder-NAME.toml: demonstration i from rung i mod K)",
    )
    common.add_preset_option(p)
    p.add_argument("--episodes", type=common.positive_int, default=10, help="number of episodes")
    p.add_argument(
        "--seed", type=common.nonneg_int, default=0, help="first seed; episode i uses seed + i"
    )
    p.add_argument("--workers", type=common.workers, default=1, help="worker processes")
    p.add_argument("--obs-type", default="features", choices=OBS_TYPES, help="observation stored")
    p.add_argument(
        "--temperature",
        type=common.nonneg_float,
        default=0.0,
        help="0: greedy expert; > 0: softmax over Q",
    )
    p.add_argument("--out", required=True, help="dataset folder to write (Minari format)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing dataset")
    common.add_output_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> dict[str, Any]:
    from drive_il.experts import load_spec
    from drive_il.ladder import is_ladder, load_ladder
    from drive_il.seeds import ROLLOUTS, TRAINING, VALIDATION, SeedBand, seed_range

    # Every input first: nothing is rolled out before they all pass.
    ladder = None
    bands: tuple[SeedBand, ...] = (TRAINING, ROLLOUTS)
    if is_ladder(args.expert):
        ladder = load_ladder(args.expert)
        if args.temperature:
            raise DriveILError("--temperature applies to an expert, not to a ladder")
        bands = (TRAINING, VALIDATION, ROLLOUTS)  # a ladder's spread is checked on validation
    else:
        load_spec(args.expert)
    seeds = seed_range(args.seed, args.episodes, bands, "demonstration")
    out = common.check_dataset_output(args.out, overwrite=args.overwrite)

    from drive_il.data import save_dataset
    from drive_il.data.rollout import collect
    from drive_il.experts import load_expert
    from drive_il.ladder import collect_ladder, ladder_rows

    t0 = time.perf_counter()
    run = {"obs_type": args.obs_type, "workers": args.workers, "progress": not args.quiet}
    rows = None
    if ladder is None:
        expert = load_expert(args.expert, temperature=args.temperature)
        eps = collect(expert, args.preset, seeds, desc=f"collect {expert.name}", **run)
        policy, extra = expert.name, {"temperature": args.temperature}
    else:
        demos = collect_ladder(ladder, args.preset, seeds, **run)
        eps, policy = [e.episode for e in demos], f"ladder:{ladder.name}"
        rows = ladder_rows(ladder, demos)
        extra = {"rungs": [r["rung"] for r in rows]}
    wall = time.perf_counter() - t0
    meta = {
        "expert": args.expert,
        "policy": policy,
        **extra,
        "preset": args.preset,
        "obs_type": args.obs_type,
        "seeds": seeds,
        "workers": args.workers,
        "wall_time_s": wall,
    }
    path = save_dataset(out, [e.trajectory for e in eps], meta, overwrite=args.overwrite)
    rets = [e.stats["return"] for e in eps]
    crashes = sum(bool(e.stats["crashed"]) for e in eps)
    result = {
        "out": str(path),
        "episodes": len(eps),
        "steps": int(sum(e.stats["length"] for e in eps)),
        "mean_return": sum(rets) / len(rets),
        "crash_rate": crashes / len(eps),
        "wall_time_s": wall,
    }
    if rows is not None:  # a ladder: each demonstration's rung and true return
        result.update(best_return=max(rets), demonstrations=rows)
    return result
