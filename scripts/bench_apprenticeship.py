"""Apprenticeship-learning benchmark (Abbeel & Ng 2004): every expert style x both variants.

    nice -n 15 python scripts/bench_apprenticeship.py --out reports/apprenticeship \\
        [--preset tiny] [--styles fast,right_lane] [--variants projection,max-margin] \\
        [--episodes 6] [--iterations 8] [--eval-episodes 8] [--workers 1]

For each style: greedy expert demonstrations on training seeds ``--seed ...`` (``--episodes`` of
them; every mu estimate rolls out on the same seeds), then
:func:`drive_il.algos.reward.apprenticeship.train` with each variant. The expert, the per-step
mixture apprentice, every component of Abbeel & Ng's per-episode mixture (whose figures are
their lambda-weighted means) and the best single apprentice (closest mu) are then rolled out
on held-out seeds from ``EVAL_SEED_BASE``: lane-occupancy distribution, mean speed, lane-change
rate, crash rate, held-out feature expectations. All policies are the same TTC planner (the
expert's settings) with different rewards; none has a crash veto.

Writes under ``--out``: ``results.csv``/``results.parquet`` (one row per style x policy),
``iterations.csv`` (per-iteration ||mu_i - mu_E||, margin, hull distance), ``weights.csv``
(recovered w vs the expert's), ``confusion_<variant>.csv`` (relative distance of each
apprentice's held-out mu to each expert's), ``summary.md``, ``manifest.json`` and
``plots/*.png``.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from drive_il.algos.base import Demos, config_dict
from drive_il.algos.reward.apprenticeship import (
    VARIANTS,
    Apprentice,
    ApprenticeshipConfig,
    train,
)
from drive_il.algos.reward.model import feature_columns
from drive_il.algos.reward.planner_policy import feature_expectations
from drive_il.bench.report import write_summary
from drive_il.cli import comma_names, exit_code
from drive_il.cli.common import write_text_atomic
from drive_il.cli.options import pairs
from drive_il.data.rollout import Episode, collect
from drive_il.envs import get_preset
from drive_il.errors import DriveILError
from drive_il.experts import available_experts, load_expert, load_spec
from drive_il.seeds import EVAL_SEED_BASE, eval_seeds
from drive_il.spaces import FEATURE_INDEX

LANES = ("lane_leftmost", "lane_middle", "lane_rightmost")
KINDS = ("mixture", "episode-mixture", "best")
"""Apprentice policies per run: the per-step mixture, Abbeel & Ng's per-episode mixture (its
held-out figures are the lambda-weighted means of its components' on the same seeds) and the
single closest policy."""
TARGETS = {"rel_distance": 0.05, "lane_tv": 0.1, "speed_rel": 0.05, "crash_ratio": 2.0}


def behaviour(
    eps: list[Episode], cfg: ApprenticeshipConfig, weights: np.ndarray | None = None
) -> dict[str, Any]:
    """Held-out metrics of a batch of episodes: per-episode figures (return, crash, mean speed,
    mu) averaged over episodes, per-step ones (lane shares, lane-change rate) pooled over their
    steps. ``weights`` (one per episode; default equal) make it the expectation under a
    mixture over episodes: lambda_k / n for each of component k's n episodes."""
    w = np.ones(len(eps)) if weights is None else np.asarray(weights, dtype=float)
    cols, scales = feature_columns(cfg.features), cfg.scales()
    per_step = np.array(
        [
            e.trajectory.features[:, [FEATURE_INDEX[n] for n in (*LANES, "lane_change")]].sum(0)
            for e in eps
        ]
    )
    steps = np.array([len(e.trajectory.features) for e in eps], dtype=float)
    pooled = (w @ per_step) / (w @ steps)
    mus = [feature_expectations([e.trajectory.features], cfg.gamma, cols, scales) for e in eps]

    def mean(key: str) -> float:
        return float(np.average([float(e.stats[key]) for e in eps], weights=w))

    return {
        "episodes": len(eps),
        "steps": int(steps.sum()),
        "return": mean("return"),
        "crash_rate": mean("crashed"),
        "mean_speed": mean("mean_speed"),
        "lane_change_rate": float(pooled[-1]),
        **{f"share_{n.removeprefix('lane_')}": float(x) for n, x in zip(LANES, pooled)},
        "mu": np.average(mus, axis=0, weights=w),
    }


