"""Active queries for Bayesian IRL against random queries at the same budget: normalized score
of the posterior's policy against the number of expert queries (issue 24, item 5).

For every training seed (its own demonstrations, :func:`drive_il.seeds.demo_seeds`: disjoint
blocks) and every selection (``uncertainty``, ``random``), ``birl-active`` starts from the same
demonstrations and spends the same query budget; the policy of every posterior along the way
(the demonstrations-only one, then one per query round) is rolled out on the same evaluation
seeds as the expert and the random policy, and scored ``(R - R_random) / (R_expert -
R_random)``.

    nice python scripts/bayes_active.py --seeds 0 1 --demos 1 --queries 30 \\
        --queries-per-round 10 --episodes 20 --eval-seed 3400000 --out reports/bayes-active

Writes ``results.json`` (every posterior's evaluation and round figures), ``summary.md``,
``manifest.json`` and ``normalized_vs_queries.png`` under ``--out``; ``results.json`` is
rewritten after each run, so an interrupted run keeps what it finished.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from drive_il.algos.reward.active_birl import SELECTIONS, ActiveBIRLConfig, policy_of_weights
from drive_il.algos.reward.active_birl import train as train_active
from drive_il.algos.reward.model import subset_scales
from drive_il.algos.reward.posterior import cosine, sphere_weights
from drive_il.bench.figures import pyplot, save_figure
from drive_il.bench.report import write_json, write_summary
from drive_il.data.demos import ExpertSource
from drive_il.data.io import git_commit
from drive_il.eval import evaluate, normalized_score
from drive_il.experts import load_expert
from drive_il.policies import load_policy
from drive_il.seeds import check_training_seed, eval_seeds

TARGET = 0.9
"""The issue's bar: reach 0.9 normalized with fewer queries than random states."""


def posteriors(res: Any) -> list[tuple[int, list[float]]]:
    """(expert queries so far, policy weights) of every posterior of a ``birl-active`` run:
    the demonstrations-only one, then one per round."""
    out = [(0, list(res.model["initial_weights"]))]
    out += [(int(r["queries_cumulative"]), list(r["weights"])) for r in res.records]
    return out


def queries_to_reach(points: list[tuple[int, float]], target: float = TARGET) -> int | None:
    """The fewest queries (x) whose score (y) is at least ``target``, None if never."""
    hits = [q for q, y in sorted(points) if y >= target]
    return hits[0] if hits else None


def curve_table(
    rows: list[dict[str, Any]], key: str = "normalized"
) -> dict[str, dict[int, list[float]]]:
    """``key`` (normalized score, cosine, ...) by selection and query count, over the training
    seeds (rows without it left out)."""
    out: dict[str, dict[int, list[float]]] = {}
    for r in rows:
        if r.get(key) is not None:
            out.setdefault(r["selection"], {}).setdefault(int(r["queries"]), []).append(
                float(r[key])
            )
    return out


def residual_uncertainty(records: list[dict[str, Any]]) -> list[float | None]:
    """Per posterior of a run (initial, then one per round): the mean greedy-action entropy
    over the next round's pool, which that posterior's policy drove (None for the last)."""
    return [float(r["uncertainty_pool"]) for r in records] + [None]


def expert_cosine(weights: list[float], expert: str, cfg: ActiveBIRLConfig) -> float:
    """Cosine of a policy's weights with the expert's, both as unit vectors on the sampler's
    scaled features (as scripts/bayes_styles.py compares them)."""
    from bayes_styles import expert_weights  # a sibling script

    feats = tuple(cfg.birl.features)
    _, scales = subset_scales(feats, cfg.birl.feature_scales)
    mine = sphere_weights(np.asarray(weights, dtype=float), feats, scales)
    return cosine(mine, sphere_weights(expert_weights(expert, feats), feats, scales))


