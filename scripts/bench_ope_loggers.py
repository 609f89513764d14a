"""Off-policy evaluation from a log of several loggers: ranking, balance vs own weighting, and
the high-confidence lower bounds, on driving and on a tabular MDP.

    python scripts/bench_ope_loggers.py --pool DIR --truth CSV [--truth-model PATH=CSV ...]
        --out reports/ope-loggers [--logs 5] [--bound-logs 100] [--delta 0.05]

``--pool`` is a log written by ``drive-il log --logger ... --record ...``; its loggers and
recorded policies are candidates read off the log, and each ``--candidate POLICY`` adds one whose
distributions at the logged states come from one re-simulation of the pool (a planner-based
model that was not recorded while logging). ``--truth`` is a CSV of
on-policy truths with columns ``policy, truth, truth_se`` (e.g. the one ``bench_ope.py`` wrote on
evaluation seeds); ``--truth-model PATH=CSV`` adds a model's truth from the per-episode CSV of
``drive-il eval PATH --csv CSV`` (mean and standard error of ``return``).

Driving logs: log k is the k-th disjoint block of ``--log-episodes`` episodes of the pools
(independent logs) while there is one; the logs after that are drawn with replacement from the
whole pool (episodes resampled, as a bootstrap would), and the summary says how many of each
there were. The bounds' coverage over ``--bound-logs`` logs of ``--bound-episodes`` episodes
is over logs resampled from the pool (with ``--independent-bounds``: drawn as the estimates'
logs, the independent ones' coverage apart); resampled, it is coverage conditional on the
pool, and the tabular part measures it over fully independent logs, against the exact value.
Writes under ``--out``: summary.md, CSV tables, plots/*.png, manifest.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from drive_il.bench.figures import pyplot, save_figure
from drive_il.bench.report import write_summary
from drive_il.cli import comma_names, exit_code
from drive_il.errors import DriveILError, one_of
from drive_il.ope import ranking
from drive_il.ope import tabular as tb
from drive_il.ope.bounds import BOUNDS, check_delta, lower_bounds, weight_bound
from drive_il.ope.loggers import LoggerLog, load_logger_log, target_dists_on_log
from drive_il.ope.mixture import WEIGHTINGS, estimate_loggers, logger_log_weights
from drive_il.ope.model_based import knn_model_value
from drive_il.ope.offline import evaluate_logged, logged_bounds

plt = pyplot()


# =============================================================================== driving
def read_truth(path: Path, models: list[str]) -> pd.DataFrame:
    """policy, truth, truth_se, truth_episodes: the CSV of truths plus each model's eval CSV."""
    truth = pd.read_csv(path)[["policy", "truth", "truth_se", "truth_episodes"]]
    rows = []
    for item in models:
        spec, _, csv = item.rpartition("=")
        rets = pd.read_csv(csv)["return"].to_numpy(dtype=float)
        rows.append(
            {
                "policy": spec,
                "truth": float(rets.mean()),
                "truth_se": float(rets.std(ddof=1) / np.sqrt(len(rets))),
                "truth_episodes": len(rets),
            }
        )
    return pd.concat([truth, pd.DataFrame(rows)], ignore_index=True)


def independent_logs(size: int, n: int) -> int:
    """How many disjoint blocks of n episodes a pool of ``size`` holds: the logs
    :func:`log_indices` draws independently."""
    return size // n


def log_indices(size: int, n: int, k: int) -> list[int]:
    """Episodes of log k: the k-th disjoint block of n episodes of the pool while there is one
    (independent logs), then n episodes drawn from the whole pool with replacement."""
    if k < independent_logs(size, n):
        return list(range(k * n, (k + 1) * n))
    return np.random.default_rng([7, k]).integers(0, size, n).tolist()


def concat(pools: list[LoggerLog]) -> LoggerLog:
    """One log of the episodes of logs with the same loggers, shares and recorded policies."""
    first = pools[0]
    for other in pools[1:]:
        same = other.specs == first.specs and other.recorded == first.recorded
        if not same or not np.array_equal(other.shares, first.shares):
            raise DriveILError("the pools differ in their loggers, shares or recorded policies")

    def cat(name: str) -> list[Any]:
        return [x for p in pools for x in getattr(p, name)]

    return dataclasses.replace(
        first,
        trajectories=cat("trajectories"),
        logger=np.concatenate([p.logger for p in pools]),
        logger_probs=cat("logger_probs"),
        action_classes=cat("action_classes"),
        recorded_probs=cat("recorded_probs") if first.recorded else None,
    )


