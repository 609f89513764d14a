"""BC training time: drive-il's BC against imitation's ``bc.BC`` on the same demonstrations.

    python scripts/bench_bc_speed.py --experts fast,cautious --budgets 1,2,5,10,25,50 \
        --seeds 0,1,2 --cache CACHE --out reports/bc-speed

For every (expert, training seed, budget) both learners train on exactly the demonstrations a
``drive-il bench`` run uses (``drive_il.bench.algos.load_demos``: nested prefixes of the seed's
demonstration seeds, read from ``CACHE/cache`` when a bench wrote them there, else collected and
cached). Each learner's wall time is the one the bench records (``train_time_s``), in one
process on one torch thread (as the bench's workers run), after a warm-up training so that
neither pays torch's first-call costs. The order of the two alternates between runs.

Writes ``bc_speed.csv`` (one row per training) and ``summary.md``: per expert and budget the
median over seeds of imitation's time divided by ours, and over all the runs of a budget the
ratio of the summed times. No rollout or evaluation: quality is measured by ``drive-il bench``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from drive_il.cli import comma_ints, comma_names, exit_code
from drive_il.errors import DriveILError
from drive_il.types import Trajectory


def parse_ints(text: str, what: str, minimum: int) -> list[int]:
    """``--what``'s integers (drive-il's own list parser), each >= ``minimum``; a one-line error
    when malformed or out of range."""
    try:
        out = list(comma_ints(text))
    except argparse.ArgumentTypeError as e:
        raise DriveILError(f"--{what}: {e}") from None
    if not out or min(out) < minimum:
        raise DriveILError(f"--{what} needs one or more integers >= {minimum}, got {text!r}")
    return out


LEARNERS = ("bc", "imitation-bc")


def train_history(learner: str, demos: Sequence[Trajectory], seed: int) -> dict[str, Any]:
    """Train ``learner`` with its default config on ``demos``; its history (with wall_time_s)."""
    from drive_il.algos.base import Demos
    from drive_il.algos.registry import get

    entry = get(learner)
    res = entry.load().train(entry.default_config(), Demos(tuple(demos)), seed=seed)
    return {"wall_time_s": res.train_time_s, "epochs": res.stats["epochs"]}


def time_runs(
    experts: list[str], budgets: list[int], seeds: list[int], preset: str, cache: Path
) -> pd.DataFrame:
    import torch

    from drive_il.bench.runs import load_demos
    from drive_il.bench.store import RunContext

    torch.set_num_threads(1)
    ctx = RunContext(out=str(cache))
    warm = load_demos(ctx, experts[0], preset, "features", seeds[0], min(budgets))
    for name in LEARNERS:
        train_history(name, warm, 0)
    rows = []
    for expert in experts:
        for seed in seeds:
            demos = load_demos(ctx, expert, preset, "features", seed, max(budgets))
            for k, budget in enumerate(budgets):
                part = demos[:budget]
                order = LEARNERS if k % 2 == 0 else LEARNERS[::-1]
                row: dict[str, float | int | str] = {
                    "expert": expert,
                    "seed": seed,
                    "budget": budget,
                    "samples": sum(len(t) for t in part),
                }
                for name in order:
                    hist = train_history(name, part, seed)
                    row[f"{name}_s"] = float(hist["wall_time_s"])
                    row[f"{name}_epochs"] = int(hist["epochs"])
                rows.append(row)
                print(
                    f"{expert} seed {seed} budget {budget}: ours {row['bc_s']:.2f} s "
                    f"({row['bc_epochs']} epochs), imitation {row['imitation-bc_s']:.2f} s",
                    flush=True,
                )
    df = pd.DataFrame(rows)
    df["ratio"] = df["imitation-bc_s"] / df["bc_s"]
    return df


def summarize(df: pd.DataFrame) -> pd.DataFrame:
    """Per expert and budget: median per-seed ratio, and the ratio of summed times."""
    g = df.groupby(["expert", "budget"], sort=False)
    out = g.agg(
        seeds=("seed", "nunique"),
        bc_s=("bc_s", "mean"),
        imitation_s=("imitation-bc_s", "mean"),
        bc_epochs=("bc_epochs", "mean"),
        median_ratio=("ratio", "median"),
        min_ratio=("ratio", "min"),
    ).reset_index()
    out["ratio_of_sums"] = out["imitation_s"] / out["bc_s"]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--experts", default="fast", help="comma-separated expert styles")
    ap.add_argument("--budgets", default="1,2,5,10,25,50", help="demonstrations per training")
    ap.add_argument("--seeds", default="0,1,2", help="training seeds")
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--cache", default=None, help="folder holding cache/demos-* (default: OUT)")
    ap.add_argument("--out", default="reports/bc-speed")
    args = ap.parse_args(argv)
    from drive_il.experts import load_expert

    experts = list(comma_names(args.experts))
    for e in experts:
        load_expert(e)  # an unknown style fails here, before any work
    budgets = parse_ints(args.budgets, "budgets", minimum=1)
    seeds = parse_ints(args.seeds, "seeds", minimum=0)
    out = Path(args.out)
    t0 = time.perf_counter()
    df = time_runs(experts, budgets, seeds, args.preset, Path(args.cache or out))
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "bc_speed.csv", index=False)
    summ = summarize(df)
    cmd = "python scripts/bench_bc_speed.py " + " ".join(argv if argv is not None else sys.argv[1:])
    text = "\n".join(
        [
            "# BC training time: drive-il vs imitation",
            "",
            f"`{cmd}` ({time.perf_counter() - t0:.0f} s). Same demonstrations for both (the "
            "bench's), one torch thread, after a warm-up; ratio = imitation's wall time / ours.",
            "",
            summ.to_markdown(index=False, floatfmt=".2f"),
            "",
        ]
    )
    from drive_il.bench.report import write_summary

    write_summary(out, text, {"command": cmd})
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(exit_code(main, "bench_bc_speed"))