def held_out_episodes(
    pol: Any,
    *,
    cache: dict[tuple[float, ...], list[Episode]],
    preset: str,
    seeds: list[int],
    workers: int,
    progress: bool,
) -> list[Episode]:
    """``pol`` rolled out on the held-out seeds. Planners with the same linear reward (and
    config) are the same policy, so their episodes are computed once through ``cache`` (the best
    single policy is also a component of the per-episode mixture)."""
    key = tuple(getattr(getattr(pol, "reward", None), "weights", ()))
    if key and key in cache:
        return cache[key]
    eps = collect(pol, preset, seeds, workers=workers, progress=progress)
    if key:
        cache[key] = eps
    return eps


def compare(app: dict[str, Any], exp: dict[str, Any]) -> dict[str, float]:
    la = np.array([app[f"share_{n.removeprefix('lane_')}"] for n in LANES])
    le = np.array([exp[f"share_{n.removeprefix('lane_')}"] for n in LANES])
    ce, ca = exp["crash_rate"], app["crash_rate"]
    return {
        "lane_tv": float(0.5 * np.abs(la - le).sum()),
        "speed_rel": float(abs(app["mean_speed"] - exp["mean_speed"]) / exp["mean_speed"]),
        "crash_ratio": float(ca / ce) if ce > 0 else (0.0 if ca == 0 else float("inf")),
        "heldout_rel_distance": float(
            np.linalg.norm(app["mu"] - exp["mu"]) / np.linalg.norm(exp["mu"])
        ),
    }


def config_from_args(args: argparse.Namespace) -> ApprenticeshipConfig:
    """The validated config of the flags (unscaled features unless ``--feature-scales``)."""
    try:
        scales = pairs(str(args.feature_scales))
    except argparse.ArgumentTypeError as e:
        raise DriveILError(f"--feature-scales: {e}") from None
    cfg = ApprenticeshipConfig(
        iterations=args.iterations,
        eps=args.eps,
        episodes=args.episodes,
        gamma=args.gamma,
        feature_scales=scales,
    )
    cfg.validate()
    return cfg


