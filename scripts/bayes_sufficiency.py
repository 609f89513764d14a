"""Demonstration sufficiency over independent runs: how many demonstrations ``birl-sufficient``
uses, how far its stopped policy truly falls short of the expert, and Bayesian IRL on a fixed
budget of demonstrations on the same data.

    nice python scripts/bayes_sufficiency.py --seeds 0 1 2 --expert fast --eval-episodes 100 \\
        --eval-seed 3500000 --out reports/bayes-sufficiency/run

Run ``s`` (a training seed) learns from the demonstrations of training seed ``s``'s own episode
block (:func:`drive_il.seeds.demo_seeds`: disjoint across runs), collected from ``--expert`` or
read from ``--demos S=DIR`` (checked to hold exactly those seeds). Per run:

1. ``birl-sufficient`` (:mod:`drive_il.algos.reward.sufficiency`) adds them one at a time up to
   ``--max-demos``; its stopped policy is evaluated on ``--eval-episodes`` evaluation seeds from
   ``--eval-seed``, as are the expert and the random policy (the same seeds, once for all runs);
   the true normalized shortfall is ``1 - (R_pi - R_random) / (R_expert - R_random)``;
2. the fixed budget: ``birl`` on the first ``--fixed-budget`` demonstrations (or a saved
   ``birl`` model, ``--fixed-model S=PATH``, checked to come from those demonstrations; none
   with ``--no-train-fixed`` and no saved model), driving with the same reward as the stopped
   policy (MAP or posterior mean), evaluated the same way.

Writes ``results.json`` (per run: the VaR curve, demonstrations used, both policies'
evaluations; the summary), ``summary.md`` and ``manifest.json``
(:func:`drive_il.bench.report.write_summary`), ``plots/var_curves.png`` and
``plots/shortfall.png``, and the models under ``models/``. A run's results are written as soon
as it ends (``runs/seed-S.json``), and a rerun with ``--resume`` skips finished runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from drive_il.algos.reward import sufficiency as S
from drive_il.cli.common import exit_code
from drive_il.errors import DriveILError

SHORTFALL_TARGET = 0.05
"""The issue's target: the stopped policy within 5 % of the expert (normalized)."""


def log(msg: str) -> None:
    print(f"[bayes_sufficiency] {msg}", file=sys.stderr, flush=True)


def parse_pairs(items: list[str] | None, what: str) -> dict[int, str]:
    """``S=VALUE`` items as {training seed: value}; a one-line error for a malformed one."""
    out: dict[int, str] = {}
    for item in items or []:
        seed, sep, value = item.partition("=")
        if not sep or not value or not seed.strip().isdigit():
            raise DriveILError(f"{what} must be SEED=PATH, got {item!r}")
        out[int(seed)] = value
    return out


def build_parser() -> argparse.ArgumentParser:
    d = S.SufficiencyConfig()
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds")
    ap.add_argument("--expert", default="fast")
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--demos", action="append", metavar="S=DIR", help="saved demonstrations")
    ap.add_argument("--max-demos", type=int, default=d.max_demos)
    ap.add_argument("--threshold", type=float, default=d.threshold)
    ap.add_argument("--alpha", type=float, default=d.alpha)
    ap.add_argument("--rollouts", type=int, default=d.rollouts)
    ap.add_argument(
        "--fresh", action="store_true", help="EVD on --rollouts fresh seeds, not the demos' own"
    )
    ap.add_argument(
        "--reference",
        choices=S.REFERENCES,
        default=d.reference,
        help="EVD against the demonstrations or each posterior sample's optimal policy",
    )
    ap.add_argument("--reference-samples", type=int, default=d.reference_samples)
    ap.add_argument("--warm-samples", type=int, default=d.warm_samples)
    ap.add_argument("--warm-burn-in", type=int, default=d.warm_burn_in)
    ap.add_argument("--policy", choices=("map", "mean"), default=d.birl.policy)
    ap.add_argument("--fixed-budget", type=int, default=20, help="0: no fixed-budget runs")
    ap.add_argument("--fixed-model", action="append", metavar="S=PATH", help="saved birl model")
    ap.add_argument(
        "--no-train-fixed",
        action="store_true",
        help="no fixed-budget run for a seed without --fixed-model (instead of training birl)",
    )
    ap.add_argument("--eval-episodes", type=int, default=100)
    ap.add_argument("--eval-seed", type=int, default=3_500_000)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--resume", action="store_true", help="keep finished runs under --out")
    return ap


def config_from(args: argparse.Namespace) -> S.SufficiencyConfig:
    d = S.SufficiencyConfig()
    cfg = dataclasses.replace(
        d,
        max_demos=args.max_demos,
        threshold=args.threshold,
        alpha=args.alpha,
        rollouts=args.rollouts,
        paired=not args.fresh,
        reference=args.reference,
        reference_samples=args.reference_samples,
        warm_samples=args.warm_samples,
        warm_burn_in=args.warm_burn_in,
        birl=dataclasses.replace(d.birl, policy=args.policy),
    )
    cfg.validate()
    return cfg


