"""Off-policy evaluation benchmark: accuracy on driving, estimator statistics on a tabular MDP.

    python scripts/bench_ope.py --out reports/ope [--episodes 200] [--truth-episodes 200]
        [--preset fast] [--temperature 0.05] [--epsilon E]
        [--targets expert:fast,expert:fast@0.1,random] [--models model.pt ...]
        [--logs 1] [--skip-driving | --skip-tabular] [--reps 200] [--quiet]

(a) Driving. The behavior is the expert softmax at ``--temperature`` (epsilon-greedy with
    ``--epsilon`` alone; with both, the softmax mixed with a uniform share), logged for
    ``--episodes`` episodes on the logging seed range (``drive_il.seeds.LOG_SEED_BASE``
    upwards). Each target (by default the expert greedy, at several temperatures and
    epsilon-greedy at several epsilons, and random; plus ``--models``) gets every estimator's
    value, 95% bootstrap interval and ESS/n, against an on-policy Monte Carlo truth on the
    evaluation seeds (``EVAL_SEED_BASE`` upwards, ``--truth-episodes`` episodes, with its
    standard error). Across targets: Spearman rank correlation of the estimates with the truth
    and regret@1 (the DOPE metrics of ``drive_il.ope.ranking``; regret also normalized by the
    truth's range). ``--logs R``
    repeats the log R times on disjoint seed blocks (``LOG_SEED_BASE + r * episodes``) for the
    CI coverage over repeated logs and the spread of the ranking metrics.
(b) Tabular. On the small MDP of :mod:`drive_il.ope.tabular` (exact values), ``--reps``
    independent logs per setting: bias, spread (std over replications), RMSE and CI coverage of
    every estimator for n = 10 .. 1000 episodes and for several horizons; the n = 1 WIS fact
    (its mean over replications is the behavior's value, not the target's). "dr"/"wdr" use a
    tabular FQE (one-hot (time, state) features) cross-fitted on 2 folds, "dr_insample" the same
    FQE fitted in-sample, "dr_oracle" / "wdr_oracle" the exact Q.

Writes under ``--out``: ``driving_estimates.csv``, ``driving_ranking.csv``, ``tabular_vs_n.csv``,
``tabular_vs_horizon.csv``, ``tabular_wis_n1.csv``, ``summary.md``, ``manifest.json`` and
``plots/*.png``. The logged dataset, the targets' probabilities on it and the truth are cached
under ``--out``/data and reused by a rerun with the same settings (delete them to recompute).
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from drive_il.bench.figures import pyplot, save_figure
from drive_il.cli import exit_code
from drive_il.errors import DriveILError
from drive_il.ope import ESTIMATORS, estimate, fqe_values, ranking
from drive_il.ope import tabular as tb
from drive_il.ope.fqe_features import FQE_FEATURES
from drive_il.ope.logs import behavior_kind
from drive_il.ope.offline import ESS_WARNING

plt = pyplot()

DEFAULT_TARGETS = (
    "expert:{e},expert:{e}@0.05,expert:{e}@0.3,expert:{e}@1,"
    "expert:{e}+eps=0.1,expert:{e}+eps=0.3,expert:{e}+eps=0.6,random"
)
TAB_NS = (10, 20, 50, 100, 200, 500, 1000)
KIND_TEXT = {
    "softmax": "(softmax over the planner's Q), ",
    "epsilon-greedy": "(eps-greedy), ",
    "softmax+uniform": "(softmax over the planner's Q mixed with a uniform share eps), ",
}
TAB_HORIZONS = (2, 5, 10, 20, 40)
TAB_ESTIMATORS = (*ESTIMATORS, "dr_insample", "dr_oracle", "wdr_oracle")


# =============================================================================== (b) tabular
def tabular_problem(horizon: int) -> tuple[tb.TabularMDP, np.ndarray, np.ndarray]:
    """A fixed random MDP (5 states, 3 actions) with the given horizon; a random behavior, and
    a target that moves 30% of its mass to the action that is greedy for the behavior's Q at
    H = 10 (an improved policy: about 20% more value, so behavior and target values differ)."""
    mdp = tb.random_mdp(seed=7, n_states=5, n_actions=3, horizon=horizon, max_terminate=0.1)
    behavior = tb.random_policy(seed=1, n_states=5, n_actions=3, min_prob=0.15)
    ref = tb.random_mdp(seed=7, n_states=5, n_actions=3, horizon=10, max_terminate=0.1)
    greedy = np.eye(3)[tb.exact_q(ref, behavior)[0].argmax(axis=1)]
    return mdp, behavior, 0.7 * behavior + 0.3 * greedy


def tabular_fqe(
    mdp: tb.TabularMDP, batch: tb.EpisodeBatch, folds: int = 2
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """FQE with one-hot (time, state) features (the tabular, time-indexed Q of the target),
    cross-fitted over ``folds`` folds of episodes (1: in-sample)."""
    h, s = mdp.horizon, mdp.n_states
    feats = []
    for st, a in zip(batch.states, batch.actions):
        x = np.zeros((len(a), h * s))
        x[np.arange(len(a)), np.arange(len(a)) * s + st[:-1]] = 1.0
        feats.append(x)
    return fqe_values(
        feats,
        batch.actions,
        batch.rewards,
        batch.dones,
        batch.target_dists,
        n_iterations=h,
        ridge=1e-6,
        folds=folds,
        fit_intercept=False,
    )


def tabular_replication(
    mdp: tb.TabularMDP,
    behavior: np.ndarray,
    target: np.ndarray,
    n: int,
    seed: int,
    n_bootstrap: int,
) -> list[dict[str, Any]]:
    batch = tb.sample_episodes(mdp, behavior, target, n, seed=seed)
    qs = {
        "": tabular_fqe(mdp, batch),
        "insample": tabular_fqe(mdp, batch, folds=1),
        "oracle": tb.oracle_q_values(mdp, target, batch),
    }
    rows = []
    for name in TAB_ESTIMATORS:
        base, _, variant = name.partition("_")
        qv: dict[str, Any] = {}
        if base in ("dr", "wdr"):
            qv = dict(zip(("q_values", "v_values"), qs[variant]))
        r = estimate(
            batch.rewards,
            batch.behavior_probs,
            batch.target_probs,
            estimator=base,
            n_bootstrap=n_bootstrap,
            seed=seed,
            **qv,
        )
        rows.append(
            {
                "estimator": name,
                "value": r.value,
                "ci_lo": r.ci[0],
                "ci_hi": r.ci[1],
                "ess_over_n": r.ess / r.n,
            }
        )
    return rows


def summarize_reps(raw: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    def agg(g: pd.DataFrame) -> pd.Series:
        err = g["value"] - g["truth"]
        covered = (g["ci_lo"] <= g["truth"]) & (g["truth"] <= g["ci_hi"])
        return pd.Series(
            {
                "truth": g["truth"].iloc[0],
                "mean": g["value"].mean(),
                "bias": err.mean(),
                "std": g["value"].std(ddof=1),
                "rmse": float(np.sqrt(np.mean(err**2))),
                "rel_rmse": float(np.sqrt(np.mean(err**2)) / abs(g["truth"].iloc[0])),
                "coverage": covered.mean(),
                "ci_width": (g["ci_hi"] - g["ci_lo"]).mean(),
                "ess_over_n": g["ess_over_n"].mean(),
                "reps": len(g),
            }
        )

    return raw.groupby(keys, sort=False).apply(agg, include_groups=False).reset_index()


def run_tabular(reps: int, n_bootstrap: int, quiet: bool) -> dict[str, pd.DataFrame]:
    from tqdm import tqdm

    settings = [("n", n, 10) for n in TAB_NS] + [("horizon", 200, h) for h in TAB_HORIZONS]
    raw: dict[str, list[dict[str, Any]]] = {"n": [], "horizon": []}
    bar = tqdm(total=len(settings) * reps, desc="tabular", disable=quiet, leave=False)
    for sweep, n, h in settings:
        mdp, behavior, target = tabular_problem(h)
        truth = tb.exact_value(mdp, target)
        for rep in range(reps):
            seed = 1_000 * rep + n + 7 * h
            for row in tabular_replication(mdp, behavior, target, n, seed, n_bootstrap):
                raw[sweep].append({"n": n, "horizon": h, "rep": rep, "truth": truth, **row})
            bar.update()
    bar.close()
    vs_n = summarize_reps(pd.DataFrame(raw["n"]), ["estimator", "n", "horizon"])
    vs_h = summarize_reps(pd.DataFrame(raw["horizon"]), ["estimator", "n", "horizon"])
    return {"vs_n": vs_n, "vs_horizon": vs_h, "wis_n1": wis_one_episode(reps * 25)}


def wis_one_episode(reps: int) -> pd.DataFrame:
    """With n = 1, WIS (and WPDIS) return the episode's own return: their mean over
    replications is the behavior's value, whatever the target. IS stays unbiased."""
    mdp, behavior, target = tabular_problem(10)
    batch = tb.sample_episodes(mdp, behavior, target, reps, seed=12345)
    rows = []
    for name in ("is", "pdis", "wis", "wpdis"):
        vals = np.array(
            [
                estimate(
                    [batch.rewards[i]],
                    [batch.behavior_probs[i]],
                    [batch.target_probs[i]],
                    estimator=name,
                    n_bootstrap=0,
                ).value
                for i in range(reps)
            ]
        )
        rows.append(
            {
                "estimator": name,
                "n": 1,
                "reps": reps,
                "mean": vals.mean(),
                "se": vals.std(ddof=1) / np.sqrt(reps),
                "behavior_value": tb.exact_value(mdp, behavior),
                "target_value": tb.exact_value(mdp, target),
            }
        )
    return pd.DataFrame(rows)