def driving_estimates(
    pool: LoggerLog,
    dists: dict[str, list[np.ndarray]],
    truth: pd.DataFrame,
    logs: int,
    n: int,
    fqe_features: str,
    model_k: int,
    weightings: Sequence[str] = WEIGHTINGS,
) -> pd.DataFrame:
    """One row per (log, weighting, policy, estimator): value, CI, ESS/n, truth, error; the
    model-based estimate as weighting and estimator ``model``."""
    rows = []
    by_policy = truth.set_index("policy")
    for k in range(logs):
        idx = log_indices(len(pool.trajectories), n, k)
        log = pool.subset(idx)
        obs = [tr.obs[:-1] for tr in log.trajectories]
        acts = [tr.acts for tr in log.trajectories]
        rews = [tr.rews for tr in log.trajectories]
        for spec, d in dists.items():
            sub = [d[i] for i in idx]
            t = float(by_policy.loc[spec, "truth"])
            v = knn_model_value(obs, acts, rews, sub, classes=log.action_classes, k=model_k)
            rows.append(
                {"log": k, "weighting": "model", "policy": spec, "estimator": "model",
                 "value": v, "ci_lo": np.nan, "ci_hi": np.nan, "ess_over_n": np.nan,
                 "truth": t, "truth_se": float(by_policy.loc[spec, "truth_se"]),
                 "abs_error": abs(v - t), "rel_error": abs(v - t) / abs(t),
                 "ci_covers_truth": False}
            )  # fmt: skip
            for weighting in weightings:
                df = evaluate_logged(
                    log, sub, weighting=weighting, fqe_features=fqe_features,
                    on_uncovered="report", n_bootstrap=200, seed=k,
                )  # fmt: skip
                for rec in df.to_dict("records"):
                    rows.append(
                        {
                            "log": k,
                            "weighting": weighting,
                            "policy": spec,
                            **rec,
                            "truth": t,
                            "truth_se": float(by_policy.loc[spec, "truth_se"]),
                            "abs_error": abs(rec["value"] - t),
                            "rel_error": abs(rec["value"] - t) / abs(t),
                            "ci_covers_truth": bool(rec["ci_lo"] <= t <= rec["ci_hi"]),
                        }
                    )
    return pd.DataFrame(rows)


def selection(est: pd.DataFrame, low: float, high: float) -> pd.DataFrame:
    """DOPE scores per (log, weighting, estimator) on values normalized by (low, high)."""
    rows = []
    for (k, weighting), g in est.groupby(["log", "weighting"], sort=False):
        norm = g.assign(
            value=(g["value"] - low) / (high - low), truth=(g["truth"] - low) / (high - low)
        )
        for r in ranking.selection_table(norm.to_dict("records")):
            rows.append({"log": k, "weighting": weighting, **r})
    return pd.DataFrame(rows)


def side_by_side(est: pd.DataFrame, single: pd.DataFrame, low: float, high: float) -> pd.DataFrame:
    """Selection scores, mean over logs, of the single-logger logs (``single``: the per-log
    estimates of ``bench_ope.py``) and of the several-logger logs (balance heuristic), on the
    candidates both evaluated."""
    common = sorted(set(est["policy"]) & set(single["policy"]))
    both = [
        single[single["policy"].isin(common)].assign(weighting="one logger"),
        est[est["policy"].isin(common) & (est["weighting"] == "balance")].assign(
            weighting="several loggers, balance"
        ),
    ]
    sel = selection(pd.concat(both, ignore_index=True), low, high)
    return (
        sel.groupby(["weighting", "estimator"], sort=False)
        .agg(
            logs=("log", "nunique"),
            policies=("policies", "first"),
            spearman=("spearman", "mean"),
            regret_at_1=("regret_at_1", "mean"),
            normalized_abs_error=("normalized_abs_error", "mean"),
        )
        .reset_index()
    )