# -- the pure part (tested) ----------------------------------------------------------------------
def shortfall(ret: float, random_ret: float, expert_ret: float) -> float:
    """``1 - (R - R_random) / (R_expert - R_random)``."""
    from drive_il.eval import normalized_score

    return float(1.0 - normalized_score(ret, random_ret, expert_ret))


def summarize(runs: list[dict[str, Any]], fixed_budget: int) -> dict[str, Any]:
    """Over runs: demonstrations used (mean, each), how many stopped policies are within
    :data:`SHORTFALL_TARGET`, the fixed budget's shortfalls."""
    used = [r["demos_used"] for r in runs]
    short = [r["stopped"]["shortfall"] for r in runs]
    fixed = [r["fixed"]["shortfall"] for r in runs if r.get("fixed")]
    return {
        "runs": len(runs),
        "demos_used_mean": float(np.mean(used)) if used else float("nan"),
        "demos_used": used,
        "within_target": int(sum(s <= SHORTFALL_TARGET for s in short)),
        "shortfall_mean": float(np.mean(short)) if short else float("nan"),
        "fixed_budget": fixed_budget,
        "fixed_within_target": int(sum(s <= SHORTFALL_TARGET for s in fixed)),
        "fixed_shortfall_mean": float(np.mean(fixed)) if fixed else float("nan"),
        "fewer_demos_than_fixed": bool(used) and float(np.mean(used)) < fixed_budget,
    }