def cosine(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    return float(a @ b / (na * nb)) if na > 0 and nb > 0 else float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="reports/apprenticeship")
    ap.add_argument("--preset", default="tiny")
    ap.add_argument("--styles", default=",".join(available_experts()))
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--episodes", type=int, default=6, help="demos = rollouts per mu estimate")
    ap.add_argument("--iterations", type=int, default=8, help="cap on policies per run")
    ap.add_argument("--eval-episodes", type=int, default=8, help="held-out episodes per policy")
    ap.add_argument("--eps", type=float, default=ApprenticeshipConfig.eps)
    ap.add_argument("--gamma", type=float, default=ApprenticeshipConfig.gamma)
    ap.add_argument("--seed", type=int, default=0, help="first demo seed; algorithm seed")
    ap.add_argument(
        "--feature-scales",
        default="",
        help="NAME=S,...: feature NAME times S in mu and in the planner reward (collision=26)",
    )
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument(
        "--replot",
        action="store_true",
        help="only rebuild plots and summary.md from the tables already under --out",
    )
    args = ap.parse_args(argv)
    get_preset(args.preset)
    styles = list(comma_names(args.styles))
    variants: list[Any] = list(comma_names(args.variants))  # checked by the config's validate
    if not styles or not variants:
        raise DriveILError("--styles and --variants each need one or more names")
    if args.replot:
        return replot(Path(args.out), args)
    specs = {s: load_spec(s) for s in styles}
    base_cfg = config_from_args(args)  # bad flags fail before any directory or rollout
    for v in variants:
        dataclasses.replace(base_cfg, variant=v).validate()
    out = Path(args.out)
    (out / "plots").mkdir(parents=True, exist_ok=True)
    progress = not args.quiet
    demo_seeds = list(range(args.seed, args.seed + args.episodes))
    if demo_seeds[-1] >= EVAL_SEED_BASE:
        raise SystemExit("demo seeds must stay below EVAL_SEED_BASE")
    test_seeds = eval_seeds(args.eval_episodes, EVAL_SEED_BASE)
    t_all = time.perf_counter()

    rows: list[dict[str, Any]] = []
    iter_rows: list[dict[str, Any]] = []
    w_rows: list[dict[str, Any]] = []
    mus: dict[tuple[str, str], np.ndarray] = {}  # (style, policy) -> held-out mu
    configs: dict[str, Any] = {}
    walls: dict[str, float] = {}
    for style in styles:
        spec = specs[style]
        cfg0 = dataclasses.replace(
            base_cfg, planner=dataclasses.replace(spec.planner_config, temperature=0.0)
        )
        t0 = time.perf_counter()
        expert = load_expert(style)
        demos = [
            e.trajectory for e in collect(expert, args.preset, demo_seeds, workers=args.workers)
        ]
        exp_eval = behaviour(
            collect(expert, args.preset, test_seeds, workers=args.workers, progress=progress),
            cfg0,
        )
        walls[f"{style}/expert"] = time.perf_counter() - t0
        mus[(style, "expert")] = exp_eval["mu"]
        rows.append({"style": style, "policy": "expert", "variant": "", **exp_eval})
        # The expert's reward in the scaled features: w_E . phi = (w_E / s) . (s * phi).
        ew = np.array([spec.weights()[n] for n in cfg0.features]) / cfg0.scales()
        nc = np.array([n != "collision" for n in cfg0.features])
        for variant in variants:
            cfg = dataclasses.replace(cfg0, variant=variant)
            configs[f"{style}/{variant}"] = {**config_dict(cfg), "preset": args.preset}
            t0 = time.perf_counter()
            res = train(
                cfg,
                Demos(tuple(demos), expert=style, preset=args.preset),
                seed=args.seed,
                workers=args.workers,
                progress=progress,
            )
            app = Apprentice.from_model(res.model)
            walls[f"{style}/{variant}/train"] = res.train_time_s
            s = res.summary()
            for r in res.records:
                iter_rows.append(
                    {
                        "style": style,
                        "variant": variant,
                        "iteration": r["index"],
                        "distance": r["distance"],
                        "rel_distance": r["rel_distance"],
                        "margin": r["margin"],
                        "margin_after": r["margin_after"],
                        "hull_rel_distance": r["hull_distance"]
                        / np.linalg.norm(res.model["mu_expert"]),
                        "crash_rate": r["crash_rate"],
                        "lambda": float(app.lambdas[r["index"]]),
                        **{f"w_{n}": x for n, x in zip(cfg.features, r["w"])},
                    }
                )
            best = res.records[app.best]
            wb = np.asarray(best["w"]) / np.linalg.norm(best["w"])
            lam_w = app.lambdas @ np.array(
                [np.asarray(r["w"]) / np.linalg.norm(r["w"]) for r in res.records]
            )
            for label, w in (
                ("expert", ew / np.linalg.norm(ew)),
                ("best", wb),
                ("mixture_avg", lam_w),
            ):
                w_rows.append(
                    {
                        "style": style,
                        "variant": variant,
                        "which": label,
                        "cosine_to_expert": cosine(w, ew),
                        "cosine_wo_collision": cosine(w[nc], ew[nc]),
                        **{n: float(x) for n, x in zip(cfg.features, w)},
                    }
                )
            held_out: dict[tuple[float, ...], list[Episode]] = {}
            roll = functools.partial(
                held_out_episodes,
                cache=held_out,
                preset=args.preset,
                seeds=test_seeds,
                workers=args.workers,
                progress=progress,
            )
            for kind in KINDS:
                t1 = time.perf_counter()
                if kind == "episode-mixture":
                    comps = app.episode_mixture(f"app-{variant}:{style}")
                    eps = [e for _, pol in comps for e in roll(pol)]
                    lam = [lam / len(test_seeds) for lam, _ in comps for _ in test_seeds]
                    ev = behaviour(eps, cfg, weights=np.array(lam))
                else:
                    pol = (
                        app.mixture_policy(f"app-{variant}-mixture:{style}")
                        if kind == "mixture"
                        else app.best_policy(f"app-{variant}-best:{style}")
                    )
                    ev = behaviour(roll(pol), cfg)
                walls[f"{style}/{variant}/eval_{kind}"] = time.perf_counter() - t1
                mus[(style, f"{variant}-{kind}")] = ev["mu"]
                rows.append(
                    {
                        "style": style,
                        "policy": f"{variant}-{kind}",
                        "variant": variant,
                        **ev,
                        **compare(ev, exp_eval),
                        "train_rel_distance": s["best_rel_distance"]
                        if kind == "best"
                        else s["mixture_rel_distance"],
                        # the per-episode mixture's mu is exactly sum_k lambda_k mu_k
                        "train_measured_rel_distance": {
                            "mixture": s["mixture_measured_rel_distance"],
                            "episode-mixture": s["mixture_rel_distance"],
                        }.get(kind, s["best_rel_distance"]),
                        "iterations": s["iterations"],
                        "stop_reason": s["stop_reason"],
                        "components": 1 if kind == "best" else s["mixture_components"],
                        "cosine_w": cosine(wb if kind == "best" else lam_w, ew),
                        "cosine_w_wo_collision": cosine(
                            (wb if kind == "best" else lam_w)[nc], ew[nc]
                        ),
                    }
                )
            print(f"[bench] {style} {variant}: {s}", file=sys.stderr, flush=True)

    # -- confusion: each apprentice's held-out mu vs each expert's ----------------------------
    confusion: dict[str, pd.DataFrame] = {}
    for variant in variants:
        for kind in KINDS:
            m = pd.DataFrame(index=styles, columns=styles, dtype=float)
            for a in styles:
                for e in styles:
                    mu_e = mus[(e, "expert")]
                    m.loc[a, e] = np.linalg.norm(
                        mus[(a, f"{variant}-{kind}")] - mu_e
                    ) / np.linalg.norm(mu_e)
            m.index.name = "apprentice_of"
            confusion[f"{variant}-{kind}"] = m
            m.to_csv(out / f"confusion_{variant}-{kind}.csv")
    df = pd.DataFrame([{k: v for k, v in r.items() if k != "mu"} for r in rows])
    for row, d in zip(rows, df.index):
        for n, x in zip(base_cfg.features, row["mu"]):
            df.loc[d, f"mu_{n}"] = float(x)
    for key, m in confusion.items():
        for a in styles:
            sel = (df["style"] == a) & (df["policy"] == key)
            df.loc[sel, "nearest_expert"] = str(m.loc[a].astype(float).idxmin())
    df.to_csv(out / "results.csv", index=False)
    df.to_parquet(out / "results.parquet", index=False)
    it_df = pd.DataFrame(iter_rows)
    it_df.to_csv(out / "iterations.csv", index=False)
    w_df = pd.DataFrame(w_rows)
    w_df.to_csv(out / "weights.csv", index=False)
    wall = time.perf_counter() - t_all

    plots(out / "plots", df, it_df, confusion, styles, variants)
    text = summary_text(args, df, it_df, w_df, confusion, styles, variants, wall)
    manifest = {
        "script": "scripts/bench_apprenticeship.py",
        "argv": sys.argv[1:] if argv is None else argv,
        "configs": configs,
        "demo_seeds": demo_seeds,
        "eval_seeds": [test_seeds[0], test_seeds[-1]],
        "wall_times_s": walls,
        "total_wall_time_s": wall,
    }
    write_summary(out, text, manifest)
    print(text)
    return 0