def driving_bounds(
    pool: LoggerLog,
    dists: dict[str, list[np.ndarray]],
    truth: pd.DataFrame,
    reps: int,
    n: int,
    delta: float,
    independent: bool = False,
) -> pd.DataFrame:
    """One row per (rep, policy, bound): the lower bound on a log resampled from the pool, or,
    with ``independent``, on the logs :func:`log_indices` draws (disjoint blocks first); the
    column ``independent`` says whether the rep's log shares no episode with another's."""
    by_policy = truth.set_index("policy")
    rows = []
    size = len(pool.trajectories)
    for rep in range(reps):
        if independent:
            idx = log_indices(size, n, rep)
        else:
            idx = np.random.default_rng([11, rep]).integers(0, size, n).tolist()
        disjoint = independent and rep < independent_logs(size, n)
        log = pool.subset(idx)
        for spec, d in dists.items():
            sub = [d[i] for i in idx]
            for b in logged_bounds(log, sub, delta, target_spec=spec, n_bootstrap=500, seed=rep):
                rows.append(
                    {"rep": rep, "policy": spec, "bound": b.name, "lower": b.lower,
                     "truth": float(by_policy.loc[spec, "truth"]), "independent": disjoint}
                )  # fmt: skip
    return pd.DataFrame(rows)