def summary_markdown(
    runs: list[dict[str, Any]], summ: dict[str, Any], refs: dict[str, Any], cfg: dict[str, Any]
) -> str:
    lines = [
        f"# Demonstration sufficiency: {summ['runs']} runs",
        "",
        f"birl-sufficient (threshold {cfg['threshold']:g}, alpha {cfg['alpha']:g}, EVD against "
        + (
            f"each of {cfg['reference_samples']} posterior samples' optimal policy"
            if cfg.get("reference") == "optimal"
            else "the demonstrations"
        )
        + " on "
        + ("the demonstrations' own seeds" if cfg["paired"] else f"{cfg['rollouts']} fresh seeds")
        + f", policy {cfg['birl']['policy']}) against birl on "
        f"a fixed budget of {summ['fixed_budget']}; evaluation: {refs['episodes']} episodes from "
        f"seed {refs['first_seed']}, expert {refs['expert_return']:.2f}, random "
        f"{refs['random_return']:.2f} on the same seeds.",
        "",
        "| training seed | demos used | stop | VaR at stop | true normalized | true shortfall | "
        "crash | fixed: normalized | fixed: shortfall | fixed: crash |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        s, f = r["stopped"], r.get("fixed") or {}
        fx = (
            f"{f['normalized']:.3f} | {f['shortfall']:.3f} | {f['crash_rate']:.0%}"
            if f
            else "- | - | -"
        )
        lines.append(
            f"| {r['seed']} | {r['demos_used']} | {r['stop_reason']} | "
            f"{r['records'][-1]['nevd_var']:.3f} | {s['normalized']:.3f} | {s['shortfall']:.3f} | "
            f"{s['crash_rate']:.0%} | {fx} |"
        )
    lines += [
        "",
        f"- demonstrations used: mean {summ['demos_used_mean']:.1f} (fixed budget "
        f"{summ['fixed_budget']})",
        f"- stopped policy within {SHORTFALL_TARGET:.0%} of the expert: {summ['within_target']} "
        f"of {summ['runs']} (mean shortfall {summ['shortfall_mean']:.3f})",
        f"- fixed budget within {SHORTFALL_TARGET:.0%}: {summ['fixed_within_target']} "
        f"(mean shortfall {summ['fixed_shortfall_mean']:.3f})",
    ]
    return "\n".join(lines) + "\n"


# -- the work ------------------------------------------------------------------------------------
def load_run_demos(
    seed: int, expert: str, preset: str, n: int, path: str | None, workers: int
) -> Any:
    """Training seed ``seed``'s first ``n`` demonstrations: collected, or read from ``path``
    (an error unless they are exactly those seeds)."""
    from drive_il.data.demos import DatasetSource, ExpertSource, load_demos
    from drive_il.seeds import demo_seeds

    want = demo_seeds(seed, n)
    if path is None:
        src: Any = ExpertSource(expert, n, seed, preset=preset)
    else:
        src = DatasetSource(Path(path), episodes=n)
    demos = load_demos(src, workers=workers, progress=True)
    got = [int(t.seed) for t in demos.trajectories]
    if got != want or demos.preset != preset:
        raise DriveILError(
            f"{path}: demonstrations of seeds {got[:3]}.. on {demos.preset!r}, expected training "
            f"seed {seed}'s {want[:3]}.. on {preset!r}"
        )
    return demos


def check_demo_header(seed: int, path: str, n: int, preset: str) -> None:
    """Before any work: the dataset at ``path`` holds training seed ``seed``'s first ``n``
    demonstrations on ``preset`` (as far as its header says)."""
    from drive_il.data.demos import DatasetSource
    from drive_il.seeds import demo_seeds

    meta = DatasetSource(Path(path), episodes=n).check()
    seeds = meta.get("seeds")
    if seeds is not None and [int(x) for x in seeds[:n]] != demo_seeds(seed, n):
        raise DriveILError(
            f"{path}: not training seed {seed}'s demonstrations (seeds {seeds[:3]}..)"
        )
    if meta.get("preset", preset) != preset:
        raise DriveILError(f"{path}: demonstrations on {meta.get('preset')!r}, not {preset!r}")


def fixed_policy(
    seed: int, demos: Any, budget: int, which: str, path: str | None, models: Path
) -> tuple[Any, dict[str, Any]]:
    """Bayesian IRL on the first ``budget`` demonstrations (trained now, or the saved model at
    ``path``, checked), driving with its ``which`` reward."""
    from drive_il.algos.reward import birl
    from drive_il.algos.reward.posterior import posterior_policy
    from drive_il.checkpoints import load_checkpoint

    sub = demos.first(budget)
    if path is None:
        t0 = time.perf_counter()
        res = birl.train(birl.BIRLConfig(), sub, seed=seed, progress=True)
        path = str(res.save(models / f"birl-fixed{budget}-s{seed}.pt", extra={"seed": seed}))
        info = {"model": path, "train_time_s": time.perf_counter() - t0, "trained": True}
    else:
        info = {"model": path, "trained": False}
    ckpt = load_checkpoint(path)
    seeds = (ckpt.get("extra", {}).get("source") or {}).get("seeds")
    if ckpt.get("kind") != "birl" or seeds not in (None, [int(t.seed) for t in sub.trajectories]):
        raise DriveILError(f"{path}: not a birl model of training seed {seed}'s {budget} demos")
    model = {**ckpt["model"], "policy": which}
    info["summary"] = {k: ckpt["summary"].get(k) for k in ("demos", "rhat_max", "ess_min")}
    return posterior_policy(model, f"birl-fixed{budget}-{which}"), info


def evaluate(policy: Any, preset: str, episodes: int, seed: int, workers: int) -> dict[str, Any]:
    from drive_il.eval import evaluate as run_eval

    t0 = time.perf_counter()
    df = run_eval(policy, preset, episodes, seed, workers=workers, progress=True)
    return {
        "return": float(df["return"].mean()),
        "crash_rate": float(df["crashed"].mean()),
        "returns": [float(x) for x in df["return"]],
        "eval_time_s": time.perf_counter() - t0,
    }


def plots(out: Path, runs: list[dict[str, Any]], threshold: float, budget: int) -> None:
    from drive_il.bench.figures import pyplot, save_figure

    plt = pyplot()
    pdir = out / "plots"
    pdir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for r in runs:
        rec = r["records"]
        ax.plot(
            [x["demos"] for x in rec], [x["nevd_var"] for x in rec], "o-", label=f"seed {r['seed']}"
        )
    ax.axhline(threshold, color="k", lw=0.8, ls="--", label=f"threshold {threshold:g}")
    ax.set_xlabel("demonstrations")
    ax.set_ylabel("VaR of normalized EVD")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, pdir / "var_curves.png")
    fig, ax = plt.subplots(figsize=(max(6.0, 0.7 * len(runs)), 3.6))
    xs = np.arange(len(runs))
    ax.bar(xs - 0.2, [r["stopped"]["shortfall"] for r in runs], 0.4, label="stopped")
    fx = [i for i, r in enumerate(runs) if r.get("fixed")]
    if fx:
        ys = [runs[i]["fixed"]["shortfall"] for i in fx]
        ax.bar(xs[fx] + 0.2, ys, 0.4, label=f"fixed budget {budget}")
    ax.axhline(SHORTFALL_TARGET, color="k", lw=0.8, ls="--", label="target")
    ax.set_xticks(xs, [f"s{r['seed']}\n{r['demos_used']}" for r in runs], fontsize=8)
    ax.set_xlabel("training seed / demonstrations used")
    ax.set_ylabel("true normalized shortfall")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    save_figure(fig, pdir / "shortfall.png")