def plot_tabular(res: dict[str, pd.DataFrame], plots: Path) -> list[Path]:
    out = []
    vs_n, vs_h = res["vs_n"], res["vs_horizon"]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for est, g in vs_n.groupby("estimator", sort=False):
        style = "-" if "_" not in str(est) else "--"
        axes[0].loglog(g["n"], g["rmse"], style, marker="o", label=est)
        axes[1].semilogx(g["n"], g["bias"].abs(), style, marker="o", label=est)
        axes[2].semilogx(g["n"], g["coverage"], style, marker="o", label=est)
    axes[0].set(xlabel="episodes n", ylabel="RMSE", title="RMSE vs n (H = 10)")
    axes[1].set(xlabel="episodes n", ylabel="|bias|", title="|bias| vs n")
    axes[2].axhline(0.95, color="k", lw=0.8)
    axes[2].set(xlabel="episodes n", ylabel="coverage", title="95% bootstrap CI coverage")
    axes[0].legend(fontsize=8)
    out.append(plots / "tabular_vs_n.png")
    save_figure(fig, out[-1], dpi=110)

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for est, g in vs_h.groupby("estimator", sort=False):
        style = "-" if "_" not in str(est) else "--"
        axes[0].semilogy(g["horizon"], g["std"], style, marker="o", label=est)
        axes[2].plot(g["horizon"], g["coverage"], style, marker="o", label=est)
    g = vs_h[vs_h["estimator"] == "is"]
    axes[1].semilogy(g["horizon"], g["ess_over_n"], marker="o")
    axes[0].set(xlabel="horizon H", ylabel="std over replications", title="spread vs H (n = 200)")
    axes[1].set(xlabel="horizon H", ylabel="ESS / n", title="Kish ESS / n of the final weights")
    axes[2].axhline(0.95, color="k", lw=0.8)
    axes[2].set(xlabel="horizon H", ylabel="coverage", title="95% CI coverage vs H")
    axes[0].legend(fontsize=8)
    out.append(plots / "tabular_vs_horizon.png")
    save_figure(fig, out[-1], dpi=110)
    return out