def mean_table(table: dict[str, dict[int, list[float]]], sels: list[str], fmt: str) -> list[str]:
    """Markdown rows ``| queries | mean (min - max) per selection |``."""
    qs = sorted({q for d in table.values() for q in d})
    lines = []
    for q in qs:
        cells = []
        for s in sels:
            v = table.get(s, {}).get(q, [])
            cells.append(f"{np.mean(v):{fmt}} ({min(v):{fmt}} - {max(v):{fmt}})" if v else "-")
        lines.append(f"| {q} | " + " | ".join(cells) + " |")
    return lines


def _cell(x: float | None, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def summary_text(
    rows: list[dict[str, Any]], refs: dict[str, dict[str, float]] | None, args: argparse.Namespace
) -> str:
    sels = [s for s in SELECTIONS if any(r["selection"] == s for r in rows)]
    seeds = sorted({r["seed"] for r in rows})
    evaluated = sorted({r["seed"] for r in rows if r.get("normalized") is not None})
    head = ["", "| expert queries | " + " | ".join(sels) + " |", "|---" * (1 + len(sels)) + "|"]
    lines = [
        f"# Active queries for Bayesian IRL ({args.expert}, preset {args.preset})",
        "",
        f"Training seeds {seeds} ({args.demos} demonstration(s) each, disjoint blocks"
        + (f", cut to their first {args.demo_prefix} step(s)" if args.demo_prefix else "")
        + "); "
        f"{args.queries} expert queries, {args.queries_per_round} a round, pools of "
        f"{args.pool_episodes} rollouts.",
    ]
    if refs is not None and evaluated:
        lines += [
            "",
            f"Evaluated: training seeds {evaluated}, {args.episodes} episodes from seed "
            f"{args.eval_seed} for every policy. References on these seeds: expert return "
            f"{refs['expert']['return']:.2f} (crash {refs['expert']['crash_rate']:.0%}), random "
            f"{refs['random']['return']:.2f}.",
            "",
            "Mean normalized score over the evaluated training seeds (min - max):",
            *head,
            *mean_table(curve_table(rows), sels, ".3f"),
        ]
    lines += [
        "",
        f"Cosine of the policy's reward with the {args.expert} expert's (unit vectors on the "
        "sampler's scaled features), mean (min - max):",
        *head,
        *mean_table(curve_table(rows, "cosine"), sels, ".3f"),
        "",
        "The posterior's remaining uncertainty on the learner's own states: mean entropy (nats)"
        " of the greedy action over the next round's pool, which that posterior's policy drove"
        " (none after the last round), mean (min - max):",
        *head,
        *mean_table(curve_table(rows, "pool_entropy_next"), sels, ".3f"),
    ]
    if evaluated:
        lines += ["", f"Queries to reach {TARGET} normalized (per training seed; - never):", ""]
        lines += ["| training seed | " + " | ".join(sels) + " |", "|---" * (1 + len(sels)) + "|"]
        for seed in evaluated:
            cells = []
            for s in sels:
                pts = [
                    (r["queries"], r["normalized"])
                    for r in rows
                    if (r["seed"], r["selection"]) == (seed, s) and r["normalized"] is not None
                ]
                n = queries_to_reach(pts)
                cells.append("-" if n is None else str(n))
            lines.append(f"| {seed} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Per posterior: training seed, selection, queries, return, crash, normalized, cosine with"
        " the expert, mean entropy of the round's chosen states, share of them where the policy"
        " that drove the pool acted as the expert would, remaining entropy on the next pool, "
        "R-hat max, ESS min:",
        "",
        "| seed | selection | queries | return | crash | normalized | cosine | entropy chosen "
        "| agreement | remaining entropy | R-hat | ESS |",
        "|---" * 12 + "|",
    ]
    for r in rows:
        lines.append(
            f"| {r['seed']} | {r['selection']} | {r['queries']} | {_cell(r['return'], '.2f')} | "
            f"{_cell(r['crash_rate'], '.0%')} | {_cell(r['normalized'], '.3f')} | "
            f"{r['cosine']:.3f} | {_cell(r.get('uncertainty_chosen'), '.3f')} | "
            f"{_cell(r.get('agreement'), '.2f')} | {_cell(r.get('pool_entropy_next'), '.3f')} | "
            f"{r['rhat_max']:.3f} | {r['ess_min']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def plot(rows: list[dict[str, Any]], path: Path) -> Path:
    """Normalized score (evaluated seeds) and remaining uncertainty against expert queries:
    thin lines per training seed, the mean with markers."""
    plt = pyplot()
    panels = [("normalized", "normalized score"), ("pool_entropy_next", "remaining entropy (nats)")]
    panels = [(k, y) for k, y in panels if any(r.get(k) is not None for r in rows)]
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4), squeeze=False)
    for ax, (key, ylabel) in zip(axes[0], panels):
        for color, sel in zip(("C0", "C1"), SELECTIONS):
            mine = [r for r in rows if r["selection"] == sel and r.get(key) is not None]
            for seed in sorted({r["seed"] for r in mine}):
                pts = sorted((r["queries"], r[key]) for r in mine if r["seed"] == seed)
                ax.plot(*zip(*pts), color=color, alpha=0.3, lw=1)
            mean = {q: np.mean(v) for q, v in sorted(curve_table(mine, key).get(sel, {}).items())}
            if mean:
                ax.plot(list(mean), list(mean.values()), color=color, marker="o", label=sel)
        if key == "normalized":
            ax.axhline(TARGET, color="#888888", ls="--", lw=1)
        ax.set_xlabel("expert queries (beyond the demonstrations)")
        ax.set_ylabel(ylabel)
        ax.legend()
    return save_figure(fig, path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--expert", default="fast")
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--demos", type=int, default=1, help="initial demonstrations per seed")
    ap.add_argument(
        "--demo-prefix",
        type=int,
        default=0,
        help="keep only the first K steps of each demonstration (0: whole episodes)",
    )
    ap.add_argument("--queries", type=int, default=30)
    ap.add_argument("--queries-per-round", type=int, default=10)
    ap.add_argument("--pool-episodes", type=int, default=2)
    ap.add_argument("--selections", nargs="+", default=list(SELECTIONS), choices=SELECTIONS)
    ap.add_argument(
        "--episodes", type=int, default=20, help="evaluation episodes per policy (0: none)"
    )
    ap.add_argument("--eval-seed", type=int, default=3_400_000)
    ap.add_argument("--tiny-config", action="store_true", help="ActiveBIRLConfig.fast() (tests)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument(
        "--summarize",
        action="store_true",
        help="rebuild summary.md and the figure from --out's results.json (no runs)",
    )
    ap.add_argument(
        "--inputs",
        nargs="+",
        type=Path,
        help="with --summarize: the results.json files to join (default: --out's)",
    )
    args = ap.parse_args()
    git_commit()  # cached now: the manifest names the code the run started with
    for s in args.seeds:
        check_training_seed(s)
    if args.episodes:
        eval_seeds(args.episodes, args.eval_seed)
    base = ActiveBIRLConfig.fast() if args.tiny_config else ActiveBIRLConfig()
    base = dataclasses.replace(
        base,
        queries=args.queries,
        queries_per_round=args.queries_per_round,
        pool_episodes=args.pool_episodes,
        demo_prefix=args.demo_prefix,
    )
    base.validate()
    t_start = time.perf_counter()
    if args.summarize:
        target = args.out / "results.json"
        files = [Path(f) for f in args.inputs or [target]]
        if args.inputs and any(f.resolve() == target.resolve() for f in files):
            raise SystemExit("--inputs must not include --out's results.json (it is rewritten)")
        parts = [json.loads(f.read_text()) for f in files]
        refs0 = next((d["references"] for d in parts if d.get("references")), None)
        # the runs' own wall times (their manifests), not this summary's
        manifests = [f.with_name("manifest.json") for f in files]
        walls = [json.loads(m.read_text()).get("wall_time_s") for m in manifests if m.exists()]
        wall = sum(walls) if len(walls) == len(files) and None not in walls else None
        rows0 = [r for d in parts for r in d["rows"]]
        args.out.mkdir(parents=True, exist_ok=True)
        finish(rows0, [x for d in parts for x in d["runs"]], refs0, args, base, wall)
        return
    args.out.mkdir(parents=True, exist_ok=True)

    def run_eval(policy: Any) -> dict[str, float]:
        df = evaluate(policy, args.preset, args.episodes, args.eval_seed, workers=args.workers)
        return {"return": float(df["return"].mean()), "crash_rate": float(df["crashed"].mean())}

    refs = None
    if args.episodes:
        refs = {
            "expert": run_eval(load_expert(args.expert)),
            "random": run_eval(load_policy("random")),
        }
    cache: dict[tuple[float, ...], dict[str, float]] = {}
    rows: list[dict[str, Any]] = []
    runs: list[dict[str, Any]] = []
    for seed in args.seeds:
        demos = ExpertSource(args.expert, args.demos, seed=seed, preset=args.preset).collect()
        for sel in args.selections:
            cfg = dataclasses.replace(base, selection=sel)
            res = train_active(cfg, demos, seed=seed, workers=args.workers)
            by_q = {r["queries_cumulative"]: r for r in res.records}
            initial = {
                k[len("initial_") :]: v for k, v in res.stats.items() if k.startswith("initial_")
            }
            for q, w in posteriors(res):
                key = tuple(np.round(w, 12))
                if key not in cache and refs is not None:
                    cache[key] = run_eval(policy_of_weights(w, cfg.birl.planner, f"{sel}-q{q}"))
                ev: dict[str, Any] = {"return": None, "crash_rate": None, **cache.get(key, {})}
                nrm = None
                if refs is not None:
                    lo, hi = refs["random"]["return"], refs["expert"]["return"]
                    nrm = float(normalized_score(float(ev["return"]), lo, hi))
                rec = by_q.get(q, initial)
                rows.append(
                    {
                        "seed": seed,
                        "selection": sel,
                        "queries": q,
                        **ev,
                        "normalized": nrm,
                        "uncertainty_chosen": rec.get("uncertainty_chosen"),
                        "agreement": rec.get("agreement"),
                        "rhat_max": rec["rhat_max"],
                        "ess_min": rec["ess_min"],
                        "weights": w,
                    }
                )
            runs.append(
                {"seed": seed, "selection": sel, "summary": res.summary(), "records": res.records}
            )
            write_json(args.out / "results.json", {"references": refs, "rows": rows, "runs": runs})
            print(
                f"seed {seed} {sel}: "
                + ", ".join(
                    f"{r['queries']}:{_cell(r['normalized'], '.3f')}"
                    for r in rows
                    if (r["seed"], r["selection"]) == (seed, sel)
                ),
                flush=True,
            )
    finish(rows, runs, refs, args, base, time.perf_counter() - t_start)


def finish(
    rows: list[dict[str, Any]],
    runs: list[dict[str, Any]],
    refs: dict[str, dict[str, float]] | None,
    args: argparse.Namespace,
    base: ActiveBIRLConfig,
    wall: float | None,
) -> None:
    """Every posterior's cosine with the expert and remaining uncertainty, then results.json,
    summary.md, manifest.json and the figure."""
    for run in runs:
        mine = [r for r in rows if (r["seed"], r["selection"]) == (run["seed"], run["selection"])]
        for r, h in zip(
            sorted(mine, key=lambda r: r["queries"]), residual_uncertainty(run["records"])
        ):
            r["pool_entropy_next"] = h
    for r in rows:
        r["cosine"] = expert_cosine(r["weights"], args.expert, base)
    write_json(args.out / "results.json", {"references": refs, "rows": rows, "runs": runs})
    write_summary(
        args.out,
        summary_text(rows, refs, args),
        {
            "command": "scripts/bayes_active.py",
            "args": {k: str(v) for k, v in vars(args).items()},
            "config": dataclasses.asdict(base),
            "wall_time_s": wall,
        },
    )
    plot(rows, args.out / "normalized_vs_queries.png")
    print((args.out / "summary.md").read_text())


if __name__ == "__main__":
    main()