def replot(out: Path, args: argparse.Namespace) -> int:
    """Rebuild plots and summary.md from results/iterations/weights/confusion CSVs."""
    manifest = json.loads((out / "manifest.json").read_text())
    df = pd.read_csv(out / "results.csv", keep_default_na=False, na_values=[""])
    it_df = pd.read_csv(out / "iterations.csv")
    w_df = pd.read_csv(out / "weights.csv")
    styles = list(dict.fromkeys(df["style"]))
    variants = [v for v in VARIANTS if (df["variant"] == v).any()]
    confusion = {
        f"{v}-{k}": pd.read_csv(out / f"confusion_{v}-{k}.csv", index_col=0)
        for v in variants
        for k in KINDS
        if (out / f"confusion_{v}-{k}.csv").is_file()
    }
    # The run's own settings, not this invocation's defaults.
    run_args = argparse.ArgumentParser()
    for a in ("--preset", "--episodes", "--iterations", "--eval-episodes", "--gamma", "--seed",
              "--feature-scales"):  # fmt: skip
        run_args.add_argument(a, default=getattr(args, a[2:].replace("-", "_")))
    known, _ = run_args.parse_known_args(manifest.get("argv", []))
    for a in ("episodes", "iterations", "eval_episodes", "seed"):
        setattr(known, a, int(getattr(known, a)))
    known.gamma = float(known.gamma)
    plots(out / "plots", df, it_df, confusion, styles, variants)
    text = summary_text(
        known, df, it_df, w_df, confusion, styles, variants, manifest["total_wall_time_s"]
    )
    write_text_atomic(out / "summary.md", text)
    return 0