def bound_summary(raw: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """Coverage (share of logs with lower <= truth, nan bounds left out) and width (truth -
    lower), mean over logs; where some logs are independent (column ``independent``), their
    count and coverage too."""
    ok = raw.dropna(subset=["lower"])
    g = ok.assign(below=ok["lower"] <= ok["truth"], width=ok["truth"] - ok["lower"])
    out = (
        g.groupby(keys, sort=False)
        .agg(logs=("below", "size"), coverage=("below", "mean"), width=("width", "mean"))
        .reset_index()
    )
    if "independent" in g and g["independent"].any():
        ind = g[g["independent"]].groupby(keys, sort=False)["below"]
        out = out.merge(
            ind.agg(independent_logs="size", independent_coverage="mean").reset_index(),
            on=keys,
            how="left",
        )
    return out


# =============================================================================== tabular
def tabular_part(
    reps: int, n: int, delta: float, weightings: Sequence[str] = WEIGHTINGS
) -> dict[str, pd.DataFrame]:
    """Independent logs of a 3-logger mixture on a random MDP (H = 10): each weighting's error
    per target and estimator against the exact value, and the bounds' coverage and width."""
    mdp = tb.random_mdp(seed=3, n_states=4, n_actions=3, horizon=10, max_terminate=0.1)
    loggers = [tb.random_policy(seed=k, n_states=4, n_actions=3, min_prob=0.1) for k in (1, 2, 3)]
    shares = [0.5, 0.25, 0.25]
    targets = {
        "logger 0": loggers[0],
        "logger 2": loggers[2],
        "0.7 logger 0 + 0.3 logger 2": 0.7 * loggers[0] + 0.3 * loggers[2],
        "uniform": np.full_like(loggers[0], 1.0 / 3),
    }
    err_rows, bound_rows = [], []
    for name, target in targets.items():
        truth = tb.exact_value(mdp, target)
        rho = [float(np.max(target / p)) for p in loggers]
        high = mdp.horizon * float(mdp.rewards.max()) * weight_bound(shares, rho, mdp.horizon)
        for rep in range(reps):
            b = tb.sample_loggers(mdp, loggers, shares, target, n, seed=1000 + rep)
            for weighting in weightings:
                for est in ("is", "pdis", "wis", "wpdis"):
                    res = estimate_loggers(
                        b.rewards, b.logger_probs, b.target_probs, shares=shares,
                        logger=b.logger, weighting=weighting, estimator=est, n_bootstrap=0,
                    )  # fmt: skip
                    err_rows.append(
                        {"target": name, "weighting": weighting, "estimator": est,
                         "error": res.value - truth}
                    )  # fmt: skip
            log_w = logger_log_weights(b.logger_probs, b.target_probs, shares)
            for bd in lower_bounds(b.rewards, log_w, delta, high=high, n_bootstrap=500, seed=rep):
                bound_rows.append(
                    {"target": name, "bound": bd.name, "lower": bd.lower, "truth": truth}
                )
    err = pd.DataFrame(err_rows)
    rmse = (
        err.groupby(["target", "estimator", "weighting"], sort=False)["error"]
        .agg(rmse=lambda e: float(np.sqrt(np.mean(e**2))), bias="mean")
        .reset_index()
    )
    return {"rmse": rmse, "bounds": bound_summary(pd.DataFrame(bound_rows), ["target", "bound"])}


# =============================================================================== plots
def _short(policy: str) -> str:
    return Path(policy).stem if policy.endswith(".pt") else policy.replace("expert:", "")


def against_own(est: pd.DataFrame) -> pd.DataFrame:
    """Per (weighting other than own, estimator): on how many candidates the mean absolute
    error over logs exceeds own weighting's, and on how many of those the paired difference
    (same log, same candidate) is more than 2 standard errors above 0 (its SE is the spread of
    the per-log differences over sqrt(logs))."""
    wide = est[est["weighting"] != "model"].pivot_table(
        index=["policy", "estimator", "log"], columns="weighting", values="abs_error"
    )
    rows = []
    for weighting in [w for w in WEIGHTINGS if w != "own" and w in wide.columns]:
        diff = (wide[weighting] - wide["own"]).groupby(level=["estimator", "policy"], sort=False)
        stats = pd.DataFrame({"mean": diff.mean(), "se": diff.std(ddof=1) / np.sqrt(diff.count())})
        for name, g in stats.groupby(level="estimator", sort=False):
            worse = g[g["mean"] > 0]
            rows.append(
                {
                    "weighting": weighting,
                    "estimator": name,
                    "candidates": len(g),
                    "at_most_own": len(g) - len(worse),
                    "worse": len(worse),
                    "worse_by_2se": int((worse["mean"] > 2 * worse["se"]).sum()),
                    "worse_on": ", ".join(
                        f"{_short(str(p))} {m:+.2f} ± {e:.2f}"
                        for (_, p), m, e in zip(worse.index, worse["mean"], worse["se"])
                    ),
                }
            )
    return pd.DataFrame(rows)


def plot_scatter(est: pd.DataFrame, single: pd.DataFrame | None, path: Path) -> Path:
    """Estimate against truth with the diagonal and 95 % intervals: the single-logger log's
    WPDIS and WDR beside the several-logger log's (balance heuristic), log 0."""
    panels: list[tuple[str, pd.DataFrame]] = []
    if single is not None:
        for e in ("wpdis", "wdr"):
            panels.append((f"one logger (expert@0.3): {e}", single[single["estimator"] == e]))
    g0 = est[(est["log"] == 0) & (est["weighting"] == "balance")]
    for e in ("wpdis", "wdr"):
        panels.append((f"six loggers, balance: {e}", g0[g0["estimator"] == e]))
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 4.2), squeeze=False)
    lo = min(float(p["truth"].min()) for _, p in panels) - 2
    hi = max(float(p["truth"].max()) for _, p in panels) + 3
    for ax, (title, g) in zip(axes[0], panels):
        yerr = np.vstack([g["value"] - g["ci_lo"], g["ci_hi"] - g["value"]]).clip(min=0)
        ax.errorbar(g["truth"], g["value"], yerr=yerr, xerr=1.96 * g["truth_se"], fmt="o", ms=4)
        for _, r in g.iterrows():
            ax.annotate(_short(str(r["policy"])), (r["truth"], r["value"]), fontsize=6)
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
        ax.set(title=title, xlabel="on-policy truth", ylabel="estimate", xlim=(lo, hi))
        ax.set_ylim(lo, hi + 5)
    save_figure(fig, path, dpi=110)
    return path