# =============================================================================== (a) driving
def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.@=-]+", "_", name)


def logged_episodes(
    args: argparse.Namespace, out: Path, behavior: str, log: int
) -> tuple[list[Any], Path]:
    """Log ``log`` of the behavior: ``--episodes`` episodes on its own block of logging seeds
    (``LOG_SEED_BASE + log * episodes`` upwards, disjoint from every other log), cached."""
    from drive_il.data import load_dataset, read_metadata, save_dataset
    from drive_il.ope.logs import log_behavior
    from drive_il.seeds import LOG_SEED_BASE

    suffix = "" if log == 0 else f"-log{log}"
    data_dir = out / "data" / f"logged-{args.preset}-{_safe(behavior)}-n{args.episodes}{suffix}"
    if data_dir.exists() and read_metadata(data_dir).get("behavior") == behavior:
        return load_dataset(data_dir)[0], data_dir
    trajs = log_behavior(
        args.expert,
        temperature=args.temperature,
        epsilon=args.epsilon,
        preset=args.preset,
        episodes=args.episodes,
        seed=LOG_SEED_BASE + log * args.episodes,
        workers=args.workers,
        progress=not args.quiet,
    )
    save_dataset(data_dir, trajs, {"behavior": behavior, "preset": args.preset}, overwrite=True)
    return trajs, data_dir