def main(argv: list[str] | None = None) -> int:
    from drive_il.algos.base import config_dict
    from drive_il.bench.report import write_json, write_summary
    from drive_il.cli.common import check_output
    from drive_il.experts import load_spec
    from drive_il.seeds import check_training_seed, eval_seeds

    args = build_parser().parse_args(argv)
    cfg = config_from(args)
    for s in args.seeds:
        check_training_seed(s)
    if len(set(args.seeds)) != len(args.seeds):
        raise DriveILError(f"--seeds repeats a seed: {args.seeds}")
    eval_seeds(args.eval_episodes, args.eval_seed)
    load_spec(args.expert)
    if args.fixed_budget < 0 or args.fixed_budget > args.max_demos:
        raise DriveILError(f"--fixed-budget must lie in 0 .. --max-demos, got {args.fixed_budget}")
    demo_dirs = parse_pairs(args.demos, "--demos")
    fixed_models = parse_pairs(args.fixed_model, "--fixed-model")
    for p in [*demo_dirs.values(), *fixed_models.values()]:
        if not Path(p).exists():
            raise DriveILError(f"{p} does not exist")
    for seed, p in demo_dirs.items():
        check_demo_header(seed, p, args.max_demos, args.preset)
    out = check_output(args.out, overwrite=args.resume, kind="dir")
    (out / "runs").mkdir(parents=True, exist_ok=True)
    (out / "models").mkdir(exist_ok=True)
    t_all = time.perf_counter()

    from drive_il.experts import load_expert
    from drive_il.types import RandomPolicy

    refs_path = out / "runs" / "references.json"
    if args.resume and refs_path.exists():
        refs = json.loads(refs_path.read_text())
    else:
        ev = {
            name: evaluate(pol, args.preset, args.eval_episodes, args.eval_seed, args.workers)
            for name, pol in (("random", RandomPolicy()), ("expert", load_expert(args.expert)))
        }
        refs = {
            "episodes": args.eval_episodes,
            "first_seed": args.eval_seed,
            "expert_return": ev["expert"]["return"],
            "random_return": ev["random"]["return"],
            "expert": ev["expert"],
            "random": ev["random"],
        }
        write_json(refs_path, refs)
    log(f"expert {refs['expert_return']:.2f}, random {refs['random_return']:.2f}")

    def scored(res: dict[str, Any]) -> dict[str, Any]:
        sf = shortfall(res["return"], refs["random_return"], refs["expert_return"])
        return {**res, "shortfall": sf, "normalized": 1.0 - sf}

    runs = []
    for seed in args.seeds:
        run_path = out / "runs" / f"seed-{seed}.json"
        if args.resume and run_path.exists():
            runs.append(json.loads(run_path.read_text()))
            log(f"seed {seed}: kept from {run_path}")
            continue
        demos = load_run_demos(
            seed, args.expert, args.preset, args.max_demos, demo_dirs.get(seed), args.workers
        )
        res = S.train(cfg, demos, seed=seed, progress=True, workers=args.workers)
        model = res.save(out / "models" / f"birl-sufficient-s{seed}.pt", extra={"seed": seed})
        log(f"seed {seed}: stopped after {res.demos} demonstrations ({res.stats['stop_reason']})")
        run: dict[str, Any] = {
            "seed": seed,
            "demo_seeds": [int(t.seed) for t in demos.trajectories[: res.demos]],
            "demos_used": res.demos,
            "stop_reason": res.stats["stop_reason"],
            "records": res.records,
            "train_time_s": res.train_time_s,
            "model": str(model),
            "stopped": scored(
                evaluate(res.policy, args.preset, args.eval_episodes, args.eval_seed, args.workers)
            ),
        }
        if args.fixed_budget and (seed in fixed_models or not args.no_train_fixed):
            pol, info = fixed_policy(
                seed,
                demos,
                args.fixed_budget,
                cfg.birl.policy,
                fixed_models.get(seed),
                out / "models",
            )
            ev = evaluate(pol, args.preset, args.eval_episodes, args.eval_seed, args.workers)
            run["fixed"] = {**info, **scored(ev)}
        write_json(run_path, run)
        log(
            f"seed {seed}: shortfall {run['stopped']['shortfall']:.3f}"
            + (f", fixed {run['fixed']['shortfall']:.3f}" if run.get("fixed") else "")
        )
        runs.append(run)
    summ = summarize(runs, args.fixed_budget)
    cfg_d = config_dict(cfg)
    write_json(
        out / "results.json", {"config": cfg_d, "references": refs, "runs": runs, "summary": summ}
    )
    text = summary_markdown(runs, summ, refs, cfg_d)
    write_summary(
        out,
        text,
        {"seeds": args.seeds, "wall_time_s": time.perf_counter() - t_all, "config": cfg_d},
    )
    plots(out, runs, cfg.threshold, args.fixed_budget)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(exit_code(main, "bayes_sufficiency"))
