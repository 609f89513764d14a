"""Tables and plots of ``scripts/offline_rl.py``'s results (reports/offline-rl).

    python scripts/offline_rl_figures.py reports/offline-rl/results.json

Prints Markdown tables (normalized score per log and learner with the log's own average,
Q-value overestimation of the Q-learners, training times) and writes ``score.png`` and
``overestimation.png`` beside the results. Normalized score: ``(R - R_random) / (R_expert -
R_random)`` with both references rolled out on the same evaluation seeds.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

ORDER = ("bc", "bc-greedy", "filtered-bc", "fqi", "cql", "bcq")


def norm(r: float, refs: dict[str, Any]) -> float:
    lo, hi = refs["random"]["return"], refs["expert"]["return"]
    return (r - lo) / (hi - lo)


def groups(res: dict[str, Any]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    out: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for run in res["runs"]:
        out.setdefault((run["log"], run["learner"]), []).append(run)
    return out


def mean_sd(xs: list[float]) -> str:
    if len(xs) == 1:
        return f"{xs[0]:.2f}"
    return f"{np.mean(xs):.2f} ± {np.std(xs, ddof=1):.2f}"


def score_table(res: dict[str, Any]) -> str:
    refs, g = res["references"], groups(res)
    logs = [lg for lg in res["logs"] if any(k[0] == lg for k in g)]
    lines = [
        "| log (episodes, mean return, normalized) | " + " | ".join(ORDER) + " |",
        "|---|" + "---|" * len(ORDER),
    ]
    for lg in logs:
        info = res["logs"][lg]
        cells = []
        for name in ORDER:
            runs = g.get((lg, name), [])
            if not runs:
                cells.append("")
                continue
            s = [norm(r["return"], refs) for r in runs]
            crash = np.mean([r["crash_rate"] for r in runs])
            cells.append(f"{mean_sd(s)} ({len(runs)} s, crash {100 * crash:.0f} %)")
        head = (
            f"{lg} ({info['episodes']}, {info['mean_return']:.2f}, "
            f"{norm(info['mean_return'], refs):.2f})"
        )
        lines.append(f"| {head} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def q_table(res: dict[str, Any]) -> str:
    g = groups(res)
    lines = [
        "| log | learner | seeds | predicted max_a Q(s0, a) | Monte Carlo discounted return | "
        "overestimation |",
        "|---|---|---|---|---|---|",
    ]
    for (lg, name), runs in sorted(g.items()):
        if "q_value" not in runs[0]:
            continue
        q = [r["q_value"] for r in runs]
        mc = [r["mc_value"] for r in runs]
        over = [a - b for a, b in zip(q, mc)]
        lines.append(
            f"| {lg} | {name} | {len(runs)} | {mean_sd(q)} | {mean_sd(mc)} | {mean_sd(over)} |"
        )
    return "\n".join(lines)


def time_table(res: dict[str, Any]) -> str:
    g = groups(res)
    lines = [
        "| log | learner | transitions | train time (s) | eval time (s) |",
        "|---|---|---|---|---|",
    ]
    for (lg, name), runs in sorted(g.items()):
        t = [r["train_time_s"] for r in runs]
        e = [r["eval_time_s"] for r in runs]
        steps = res["logs"][lg]["steps"]
        lines.append(f"| {lg} | {name} | {steps} | {mean_sd(t)} | {mean_sd(e)} |")
    return "\n".join(lines)


def plots(res: dict[str, Any], folder: Path) -> None:
    from drive_il.bench.figures import pyplot, save_figure

    plt = pyplot()

    refs, g = res["references"], groups(res)
    logs = [lg for lg in res["logs"] if any(k[0] == lg for k in g)]
    fig, ax = plt.subplots(figsize=(9, 4))
    width = 0.8 / len(ORDER)
    for i, name in enumerate(ORDER):
        xs, ys, es = [], [], []
        for j, lg in enumerate(logs):
            runs = g.get((lg, name), [])
            if runs:
                s = [norm(r["return"], refs) for r in runs]
                xs.append(j + (i - len(ORDER) / 2 + 0.5) * width)
                ys.append(np.mean(s))
                es.append(np.std(s, ddof=1) if len(s) > 1 else 0.0)
        ax.bar(xs, ys, width, yerr=es, label=name, capsize=2)
    for j, lg in enumerate(logs):
        y = norm(res["logs"][lg]["mean_return"], refs)
        label = "log's own average" if j == 0 else None
        ax.hlines(y, j - 0.45, j + 0.45, colors="k", linestyles="--", label=label)
    ax.set_xticks(range(len(logs)), logs)
    ax.set_ylabel("normalized score")
    ax.axhline(1.0, color="grey", lw=0.5)
    ax.legend(fontsize=7, ncol=4)
    save_figure(fig, folder / "score.png", dpi=120)

    fig, ax = plt.subplots(figsize=(6, 4))
    names = [k for k in sorted(g) if "q_value" in g[k][0]]
    over = [np.mean([r["q_value"] - r["mc_value"] for r in g[k]]) for k in names]
    ax.bar(range(len(names)), over)
    ax.set_xticks(range(len(names)), [f"{lg}\n{n}" for lg, n in names], fontsize=7)
    ax.set_ylabel("max_a Q(s0, a) - discounted return")
    ax.axhline(0, color="k", lw=0.5)
    save_figure(fig, folder / "overestimation.png", dpi=120)


def main() -> None:
    path = Path(sys.argv[1])
    res = json.loads(path.read_text())
    refs = res["references"]
    print(
        f"expert return {refs['expert']['return']:.2f} (crash {refs['expert']['crash_rate']:.2f}),"
        f" random {refs['random']['return']:.2f}, {refs['expert']['episodes']} episodes\n"
    )
    print(score_table(res), "\n")
    print(q_table(res), "\n")
    print(time_table(res))
    plots(res, path.parent)


if __name__ == "__main__":
    main()
