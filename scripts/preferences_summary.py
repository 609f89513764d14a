"""Preference learning's score against the queries asked, active against random selection.

Reads the ``results.json`` that ``scripts/ranking_bench.py --learner preferences
--round-episodes N`` wrote for each selection (every round's reward scored on the evaluation
seeds), and prints, per training seed, the first budget at which the policy reaches a target
score (default 0.9 normalized), with a figure of the score against the queries.

    python scripts/preferences_summary.py --run disagreement=DIR_A --run random=DIR_B \\
        --out reports/ranking/preferences

Writes OUT/summary.md and OUT/score-vs-queries.png.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np


def first_reaching(rounds: list[dict[str, Any]], target: float) -> int | None:
    """The smallest number of queries whose round scores at least ``target``, or None."""
    return next((int(r["queries"]) for r in rounds if r["normalized"] >= target), None)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", action="append", required=True, metavar="NAME=DIR")
    ap.add_argument("--target", type=float, default=0.9)
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    from drive_il.bench.figures import pyplot, save_figure

    runs = {n: json.loads((Path(d) / "results.json").read_text()) for n, d in (
        r.split("=", 1) for r in a.run)}  # fmt: skip
    lines = [
        f"First budget (queries) at which a round's reward reaches {a.target} normalized "
        "(each round scored on the same evaluation episodes; '>' = never within the budget).",
        "",
        "| selection | seed | " + " | ".join(
            f"q={r['queries']}" for r in next(iter(runs.values()))["rows"][0]["rounds"])
        + " | final crash | first reaching |",
    ]  # fmt: skip
    lines.append("|---" * (len(lines[-1].split("|")) - 2) + "|")
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.6, 4))
    for (name, res), color in zip(runs.items(), ("tab:red", "tab:blue", "tab:green"), strict=False):
        curves, firsts = [], []
        budget = max(r["queries"] for r in res["rows"][0]["rounds"])
        for row in res["rows"]:
            q = [r["queries"] for r in row["rounds"]]
            y = [r["normalized"] for r in row["rounds"]]
            curves.append(y)
            first = first_reaching(row["rounds"], a.target)
            firsts.append(first)
            ax.plot(q, y, color=color, alpha=0.25, lw=1)
            lines.append(
                f"| {name} | {row['seed']} | " + " | ".join(f"{v:.3f}" for v in y)
                + f" | {row['crash_rate']:.0%} | {first if first else f'>{budget}'} |"
            )  # fmt: skip
        mean = np.mean(curves, 0)
        ax.plot(q, mean, color=color, lw=2.2, marker="o", label=f"{name} (mean of {len(curves)})")
        reached = [f for f in firsts if f is not None]
        lines.append(
            f"| {name} | mean | " + " | ".join(f"{v:.3f}" for v in mean)
            + f" | {np.mean([r['crash_rate'] for r in res['rows']]):.1%} | "
            f"{len(reached)} of {len(firsts)} seeds reach it"
            + (f", median {int(np.median(reached))}" if reached else "") + " |"
        )  # fmt: skip
    ax.axhline(a.target, color="0.5", ls="--", lw=1)
    ax.set_xlabel("queries asked")
    ax.set_ylabel("normalized score of the round's reward")
    ax.legend(fontsize=8)
    a.out.mkdir(parents=True, exist_ok=True)
    save_figure(fig, a.out / "score-vs-queries.png", dpi=110)
    text = "\n".join(lines) + "\n"
    (a.out / "summary.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
