"""Tables and plots of ``scripts/offline_rl.py``'s results (reports/offline-rl).

    python scripts/offline_rl_figures.py reports/offline-rl/results.json [MORE.json ...]

Prints Markdown tables (normalized score per log and learner with the log's own average,
Q-value overestimation of the Q-learners, training times) and writes ``score.png`` and
``overestimation.png`` beside the first results file. Several files (runs made in parallel
processes on the same evaluation seeds) are read as one. Normalized score: ``(R - R_random) /
(R_expert - R_random)`` with both references rolled out on the same evaluation seeds.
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


def log_kind(run: dict[str, Any]) -> str:
    """The kind of a run's log: ``mixed#3`` pools with ``mixed#0`` as ``mixed``."""
    return str(run["log"].partition("#")[0])


def kind(run: dict[str, Any]) -> str:
    """The row a run belongs to: its log's kind, with the number of episodes when the run used
    the log's first N (``mixed (200)``)."""
    name = log_kind(run)
    return name if run.get("size") is None else f"{name} ({run['size']})"


def groups(res: dict[str, Any]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    out: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for run in res["runs"]:
        out.setdefault((kind(run), run["learner"]), []).append(run)
    return out


def kinds(res: dict[str, Any]) -> list[str]:
    """Row labels in the order their first run appears."""
    return list(dict.fromkeys(kind(r) for r in res["runs"]))


def data_of(res: dict[str, Any], runs: list[dict[str, Any]]) -> tuple[float, float, int]:
    """Episodes a run trained on, their mean return and transitions, averaged over the distinct
    logs of ``runs`` (older results carry only the whole log's summary)."""
    per_log: dict[str, tuple[float, float, float]] = {}
    for r in runs:
        info = res["logs"][r["log"]]
        per_log[r["log"]] = (
            r.get("train_episodes", info["episodes"]),
            r.get("data_return", info["mean_return"]),
            r.get("transitions", info["steps"]),
        )
    eps, ret, steps = (float(np.mean(x)) for x in zip(*per_log.values()))
    return eps, ret, int(round(steps))


def mean_sd(xs: list[float]) -> str:
    if len(xs) == 1:
        return f"{xs[0]:.2f}"
    return f"{np.mean(xs):.2f} ± {np.std(xs, ddof=1):.2f}"


def score_table(res: dict[str, Any]) -> str:
    refs, g = res["references"], groups(res)
    lines = [
        "| log (logs, episodes each, mean return, normalized) | " + " | ".join(ORDER) + " |",
        "|---|" + "---|" * len(ORDER),
    ]
    for lg in kinds(res):
        runs_of = [r for k, rs in g.items() if k[0] == lg for r in rs]
        eps, ret, _ = data_of(res, runs_of)
        n_logs = len({r["log"] for r in runs_of})
        cells = []
        for name in ORDER:
            runs = g.get((lg, name), [])
            if not runs:
                cells.append("")
                continue
            s = [norm(r["return"], refs) for r in runs]
            crash = np.mean([r["crash_rate"] for r in runs])
            cells.append(f"{mean_sd(s)} ({len(runs)} s, crash {100 * crash:.0f} %)")
        head = f"{lg} ({n_logs}, {eps:.0f}, {ret:.2f}, {norm(ret, refs):.2f})"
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
        steps = data_of(res, runs)[2]
        lines.append(f"| {lg} | {name} | {steps} | {mean_sd(t)} | {mean_sd(e)} |")
    return "\n".join(lines)


def plots(res: dict[str, Any], folder: Path) -> None:
    from drive_il.bench.figures import pyplot, save_figure

    plt = pyplot()

    refs, g = res["references"], groups(res)
    logs = kinds(res)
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
        if xs:  # a learner that never ran gets no legend entry (and keeps its colour)
            ax.bar(xs, ys, width, yerr=es, label=name, capsize=2, color=f"C{i}")
    for j, lg in enumerate(logs):
        y = norm(data_of(res, [r for k, rs in g.items() if k[0] == lg for r in rs])[1], refs)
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
    size_plot(res, folder)


def size_curves(res: dict[str, Any]) -> dict[str, dict[str, list[tuple[int, list[float]]]]]:
    """Per log kind trained on its first N episodes (a ``LOG/N`` plan item) as well, per
    learner: (episodes, normalized scores over seeds) by size, the whole log included."""
    refs = res["references"]
    sized = {log_kind(r) for r in res["runs"] if r.get("size") is not None}
    by: dict[str, dict[str, dict[int, list[float]]]] = {}
    for run in (r for r in res["runs"] if log_kind(r) in sized):
        base = log_kind(run)
        n = int(run.get("train_episodes", res["logs"][run["log"]]["episodes"]))
        by.setdefault(base, {}).setdefault(run["learner"], {}).setdefault(n, []).append(
            norm(run["return"], refs)
        )
    return {
        base: {name: sorted(sizes.items()) for name, sizes in curves.items()}
        for base, curves in by.items()
        if any(len(sizes) > 1 for sizes in curves.values())
    }


def size_table(res: dict[str, Any]) -> str:
    lines = ["| log | learner | episodes: normalized (seeds) |", "|---|---|---|"]
    for base, curves in size_curves(res).items():
        for name in ORDER:
            if name in curves and len(curves[name]) > 1:
                cells = ", ".join(f"{n}: {mean_sd(s)} ({len(s)})" for n, s in curves[name])
                lines.append(f"| {base} | {name} | {cells} |")
    return "\n".join(lines)


def size_plot(res: dict[str, Any], folder: Path) -> None:
    """``size.png``: normalized score against the number of logged episodes trained on."""
    from drive_il.bench.figures import pyplot, save_figure

    curves = size_curves(res)
    if not curves:
        return
    plt = pyplot()
    fig, axes = plt.subplots(1, len(curves), figsize=(5 * len(curves), 4), squeeze=False)
    for ax, (base, by_learner) in zip(axes[0], curves.items()):
        for name in ORDER:
            pts = by_learner.get(name, [])
            if len(pts) < 2:
                continue
            xs = [n for n, _ in pts]
            ys = [float(np.mean(s)) for _, s in pts]
            es = [float(np.std(s, ddof=1)) if len(s) > 1 else 0.0 for _, s in pts]
            ax.errorbar(xs, ys, yerr=es, marker="o", capsize=2, label=name)
        ax.set_xscale("log")
        ax.set_xlabel(f"{base}: logged episodes trained on")
        ax.set_ylabel("normalized score")
        ax.axhline(1.0, color="grey", lw=0.5)
        ax.legend(fontsize=7)
    save_figure(fig, folder / "size.png", dpi=120)


def merged(paths: list[Path]) -> dict[str, Any]:
    """One results dict from several files: their runs and logs together; the references (the
    normalized score's ends) must be the same rollouts in every file."""
    parts = [json.loads(p.read_text()) for p in paths]
    res = dict(parts[0], runs=[r for part in parts for r in part["runs"]])
    res["logs"] = {k: v for part in parts for k, v in part["logs"].items()}
    for p, part in zip(paths[1:], parts[1:]):
        for name in ("random", "expert"):
            if part["references"][name]["return"] != res["references"][name]["return"]:
                raise SystemExit(f"{p}: its {name} reference differs from {paths[0]}'s")
    return res


def main() -> None:
    paths = [Path(a) for a in sys.argv[1:]]
    res = merged(paths)
    path = paths[0]
    refs = res["references"]
    print(
        f"expert ({res.get('reference_expert', 'fast')}) return {refs['expert']['return']:.2f}"
        f" (crash {refs['expert']['crash_rate']:.2f}),"
        f" random {refs['random']['return']:.2f}, {refs['expert']['episodes']} episodes\n"
    )
    print(score_table(res), "\n")
    print(q_table(res), "\n")
    print(time_table(res))
    if size_curves(res):
        print("\n" + size_table(res))
    plots(res, path.parent)


if __name__ == "__main__":
    main()