def target_dists(
    args: argparse.Namespace,
    data_dir: Path,
    specs: list[str],
    policies: list[Any],
    trajs: list[Any],
) -> list[list[np.ndarray]]:
    """Every target's action distributions on one log (cached beside the log)."""
    from drive_il.ope.targets import target_probs_many

    cache = data_dir / "target_probs"
    cache.mkdir(exist_ok=True)
    files = [cache / (_safe(s) + ".npz") for s in specs]
    todo = [k for k, f in enumerate(files) if not f.is_file()]
    if todo:
        fresh = target_probs_many(
            [policies[k] for k in todo],
            trajs,
            preset=args.preset,
            workers=args.workers,
            progress=not args.quiet,
        )
        for k, d in zip(todo, fresh):
            np.savez(files[k], *d)
    dists = []
    for f in files:
        with np.load(f) as z:
            dists.append([z[f"arr_{i}"] for i in range(len(trajs))])
    return dists


def on_policy_truth(
    args: argparse.Namespace, out: Path, specs: list[str], policies: list[Any]
) -> pd.DataFrame:
    """On-policy Monte Carlo value of every target on the evaluation seeds (cached, resumable)."""
    from drive_il.eval import evaluate
    from drive_il.seeds import EVAL_SEED_BASE

    truth_rows = []
    (out / "data").mkdir(parents=True, exist_ok=True)
    truth_file = out / "data" / f"truth-{args.preset}-n{args.truth_episodes}.csv"
    cached = pd.read_csv(truth_file).set_index("policy") if truth_file.is_file() else None
    for spec, pol in zip(specs, policies):
        if cached is not None and spec in cached.index:
            truth_rows.append({"policy": spec, **cached.loc[spec].to_dict()})
            continue
        df = evaluate(
            pol,
            args.preset,
            args.truth_episodes,
            EVAL_SEED_BASE,
            obs_type=getattr(pol, "obs_type", "features"),
            workers=args.workers,
            progress=not args.quiet,
        )
        ret = df["return"].to_numpy()
        truth_rows.append(
            {
                "policy": spec,
                "truth": float(ret.mean()),
                "truth_se": float(ret.std(ddof=1) / np.sqrt(len(ret))),
                "truth_episodes": len(ret),
                "crash_rate": float(df["crashed"].mean()),
            }
        )
        known = pd.DataFrame(truth_rows).set_index("policy")
        if cached is not None:
            known = pd.concat([cached[~cached.index.isin(known.index)], known])
        known.reset_index().to_csv(truth_file, index=False)  # after each target: resumable
    return pd.DataFrame(truth_rows).set_index("policy")


def estimate_rows(
    args: argparse.Namespace,
    trajs: list[Any],
    dists: list[list[np.ndarray]],
    specs: list[str],
    truth: pd.DataFrame,
    log: int,
) -> list[dict[str, Any]]:
    """Every estimator on one log for every target, against the truth."""
    from drive_il.ope.offline import evaluate_offline

    rows = []
    for spec, d in zip(specs, dists):
        df = evaluate_offline(
            trajs,
            d,
            gamma=1.0,
            on_uncovered="report",
            fqe_features=args.fqe_features,
            fqe_ridge=args.fqe_ridge,
            fqe_folds=args.fqe_folds,
        )
        tr = truth.loc[spec]
        for rec in df.to_dict("records"):
            rows.append(
                {
                    "log": log,
                    "policy": spec,
                    **rec,
                    "truth": tr["truth"],
                    "truth_se": tr["truth_se"],
                    "abs_error": abs(rec["value"] - tr["truth"]),
                    "rel_error": abs(rec["value"] - tr["truth"]) / abs(tr["truth"]),
                    "ci_covers_truth": bool(rec["ci_lo"] <= tr["truth"] <= rec["ci_hi"]),
                }
            )
    return rows