def plots(
    d: Path,
    df: pd.DataFrame,
    it_df: pd.DataFrame,
    confusion: dict[str, pd.DataFrame],
    styles: list[str],
    variants: list[str],
) -> None:
    from drive_il.bench.figures import pyplot, save_figure

    plt = pyplot()

    # Distance per iteration.
    fig, axes = plt.subplots(1, len(styles), figsize=(3.2 * len(styles), 3), squeeze=False)
    for ax, style in zip(axes[0], styles):
        for variant, color in zip(variants, ("C0", "C1")):
            g = it_df[(it_df["style"] == style) & (it_df["variant"] == variant)]
            ax.plot(g["iteration"], g["rel_distance"], "o--", color=color, ms=3, alpha=0.6,
                    label=f"{variant}: pi_i")  # fmt: skip
            ax.plot(g["iteration"], g["hull_rel_distance"], "-", color=color,
                    label=f"{variant}: mixture")  # fmt: skip
        ax.axhline(TARGETS["rel_distance"], color="grey", lw=0.8, ls=":")
        ax.set_yscale("log")
        ax.set_title(style)
        ax.set_xlabel("iteration")
    axes[0][0].set_ylabel("||mu - mu_E|| / ||mu_E||")
    axes[0][-1].legend(fontsize=7)
    save_figure(fig, d / "distance.png", dpi=110)

    # Confusion heatmaps.
    keys = list(confusion)
    fig, axes = plt.subplots(1, len(keys), figsize=(3.8 * len(keys), 3.4), squeeze=False)
    for ax, key in zip(axes[0], keys):
        m = confusion[key].astype(float).to_numpy()
        im = ax.imshow(m, cmap="viridis_r")
        ax.set_xticks(range(len(styles)), styles, rotation=45, ha="right", fontsize=7)
        ax.set_yticks(range(len(styles)), styles, fontsize=7)
        for i in range(len(styles)):
            for j in range(len(styles)):
                ax.text(j, i, f"{m[i, j]:.2f}", ha="center", va="center", fontsize=6,
                        color="white" if m[i, j] > np.nanmedian(m) else "black")  # fmt: skip
        ax.set_title(key, fontsize=9)
        ax.set_xlabel("expert")
        ax.set_ylabel("apprentice of")
        fig.colorbar(im, ax=ax, fraction=0.046)
    save_figure(fig, d / "confusion.png", dpi=110)

    # Lane occupancy and behaviour.
    pols = ["expert"] + [
        f"{v}-{k}" for v in variants for k in KINDS if (df["policy"] == f"{v}-{k}").any()
    ]
    x = np.arange(len(styles))
    width = 0.8 / len(pols)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.2))
    for j, pol in enumerate(pols):
        g = df[df["policy"] == pol].set_index("style").reindex(styles)
        bottom = np.zeros(len(styles))
        for lane, color in zip(("leftmost", "middle", "rightmost"), ("C2", "C4", "C3")):
            v = g[f"share_{lane}"].to_numpy()
            axes[0].bar(x + j * width, v, width, bottom=bottom, color=color,
                        edgecolor="black", lw=0.3, label=lane if j == 0 else None)  # fmt: skip
            bottom += v
        axes[1].bar(x + j * width, g["mean_speed"], width, label=pol)
        axes[2].bar(x + j * width, g["crash_rate"], width, label=pol)
    for ax, title in zip(axes, ("lane occupancy (bars as in the crash-rate legend)",
                                "mean speed [m/s]", "crash rate")):  # fmt: skip
        ax.set_xticks(x + 0.4 - width / 2, styles, rotation=30, fontsize=8)
        ax.set_title(title, fontsize=8)
    axes[0].legend(fontsize=7)
    axes[1].set_ylim(15, None)
    axes[2].legend(fontsize=6)
    save_figure(fig, d / "behaviour.png", dpi=110)