def model_vs_wdr(est: pd.DataFrame) -> pd.DataFrame:
    """Per candidate, mean over logs: the balance weights' ESS/n, and the model-based and WDR
    (balance) estimates with their relative errors."""
    g = est[(est["estimator"] == "model") | ((est["estimator"] == "wdr") & (est["weighting"] ==
            "balance"))]  # fmt: skip
    ess = (
        est[(est["weighting"] == "balance") & (est["estimator"] == "wdr")]
        .groupby("policy", sort=False)["ess_over_n"]
        .mean()
    )
    wide = g.pivot_table(index="policy", columns="estimator", values=["value", "rel_error"],
                         sort=False)  # fmt: skip
    wide.columns = [f"{e}_{v}" for v, e in wide.columns]
    out = wide.join(est.groupby("policy", sort=False)["truth"].first()).join(ess)
    out["covered"] = out["ess_over_n"] >= 0.1
    cols = ["truth", "ess_over_n", "covered", "model_value", "model_rel_error", "wdr_value",
            "wdr_rel_error"]  # fmt: skip
    return out[cols].reset_index()


def plot_model(table: pd.DataFrame, path: Path) -> Path:
    """The model-based estimate and WDR (balance) against the truth, with the diagonal;
    filled markers where the log covers the candidate (ESS/n >= 0.1)."""
    fig, ax = plt.subplots(figsize=(5.5, 5))
    for col, marker, label in (("model_value", "s", "model"), ("wdr_value", "o", "wdr")):
        for cov, fill in ((True, None), (False, "none")):
            g = table[table["covered"] == cov]
            ax.scatter(g["truth"], g[col], marker=marker, facecolors=fill,
                       edgecolors=f"C{0 if label == 'model' else 1}",
                       c=None if fill else f"C{0 if label == 'model' else 1}",
                       label=f"{label} ({'covered' if cov else 'ESS/n < 0.1'})")  # fmt: skip
    for _, r in table.iterrows():
        ax.annotate(_short(str(r["policy"])), (r["truth"], r["model_value"]), fontsize=6)
    lo, hi = float(table["truth"].min()) - 2, float(table["truth"].max()) + 2
    ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
    ax.set(xlabel="on-policy truth", ylabel="estimate (mean over logs)", xlim=(lo, hi))
    ax.legend(fontsize=7)
    save_figure(fig, path, dpi=110)
    return path