def run_driving(args: argparse.Namespace, out: Path) -> dict[str, Any]:
    from drive_il.policies import behavior_spec, load_policy
    from drive_il.seeds import EVAL_SEED_BASE

    timings = {"log_s": 0.0, "target_probs_s": 0.0, "truth_s": 0.0, "estimate_s": 0.0}
    specs = [s.strip() for s in args.targets.format(e=args.expert).split(",") if s.strip()]
    specs += list(args.models or [])
    policies = [load_policy(s) for s in specs]
    behavior = behavior_spec(args.expert, temperature=args.temperature, epsilon=args.epsilon)

    t0 = time.perf_counter()
    truth = on_policy_truth(args, out, specs, policies)
    timings["truth_s"] = time.perf_counter() - t0
    rows: list[dict[str, Any]] = []
    seeds: list[int] = []
    behavior_means = []
    for log in range(args.logs):
        t0 = time.perf_counter()
        trajs, data_dir = logged_episodes(args, out, behavior, log)
        timings["log_s"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        dists = target_dists(args, data_dir, specs, policies, trajs)
        timings["target_probs_s"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        rows += estimate_rows(args, trajs, dists, specs, truth, log)
        timings["estimate_s"] += time.perf_counter() - t0
        seeds += [int(tr.seed) for tr in trajs]
        behavior_means.append(float(np.mean([t.ret for t in trajs])))
    est_all = pd.DataFrame(rows)
    est = est_all[est_all["log"] == 0].drop(columns="log").reset_index(drop=True)
    rankings = pd.concat(
        [ranking_metrics(g).assign(log=k) for k, g in est_all.groupby("log")], ignore_index=True
    )
    return {
        "estimates": est,
        "estimates_all_logs": est_all,
        "ranking": rankings[rankings["log"] == 0].drop(columns="log").reset_index(drop=True),
        "repeated": repeated_log_metrics(est_all, rankings) if args.logs > 1 else None,
        "per_target": per_target_over_logs(est_all, ("pdis", "wpdis", "dr", "wdr"))
        if args.logs > 1
        else None,
        "truth": truth.reset_index(),
        "truth_rank_ceiling": truth_rank_ceiling(truth),
        "timings": timings,
        "behavior_mean_return": behavior_means[0],
        "behavior_mean_returns": behavior_means,
        "behavior": behavior,
        "specs": specs,
        "n_logged": args.episodes,
        "log_seeds": [min(seeds), max(seeds)],
        "truth_seeds": [EVAL_SEED_BASE, EVAL_SEED_BASE + args.truth_episodes - 1],
    }


def repeated_log_metrics(est_all: pd.DataFrame, rankings: pd.DataFrame) -> pd.DataFrame:
    """Per estimator, over the independent logs: 95% CI coverage of the truth (all targets, and
    the (log, target) pairs with ESS/n >= ``ESS_WARNING``), Spearman (mean and worst log) and
    the largest relative error among the reliable pairs."""
    rows = []
    for name, g in est_all.groupby("estimator", sort=False):
        rel = g[g["ess_over_n"] >= ESS_WARNING]
        rk = rankings[rankings["estimator"] == name]
        rows.append(
            {
                "estimator": name,
                "logs": g["log"].nunique(),
                "coverage": float(g["ci_covers_truth"].mean()),
                "reliable_pairs": len(rel),
                "coverage_reliable": float(rel["ci_covers_truth"].mean()) if len(rel) else np.nan,
                "max_rel_error_reliable": float(rel["rel_error"].max()) if len(rel) else np.nan,
                "spearman_mean": float(rk["spearman"].mean()),
                "spearman_min": float(rk["spearman"].min()),
                "mean_rel_error": float(g["rel_error"].mean()),
            }
        )
    return pd.DataFrame(rows)


def per_target_over_logs(est_all: pd.DataFrame, estimators: Sequence[str]) -> pd.DataFrame:
    """One row per target: the truth, mean ESS/n over the logs, and for each of ``estimators``
    the mean and the standard deviation of its estimate over the independent logs."""
    present = [e for e in estimators if e in set(est_all["estimator"])]
    g = est_all[est_all["estimator"].isin(present)]
    by = g.groupby(["policy", "estimator"], sort=False)["value"]
    wide = by.agg(["mean", "std"]).unstack("estimator")
    wide.columns = [f"{name}_{stat}" for stat, name in wide.columns]
    wide = wide[[f"{e}_{s}" for e in present for s in ("mean", "std")]]
    first = g.groupby("policy", sort=False).agg(
        truth=("truth", "first"), ess_over_n=("ess_over_n", "mean")
    )
    return first.join(wide).reset_index()


def ranking_metrics(est: pd.DataFrame) -> pd.DataFrame:
    """The DOPE selection scores per estimator (``drive_il.ope.ranking.selection_table``),
    with CI coverage and relative errors beside them."""
    rows = ranking.selection_table(est.to_dict("records"))
    for row in rows:
        g = est[est["estimator"] == row["estimator"]]
        reliable = g["ess_over_n"] >= ESS_WARNING
        row["coverage"] = float(g["ci_covers_truth"].mean())
        row["reliable_policies"] = int(reliable.sum())
        row["max_rel_error_reliable"] = (
            float(g.loc[reliable, "rel_error"].max()) if reliable.any() else float("nan")
        )
        row["mean_rel_error"] = float(g["rel_error"].mean())
    return pd.DataFrame(rows)


def truth_rank_ceiling(
    truth: pd.DataFrame, draws: int = 2000, seed: int = 0
) -> tuple[float, float, float]:
    """How well an estimator with no error of its own could rank against this Monte Carlo truth.

    The truth of target i is itself an estimate, ``t_i = v_i + e_i`` with ``e_i ~ N(0, se_i^2)``,
    so even ``v`` ranks imperfectly against ``t`` when targets are closer than their SEs.
    Parametric bootstrap, with ``t`` standing in for ``v``: the Spearman correlation of
    ``t + e'`` (``e'_i ~ N(0, se_i^2)``, ``draws`` draws) with ``t``. Returns its mean and 5 %
    and 95 % quantiles.
    """
    t = truth["truth"].to_numpy(dtype=float)
    se = truth["truth_se"].to_numpy(dtype=float)
    noisy = t + np.random.default_rng(seed).standard_normal((draws, len(t))) * se
    rho = np.array([ranking.spearman(row, t) for row in noisy])
    return float(rho.mean()), float(np.quantile(rho, 0.05)), float(np.quantile(rho, 0.95))


def _short(policy: str) -> str:
    """Plot label: ``fast@0.3`` for ``expert:fast@0.3``, the file stem for a model path."""
    return Path(policy).stem if policy.endswith(".pt") else policy.replace("expert:", "")


def plot_driving(est: pd.DataFrame, path: Path) -> Path:
    names = list(dict.fromkeys(est["estimator"]))
    fig, axes = plt.subplots(2, 3, figsize=(14, 8))
    lo = min(est["truth"].min(), est["ci_lo"].clip(lower=-1e9).min())
    hi = max(est["truth"].max(), est["ci_hi"].max())
    for ax, name in zip(axes.ravel(), names):
        g = est[est["estimator"] == name]
        yerr = np.vstack([g["value"] - g["ci_lo"], g["ci_hi"] - g["value"]]).clip(min=0)
        ax.errorbar(g["truth"], g["value"], yerr=yerr, xerr=1.96 * g["truth_se"], fmt="o")
        for _, r in g.iterrows():
            ax.annotate(_short(str(r["policy"])), (r["truth"], r["value"]), fontsize=7)
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
        ax.set(title=name, xlabel="on-policy truth", ylabel="estimate")
    save_figure(fig, path, dpi=110)
    return path


# =============================================================================== report
def md_table(df: pd.DataFrame, floatfmt: str = ".3f") -> str:
    return df.to_markdown(index=False, floatfmt=floatfmt)


FQE_TEXT = {
    "state": "the logged observation and time to go (one weight vector per action, "
    "`default_fqe_features`)",
    "action": "per-action features of the logged observation -- the lane and speed each action "
    "leads into, their TTC risk, gaps and TTC grid row -- and time to go (one shared weight "
    "vector, `action_fqe_features`)",
}


def summary_text(args: argparse.Namespace, drv: dict | None, tab: dict | None) -> str:
    lines = ["# Off-policy evaluation benchmark", ""]
    lines.append(f"Command: `{' '.join(sys.argv)}`")
    lines.append("")
    if drv is not None:
        est, rk = drv["estimates"], drv["ranking"]
        lines += [
            "## (a) Driving",
            "",
            f"Behavior: `{drv['behavior']}` "
            + KIND_TEXT[behavior_kind(args.temperature, args.epsilon)]
            + f"{drv['n_logged']} logged episodes on preset `{args.preset}`, seeds "
            f"{drv['log_seeds'][0]}..{drv['log_seeds'][1]} (logging range); mean logged return "
            f"{drv['behavior_mean_return']:.3f}. Truth: on-policy Monte Carlo, "
            f"{args.truth_episodes} episodes per target on evaluation seeds "
            f"{drv['truth_seeds'][0]}..{drv['truth_seeds'][1]} (SE = std / sqrt(n)). Planner "
            "targets are scored by re-simulating the logged episodes, with equivalent actions "
            "merged (same value, see `drive_il.ope.classes.merge_equivalent`). Undiscounted "
            "returns (gamma = 1). dr / wdr: linear FQE on "
            + FQE_TEXT[args.fqe_features]
            + f", ridge {args.fqe_ridge:g}, cross-fitted on {args.fqe_folds} folds of episodes.",
            "",
            "### Truth",
            "",
            md_table(drv["truth"]),
            "",
            "### Estimates",
            "",
            md_table(
                est[
                    [
                        "policy",
                        "estimator",
                        "value",
                        "ci_lo",
                        "ci_hi",
                        "truth",
                        "rel_error",
                        "ci_covers_truth",
                        "ess_over_n",
                        "mean_weight",
                    ]
                ]
            ),
            "",
            "### Across targets (DOPE metrics)",
            "",
            "Spearman rank correlation of estimates with the truth, regret@1 (truth of the best "
            "policy minus truth of the policy the estimator ranks first; normalized by the "
            "truth's range), coverage of the 95% CI, and the largest relative error among "
            f"policies with ESS/n >= {ESS_WARNING:g}.",
            "",
            md_table(rk),
            "",
            "Noise of the truth itself: against this truth, an estimator with no error of its "
            "own would reach a Spearman of {:.3f} (5-95 %: {:.3f}-{:.3f}; parametric bootstrap of "
            "each target's truth SE, `truth_rank_ceiling`).".format(*drv["truth_rank_ceiling"]),
            "",
        ]
        ok = []
        reliable = est[est["ess_over_n"] >= ESS_WARNING]
        for pol, g in reliable.groupby("policy", sort=False):
            best = g[g["estimator"].isin(["wpdis", "wdr"])]["rel_error"].min()
            ok.append((pol, best))
        lines.append(
            "Target: WPDIS or WDR within 10% relative error for every policy with ESS/n >= "
            f"{ESS_WARNING:g}: "
            + ", ".join(f"`{p}` {e:.1%} {'ok' if e <= 0.1 else 'MISSED'}" for p, e in ok)
        )
        rep = drv["repeated"]
        if rep is not None:
            lines += [
                "",
                f"### Over {args.logs} independent logs",
                "",
                f"{args.logs} logs of {args.episodes} episodes each on disjoint logging seeds "
                f"{drv['log_seeds'][0]}..{drv['log_seeds'][1]} (the tables above are log 0); "
                "mean logged returns "
                + ", ".join(f"{m:.2f}" for m in drv["behavior_mean_returns"])
                + ". Coverage: share of (log, target) pairs whose 95% CI contains the truth, over "
                f"all targets and over the pairs with ESS/n >= {ESS_WARNING:g}; Spearman across "
                "targets, "
                "mean and worst log.",
                "",
                md_table(rep),
                "",
                "Per target over the logs: mean and standard deviation of the estimates, the "
                "truth, and the mean ESS/n.",
                "",
                md_table(drv["per_target"]),
            ]
        lines += ["", "![estimates](plots/driving_estimates.png)", ""]
        t = drv["timings"]
        lines.append(
            "Wall times of this run: "
            + ", ".join(f"{k.removesuffix('_s')} {v:.0f} s" for k, v in t.items())
            + " (steps reused from the cache under `data/` take about 0 s)."
        )
        lines.append("")
    if tab is not None:
        mdp, behavior, target = tabular_problem(10)
        lines += [
            "## (b) Tabular MDP",
            "",
            f"`drive_il.ope.tabular.random_mdp(seed=7, n_states=5, n_actions=3, "
            f"max_terminate=0.1)`; behavior `random_policy(seed=1, min_prob=0.15)`, target "
            "0.7 behavior + 0.3 greedy(Q of the behavior); exact values by dynamic programming "
            f"(H = 10: target "
            f"{tb.exact_value(mdp, target):.4f}, behavior {tb.exact_value(mdp, behavior):.4f}). "
            f"{args.reps} independent logs per setting; 95% percentile-bootstrap CIs with "
            f"{args.n_bootstrap} resamples. dr / wdr: tabular FQE cross-fitted on 2 folds of the "
            "log; dr_insample: the same FQE fitted in-sample; *_oracle: exact Q.",
            "",
            "### Versus n (H = 10)",
            "",
            md_table(
                tab["vs_n"][["estimator", "n", "bias", "std", "rmse", "rel_rmse", "coverage"]],
                ".4f",
            ),
            "",
            "### Versus horizon (n = 200)",
            "",
            md_table(
                tab["vs_horizon"][
                    [
                        "estimator",
                        "horizon",
                        "truth",
                        "bias",
                        "std",
                        "rmse",
                        "coverage",
                        "ess_over_n",
                    ]
                ],
                ".4f",
            ),
            "",
            "### One episode (n = 1)",
            "",
            "WIS and WPDIS on a single episode return that episode's return, so their mean over "
            "replications is the behavior's value; IS and PDIS stay unbiased for the target.",
            "",
            md_table(tab["wis_n1"], ".4f"),
            "",
            "![vs n](plots/tabular_vs_n.png)",
            "",
            "![vs horizon](plots/tabular_vs_horizon.png)",
            "",
        ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="reports/ope", help="output folder")
    ap.add_argument("--episodes", type=int, default=200, help="logged behavior episodes")
    ap.add_argument(
        "--logs", type=int, default=1, help="independent logs (disjoint seeds) for CI coverage"
    )
    ap.add_argument("--truth-episodes", type=int, default=200, help="on-policy episodes per target")
    ap.add_argument("--preset", default="fast", help="environment preset")
    ap.add_argument("--expert", default="fast", help="expert name")
    ap.add_argument(
        "--temperature", type=float, default=None, help="behavior softmax temperature (0.05)"
    )
    ap.add_argument(
        "--epsilon",
        type=float,
        default=None,
        help="uniform share: eps-greedy behavior, or with --temperature the softmax mixed with it",
    )
    ap.add_argument(
        "--targets",
        default=DEFAULT_TARGETS,
        help="comma-separated target policy specs ({e} is the expert's name)",
    )
    ap.add_argument("--models", nargs="*", default=[], help="model paths to add as targets")
    ap.add_argument("--workers", type=int, default=1, help="rollout / re-simulation processes")
    ap.add_argument(
        "--fqe-features",
        default="state",
        choices=tuple(FQE_FEATURES),
        help="FQE model (driving): per-action weights on the state, or shared weights on "
        "per-action features",
    )
    ap.add_argument("--fqe-ridge", type=float, default=1.0, help="FQE L2 penalty (driving)")
    ap.add_argument("--fqe-folds", type=int, default=2, help="FQE cross-fitting folds (driving)")
    ap.add_argument("--reps", type=int, default=200, help="tabular replications per setting")
    ap.add_argument("--n-bootstrap", type=int, default=200, help="tabular bootstrap resamples")
    ap.add_argument("--skip-driving", action="store_true")
    ap.add_argument("--skip-tabular", action="store_true")
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    args = ap.parse_args(argv)
    if args.temperature is None and args.epsilon is None:
        args.temperature = 0.05
    if args.logs < 1 or args.episodes < 1:
        raise DriveILError("--logs and --episodes must be >= 1")

    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass
    out = Path(args.out)
    plots = out / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    wall: dict[str, float] = {}
    tab = drv = None
    if not args.skip_tabular:
        t0 = time.perf_counter()
        tab = run_tabular(args.reps, args.n_bootstrap, args.quiet)
        wall["tabular_s"] = time.perf_counter() - t0
        tab["vs_n"].to_csv(out / "tabular_vs_n.csv", index=False)
        tab["vs_horizon"].to_csv(out / "tabular_vs_horizon.csv", index=False)
        tab["wis_n1"].to_csv(out / "tabular_wis_n1.csv", index=False)
        plot_tabular(tab, plots)
    if not args.skip_driving:
        t0 = time.perf_counter()
        drv = run_driving(args, out)
        wall["driving_s"] = time.perf_counter() - t0
        drv["estimates"].to_csv(out / "driving_estimates.csv", index=False)
        drv["ranking"].to_csv(out / "driving_ranking.csv", index=False)
        if drv["repeated"] is not None:
            drv["estimates_all_logs"].to_csv(out / "driving_estimates_all_logs.csv", index=False)
            drv["repeated"].to_csv(out / "driving_repeated_logs.csv", index=False)
            drv["per_target"].to_csv(out / "driving_per_target_over_logs.csv", index=False)
        drv["truth"].to_csv(out / "driving_truth.csv", index=False)
        plot_driving(drv["estimates"], plots / "driving_estimates.png")
    text = summary_text(args, drv, tab)
    manifest = {
        "script": "scripts/bench_ope.py",
        "args": vars(args),
        "wall_time_s": wall,
        "driving_timings_s": drv["timings"] if drv else None,
        "seeds": {"logged": drv["log_seeds"], "truth": drv["truth_seeds"]} if drv else None,
        "truth_rank_ceiling": drv["truth_rank_ceiling"] if drv else None,
    }
    from drive_il.bench.report import write_summary

    write_summary(out, text, manifest)
    if not args.quiet:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(exit_code(main, "bench_ope"))