def _md(df: pd.DataFrame, floatfmt: str = ".3f") -> str:
    df = df.copy()
    for c in ("iterations", "components", "iteration"):
        if c in df:
            df[c] = df[c].astype("Int64")
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        cells = [format(v, floatfmt) if isinstance(v, float) else str(v) for v in r]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def summary_text(
    args: argparse.Namespace,
    df: pd.DataFrame,
    it_df: pd.DataFrame,
    w_df: pd.DataFrame,
    confusion: dict[str, pd.DataFrame],
    styles: list[str],
    variants: list[str],
    wall: float,
) -> str:
    app = df[df["policy"] != "expert"].copy()
    app["own_nearest"] = app["nearest_expert"] == app["style"]
    cols = ["style", "policy", "iterations", "stop_reason", "components", "train_rel_distance",
            "train_measured_rel_distance", "heldout_rel_distance", "nearest_expert", "lane_tv",
            "speed_rel", "crash_rate", "crash_ratio", "lane_change_rate", "mean_speed",
            "cosine_w", "cosine_w_wo_collision"]  # fmt: skip
    exp = df[df["policy"] == "expert"][
        ["style", "return", "crash_rate", "mean_speed", "lane_change_rate", "share_leftmost",
         "share_middle", "share_rightmost"]
    ]  # fmt: skip
    passes = {
        "training rel. distance <= 0.05": (app["train_rel_distance"] <= 0.05),
        "nearest its own expert (held-out mu)": app["own_nearest"],
        "lane TV <= 0.1": app["lane_tv"] <= TARGETS["lane_tv"],
        "speed within 5%": app["speed_rel"] <= TARGETS["speed_rel"],
        "crash rate <= 2x expert": app["crash_ratio"] <= TARGETS["crash_ratio"],
    }
    lines = [
        "# Apprenticeship learning (Abbeel & Ng 2004)",
        "",
        f"Preset `{args.preset}`; {args.episodes} greedy expert demonstrations per style (seeds "
        f"{args.seed}..{args.seed + args.episodes - 1}); every mu estimate rolls out on the same "
        f"seeds (paired); at most {args.iterations} policies per run; gamma {args.gamma}; "
        f"feature scales: {args.feature_scales or 'none'} (mu, distances and w are in the "
        "scaled features); "
        f"held-out evaluation on {args.eval_episodes} seeds from {EVAL_SEED_BASE}. Wall time "
        f"{wall:.0f} s.",
        "",
        "All policies are the same TTC planner (value iteration + 3-step lookahead, the expert's "
        "settings) with different linear rewards; no crash veto. `mixture` is the per-step "
        "mixture sum_i lambda_i pi_i(a|s) (what OPE sees); `episode-mixture` is Abbeel & Ng's "
        "mixture, one pi_i drawn per episode with probability lambda_i: its held-out figures are "
        "the lambda-weighted means of its components' on the same held-out seeds (the exact "
        "expectation over the draw). `train_rel_distance` of both mixtures is Abbeel & Ng's "
        "value ||sum lambda_i mu_i - mu_E|| / ||mu_E||, `train_measured_rel_distance` the "
        "per-step mixture's measured value on the training seeds. `best` is the single pi_i "
        "closest to mu_E.",
        "",
        "## Targets (count of apprentice policies meeting each)",
        "",
    ]
    for name, ok in passes.items():
        per = ", ".join(
            f"{p}: {int(ok[app['policy'] == p].sum())}/{int((app['policy'] == p).sum())}"
            for p in app["policy"].unique()
        )
        lines.append(f"- {name}: {per}")
    lines += [
        "",
        "Crash ratio is apprentice / expert crash rate (inf when the expert never crashed "
        "and the apprentice did; 0 when neither crashed). With few held-out episodes these are "
        "coarse: one crash in "
        f"{args.eval_episodes} episodes is {1 / args.eval_episodes:.2f}.",
        "",
        "## Apprentices vs experts (held-out)",
        "",
        _md(app[cols]),
        "",
        "## Experts (held-out)",
        "",
        _md(exp),
        "",
        "## Style confusion (relative distance of held-out mu; rows: apprentice, cols: expert)",
        "",
    ]
    for key, m in confusion.items():
        t = m.astype(float).reset_index()
        lines += [f"### {key}", "", _md(t), ""]
    lines += [
        "## Recovered reward weights (unit norm, feature subset) vs the expert's",
        "",
        _md(w_df),
        "",
        "## Distance per iteration",
        "",
        _md(
            it_df[
                [
                    "style",
                    "variant",
                    "iteration",
                    "rel_distance",
                    "hull_rel_distance",
                    "margin_after",
                    "crash_rate",
                    "lambda",
                ]
            ]
        ),  # fmt: skip
        "",
        "Plots: `plots/distance.png`, `plots/confusion.png`, `plots/behaviour.png`.",
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(exit_code(main, "bench_apprenticeship"))