def plot_bounds(summary: pd.DataFrame, path: Path, key: str) -> Path:
    """Coverage and mean width of each bound, per candidate."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.5))
    names = list(dict.fromkeys(summary[key]))
    x = np.arange(len(names))
    for j, b in enumerate(BOUNDS):
        g = summary[summary["bound"] == b].set_index(key).reindex(names)
        a1.bar(x + 0.2 * j - 0.3, g["coverage"], width=0.2, label=b)
        a2.bar(x + 0.2 * j - 0.3, g["width"], width=0.2, label=b)
    a1.axhline(0.95, color="k", ls="--", lw=0.8)
    a1.set(ylabel="coverage (lower <= truth)", ylim=(0, 1.05))
    a2.set(ylabel="mean width (truth - lower)", yscale="symlog")
    for a in (a1, a2):
        a.set_xticks(x, [_short(n) for n in names], rotation=60, ha="right", fontsize=7)
        a.legend(fontsize=7)
    save_figure(fig, path, dpi=110)
    return path


# =============================================================================== main
def md(df: pd.DataFrame, fmt: str = ".3f") -> str:
    return df.to_markdown(index=False, floatfmt=fmt)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--pool", type=Path, action="append", required=True, help="repeatable")
    p.add_argument("--truth", type=Path, required=True)
    p.add_argument("--truth-model", action="append", default=[], metavar="PATH=CSV")
    p.add_argument(
        "--candidate", action="append", default=[], metavar="POLICY",
        help="a further target, re-simulated on the pool (repeatable; its truth by --truth-model)",
    )  # fmt: skip
    p.add_argument("--workers", type=int, default=1, help="processes of the re-simulation")
    p.add_argument("--single", type=Path, default=None, help="single-logger driving_estimates.csv")
    p.add_argument(
        "--single-all", type=Path, default=None, help="single-logger driving_estimates_all_logs.csv"
    )
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--logs", type=int, default=5)
    p.add_argument("--log-episodes", type=int, default=200)
    p.add_argument("--bound-logs", type=int, default=100)
    p.add_argument("--bound-episodes", type=int, default=200)
    p.add_argument(
        "--independent-bounds", action="store_true",
        help="draw the bounds' logs as the estimates' (disjoint blocks of the pool first, then "
        "resampled) instead of all resampled, and report the independent ones' coverage apart",
    )  # fmt: skip
    p.add_argument("--tabular-logs", type=int, default=500)
    p.add_argument("--delta", type=float, default=0.05)
    p.add_argument("--fqe-features", default="action")
    p.add_argument("--model-k", type=int, default=5, help="neighbours of the model-based estimate")
    p.add_argument(
        "--weightings",
        type=comma_names,
        default=list(WEIGHTINGS),
        help=f"comma-separated, among {', '.join(WEIGHTINGS)} (own is always included: the "
        "tables compare with it); default all",
    )
    args = p.parse_args(argv)
    return exit_code(lambda: run(args, argv if argv is not None else sys.argv[1:]))


def run(args: argparse.Namespace, argv: list[str]) -> int:
    delta = check_delta(args.delta)
    for w in args.weightings:
        one_of(w, WEIGHTINGS, "weighting")
    weightings = [w for w in WEIGHTINGS if w in {*args.weightings, "own"}]
    if min(args.logs, args.bound_logs, args.tabular_logs, args.workers) < 1:
        raise DriveILError("--logs, --bound-logs, --tabular-logs and --workers must be >= 1")
    from drive_il.policies import check_policy_spec, load_policy

    for spec in args.candidate:
        check_policy_spec(spec)
    out = args.out
    (out / "plots").mkdir(parents=True, exist_ok=True)
    times: dict[str, float] = {}
    t0 = time.perf_counter()
    loaded = [load_logger_log(path) for path in args.pool]
    pool, meta = concat([log for log, _ in loaded]), loaded[0][1]
    seeds = [tr.seed for tr in pool.trajectories]
    if len(set(seeds)) != len(seeds):
        raise DriveILError("the pools share episode seeds: they are not independent")
    truth = read_truth(args.truth, args.truth_model)
    extra = [s for s in args.candidate if s not in {*pool.specs, *pool.recorded}]
    specs = [*pool.specs, *pool.recorded, *extra]
    missing = [s for s in specs if s not in set(truth["policy"])]
    if missing:
        raise DriveILError(f"no truth for {missing}")
    truth = truth[truth["policy"].isin(specs)].reset_index(drop=True)
    policies = [None] * (len(specs) - len(extra)) + [load_policy(s) for s in extra]
    dists = dict(
        zip(specs, target_dists_on_log(pool, specs, policies, preset="fast", workers=args.workers))
    )
    est = driving_estimates(
        pool, dists, truth, args.logs, args.log_episodes, args.fqe_features, args.model_k,
        weightings,
    )  # fmt: skip
    times["estimates"] = time.perf_counter() - t0
    low = float(truth.set_index("policy").loc["random", "truth"])
    high = float(truth["truth"].max())
    sel = selection(est, low, high)
    t0 = time.perf_counter()
    braw = driving_bounds(
        pool, dists, truth, args.bound_logs, args.bound_episodes, delta, args.independent_bounds
    )
    times["bounds"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    tab = tabular_part(args.tabular_logs, 200, delta, weightings)
    times["tabular"] = time.perf_counter() - t0

    est.to_csv(out / "driving_estimates.csv", index=False)
    sel.to_csv(out / "driving_selection.csv", index=False)
    bsum = bound_summary(braw, ["policy", "bound"])
    bsum.to_csv(out / "driving_bounds.csv", index=False)
    truth.to_csv(out / "driving_truth.csv", index=False)
    tab["rmse"].to_csv(out / "tabular_rmse.csv", index=False)
    tab["bounds"].to_csv(out / "tabular_bounds.csv", index=False)
    single = pd.read_csv(args.single) if args.single else None
    side = None
    if args.single_all:
        side = side_by_side(est, pd.read_csv(args.single_all), low, high)
        side.to_csv(out / "driving_side_by_side.csv", index=False)
    plot_scatter(est, single, out / "plots" / "estimate_vs_truth.png")
    plot_bounds(bsum, out / "plots" / "driving_bounds.png", "policy")
    mvw = model_vs_wdr(est)
    mvw.to_csv(out / "driving_model_vs_wdr.csv", index=False)
    plot_model(mvw, out / "plots" / "model_vs_wdr.png")
    plot_bounds(tab["bounds"], out / "plots" / "tabular_bounds.png", "target")
    text = summary_text(argv, pool, truth, est, sel, side, mvw, bsum, tab, times, args.log_episodes)
    write_summary(out, text, {"argv": argv, "pool": meta, "times_s": times})
    return 0


def bound_logs_line(bsum: pd.DataFrame) -> str:
    """How the bounds' logs were drawn, from :func:`bound_summary`'s columns."""
    logs = int(bsum["logs"].max())
    if "independent_logs" not in bsum:
        return f"{logs} logs resampled with replacement from the pool."
    ind = int(bsum["independent_logs"].max())
    return (
        f"{logs} logs: the first {ind} independent (disjoint blocks of the pool; their coverage "
        f"in `independent_coverage`), {logs - ind} resampled with replacement from the pool."
    )


def summary_text(
    argv: list[str],
    pool: LoggerLog,
    truth: pd.DataFrame,
    est: pd.DataFrame,
    sel: pd.DataFrame,
    side: pd.DataFrame | None,
    mvw: pd.DataFrame,
    bsum: pd.DataFrame,
    tab: dict[str, pd.DataFrame],
    times: dict[str, float],
    n: int,
) -> str:
    logs = int(est["log"].nunique())
    independent = min(logs, independent_logs(len(pool.trajectories), n))
    mean_sel = (
        sel.groupby(["weighting", "estimator"], sort=False)
        .agg(
            spearman=("spearman", "mean"),
            spearman_min=("spearman", "min"),
            regret_at_1=("regret_at_1", "mean"),
            regret_at_1_max=("regret_at_1", "max"),
            regret_at_5=("regret_at_5", "mean"),
            normalized_abs_error=("normalized_abs_error", "mean"),
        )
        .reset_index()
    )
    per_target = (
        est.groupby(["policy", "weighting", "estimator"], sort=False)
        .agg(
            truth=("truth", "first"),
            mean=("value", "mean"),
            std=("value", "std"),
            abs_error=("abs_error", "mean"),
            ess_over_n=("ess_over_n", "mean"),
        )
        .reset_index()
    )
    wide = per_target.pivot_table(
        index=["policy", "estimator"], columns="weighting", values="abs_error", sort=False
    ).reset_index()
    loggers = pool.metadata()["loggers"]
    lines = [
        "# Off-policy evaluation from several loggers",
        "",
        f"Command: `python scripts/bench_ope_loggers.py {' '.join(argv)}`",
        "",
        f"Pool: {len(pool.trajectories)} episodes (seeds {min(t.seed for t in pool.trajectories)}"
        f"..{max(t.seed for t in pool.trajectories)}), loggers "
        + ", ".join(f"`{r['policy']}` {r['share']:g} ({r['episodes']} ep.)" for r in loggers)
        + "; recorded (never drive): "
        + ", ".join(f"`{s}`" for s in pool.recorded),
        "",
        f"Logs: {independent} independent (disjoint blocks of {n} episodes), "
        f"{logs - independent} resampled with replacement from the pool.",
        "",
        "## Truth",
        "",
        md(truth),
        "",
        "## Selection (values normalized by random and the best truth), mean over logs",
        "",
        md(mean_sel),
        "",
        *(
            [
                "## One logger beside several, on the candidates both evaluated (mean over logs)",
                "",
                md(side),
                "",
            ]
            if side is not None
            else []
        ),
        "## Per target, mean absolute error over logs: balance vs own",
        "",
        md(wide),
        "",
        "## Against own weighting: candidates where the error is larger (paired over logs, "
        "difference ± its standard error)",
        "",
        md(against_own(est)),
        "",
        "## The model-based estimate beside WDR (balance), mean over logs",
        "",
        md(mvw),
        "",
        "## Per target, estimates over logs",
        "",
        md(per_target),
        "",
        "## Lower bounds on driving",
        "",
        bound_logs_line(bsum),
        "",
        md(bsum),
        "",
        "## Tabular: RMSE of each weighting over independent logs",
        "",
        md(tab["rmse"]),
        "",
        "## Tabular: lower bounds over independent logs",
        "",
        md(tab["bounds"]),
        "",
        "Wall times (s): " + ", ".join(f"{k} {v:.0f}" for k, v in times.items()),
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
