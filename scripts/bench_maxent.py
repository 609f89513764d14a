"""MaxEnt IRL benchmark: deep vs linear reward, transfer fast -> full, reward quality.

    nice -n 15 python scripts/bench_maxent.py --episodes 20 --epochs 40 --eval-episodes 15 \\
        --full-episodes 2 --out reports/maxent

1. Collect ``--episodes`` expert demonstrations on ``fast`` (seeds 0, 1, ...), rebuild their grid
   MDPs once, train the deep and the linear MaxEnt reward on them (and BC on the same
   demonstrations, as the transfer reference).
2. Evaluate random, expert, deep IRL, linear IRL and BC on held-out seeds (from
   ``EVAL_SEED_BASE``) on ``fast`` (``--eval-episodes``) and ``full`` (``--full-episodes``;
   highway-v0 is ~10x slower a step); normalized scores against random and the expert on the same
   seeds. The IRL policies are the expert's planner with the learned reward; BC decides from
   observations alone, without simulator access.
3. Reward quality (as in D-REX): expert trajectories with epsilon-random actions at several
   levels (seeds from 500000, disjoint from the demonstrations and the evaluation seeds), and the
   Spearman rank correlation between each learned reward's return
   ``sum_t r_theta(phi(s_t, a_t))`` over the stored features and the true env return.

Writes ``results.csv`` (one row per evaluation episode), ``summary.csv``/``summary.md``,
``learning_curves.csv``, ``reward_quality.csv``, ``manifest.json`` and ``plots/*.png``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from drive_il.algos.base import Demos, Result, config_dict
from drive_il.algos.cloning import bc
from drive_il.algos.reward import maxent as M
from drive_il.algos.reward.maxent_grid import build_grid_demos
from drive_il.bench.report import write_summary
from drive_il.cli import exit_code
from drive_il.data.rollout import collect
from drive_il.errors import DriveILError
from drive_il.eval import evaluate, summarize
from drive_il.experts import load_expert, load_spec
from drive_il.seeds import EVAL_SEED_BASE
from drive_il.spaces import N_ACTIONS
from drive_il.types import Policy, RandomPolicy

GRADED_SEED_BASE = 500_000


class EpsilonExpert:
    """The expert with probability 1 - eps, a uniformly random action with probability eps."""

    def __init__(self, expert: Policy, eps: float) -> None:
        self.expert = expert
        self.eps = float(eps)
        self.name = f"expert+eps{eps:g}"

    def action_probs(self, obs: np.ndarray, env: Any) -> np.ndarray:
        u = np.full(N_ACTIONS, 1.0 / N_ACTIONS)
        if self.eps >= 1.0:
            return u
        return (1.0 - self.eps) * self.expert.action_probs(obs, env) + self.eps * u

    def act(self, obs: np.ndarray, env: Any, rng: np.random.Generator) -> int:
        return int(rng.choice(N_ACTIONS, p=self.action_probs(obs, env)))


def add_model_arguments(parser: argparse.ArgumentParser) -> None:
    """The deep reward's architecture and regularization flags (defaults: MaxEntConfig's)."""
    d = M.MaxEntConfig()
    parser.add_argument(
        "--hidden-sizes",
        default=None,
        help="deep reward's hidden widths, comma-separated (default "
        + ",".join(map(str, d.hidden_sizes))
        + ")",
    )
    parser.add_argument(
        "--weight-decay",
        type=float,
        default=None,
        help=f"Adam weight decay (default {d.weight_decay:g})",
    )
    parser.add_argument(
        "--linear-skip", action="store_true", help="deep reward: MLP plus a linear map"
    )
    parser.add_argument(
        "--residual-l2", type=float, default=None, help="penalty on the MLP part (--linear-skip)"
    )
    parser.add_argument(
        "--lookahead-likelihood",
        action="store_true",
        help="explain the demonstrations with the planner's lookahead values (deep and linear)",
    )


def model_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """MaxEntConfig fields set by :func:`add_model_arguments`' flags (only those given)."""
    out: dict[str, Any] = {}
    if args.hidden_sizes:
        try:
            out["hidden_sizes"] = tuple(int(h) for h in args.hidden_sizes.split(",") if h.strip())
        except ValueError:
            raise DriveILError(
                f"--hidden-sizes must be comma-separated integers, got {args.hidden_sizes!r}"
            ) from None
    if args.weight_decay is not None:
        out["weight_decay"] = float(args.weight_decay)
    if args.linear_skip:
        out["linear_skip"] = True
    if args.residual_l2 is not None:
        out["residual_l2"] = float(args.residual_l2)
    if args.lookahead_likelihood:
        out["lookahead_likelihood"] = True
    return out


def log(msg: str) -> None:
    print(f"[bench_maxent] {msg}", file=sys.stderr, flush=True)


def eval_all(
    policies: dict[str, Policy], preset: str, episodes: int, progress: bool, workers: int = 1
) -> tuple[pd.DataFrame, pd.DataFrame, dict[str, float]]:
    frames, times = [], {}
    for label, pol in policies.items():
        t0 = time.perf_counter()
        df = evaluate(pol, preset, episodes, EVAL_SEED_BASE, workers=workers, progress=progress)
        times[label] = time.perf_counter() - t0
        df["policy"] = label
        df["preset"] = preset
        frames.append(df)
        log(
            f"eval {label} on {preset}: return {df['return'].mean():.2f}, crash "
            f"{df['crashed'].mean():.2f} ({times[label]:.0f} s)"
        )
    df = pd.concat(frames, ignore_index=True)
    r_rand = float(df.loc[df.policy == "random", "return"].mean())
    r_exp = float(df.loc[df.policy == "expert", "return"].mean())
    summ = summarize(df, random_return=r_rand, expert_return=r_exp)
    summ.insert(1, "preset", preset)
    return df, summ, times


def spearman(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    from scipy.stats import spearmanr

    res = spearmanr(x, y)
    return float(res.statistic), float(res.pvalue)


def plots(out: Path, curves: pd.DataFrame, summary: pd.DataFrame, quality: pd.DataFrame) -> None:
    from drive_il.bench.figures import pyplot, save_figure

    plt = pyplot()

    pdir = out / "plots"
    pdir.mkdir(parents=True, exist_ok=True)

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for model, g in curves.groupby("model"):
        axes[0].plot(g.epoch, g.log_lik, label=model)
        axes[1].plot(g.epoch, g.accuracy, label=model)
        axes[2].plot(g.epoch, g.grad_norm, label=model)
    for ax, t in zip(axes, ("log-likelihood / state", "grid greedy accuracy", "gradient norm")):
        ax.set_xlabel("epoch")
        ax.set_title(t)
        ax.grid(alpha=0.3)
    axes[2].set_yscale("log")
    axes[0].legend()
    save_figure(fig, pdir / "learning_curves.png", dpi=110)

    learners = [p for p in summary.policy.unique() if p not in ("random", "expert")]
    presets = list(summary.preset.unique())
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    width = 0.8 / max(len(presets), 1)
    for j, preset in enumerate(presets):
        s = summary[summary.preset == preset].set_index("policy")
        xs = np.arange(len(learners)) + j * width
        for ax, col in zip(axes, ("normalized", "crashed")):
            vals = [s.loc[p, col] if p in s.index else np.nan for p in learners]
            lo = [s.loc[p, col + "_lo"] if p in s.index else np.nan for p in learners]
            hi = [s.loc[p, col + "_hi"] if p in s.index else np.nan for p in learners]
            err = np.array([np.subtract(vals, lo), np.subtract(hi, vals)])
            ax.bar(xs, vals, width, yerr=err, capsize=3, label=preset)
    for ax, t in zip(axes, ("normalized score", "crash rate")):
        ax.set_xticks(np.arange(len(learners)) + width * (len(presets) - 1) / 2, learners)
        ax.set_title(t)
        ax.grid(alpha=0.3, axis="y")
    axes[0].axhline(1.0, color="k", lw=0.8, ls="--")
    axes[0].legend()
    save_figure(fig, pdir / "scores.png", dpi=110)

    cols = [c for c in quality.columns if c.startswith("learned_return_")]
    fig, axes = plt.subplots(
        1, len(cols), figsize=(4.6 * len(cols), 3.6), squeeze=False, layout="constrained"
    )
    for ax, c in zip(axes[0], cols):
        sc = ax.scatter(quality.true_return, quality[c], c=quality.eps, cmap="viridis", s=18)
        ax.set_xlabel("true env return")
        ax.set_ylabel("learned return")
        ax.set_title(c.replace("learned_return_", ""))
        ax.grid(alpha=0.3)
    fig.colorbar(sc, ax=axes[0].tolist(), label="epsilon")
    save_figure(fig, pdir / "reward_quality.png", dpi=110, tight=False)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--episodes", type=int, default=20, help="expert demonstrations (fast)")
    ap.add_argument("--epochs", type=int, default=40, help="MaxEnt training epochs")
    ap.add_argument("--eval-episodes", type=int, default=15, help="evaluation episodes on fast")
    ap.add_argument("--full-episodes", type=int, default=2, help="evaluation episodes on full")
    ap.add_argument(
        "--eps-levels", default="0,0.1,0.25,0.5,1", help="epsilon levels of graded trajectories"
    )
    ap.add_argument("--graded-episodes", type=int, default=4, help="trajectories per level")
    ap.add_argument("--expert", default="fast")
    ap.add_argument("--seed", type=int, default=0, help="training seed")
    ap.add_argument("--no-bc", action="store_true", help="skip the BC reference")
    add_model_arguments(ap)
    ap.add_argument(
        "--workers",
        type=int,
        default=1,
        help="rollout worker processes (results do not depend on it)",
    )
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--out", default="reports/maxent")
    args = ap.parse_args(argv)
    deep_cfg = M.MaxEntConfig(epochs=args.epochs, **model_overrides(args))
    # The linear reward takes the defaults and the deep reward's objective; the model flags
    # (architecture, weight decay, skip) are the deep reward's.
    configs = {
        "deep": deep_cfg,
        "linear": M.MaxEntConfig(
            model="linear",
            epochs=args.epochs,
            lookahead_likelihood=deep_cfg.lookahead_likelihood,
        ),
    }
    for model_cfg in configs.values():
        model_cfg.validate()  # bad flags fail before any rollout

    import torch

    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    progress = not args.quiet
    walls: dict[str, Any] = {}
    t_all = time.perf_counter()

    # 1. demonstrations, grid MDPs, training -------------------------------------------------
    expert = load_expert(args.expert)
    demo_seeds = list(range(args.episodes))
    t0 = time.perf_counter()
    eps = collect(expert, "fast", demo_seeds, workers=args.workers, progress=progress, desc="demos")
    demos = [e.trajectory for e in eps]
    walls["collect_s"] = time.perf_counter() - t0
    log(
        f"{len(demos)} demos, {sum(len(d) for d in demos)} steps, expert return "
        f"{np.mean([d.ret for d in demos]):.2f}, crashes {sum(d.crashed for d in demos)} "
        f"({walls['collect_s']:.0f} s)"
    )
    t0 = time.perf_counter()
    look = deep_cfg.planner if deep_cfg.lookahead_likelihood else None
    grid = build_grid_demos(demos, "fast", lookahead=look, progress=progress)
    walls["build_grid_mdps_s"] = time.perf_counter() - t0
    log(f"grid MDPs of {len(grid)} states built in {walls['build_grid_mdps_s']:.1f} s")

    results: dict[str, Result] = {}
    learned: dict[str, Any] = {}  # the IRL policies (the planner with each learned reward)
    curves = []
    for model in M.MODELS:
        res = M.train(
            configs[model],
            Demos(tuple(demos), expert=args.expert, preset="fast"),
            seed=args.seed,
            progress=progress,
            grid=grid,
        )
        results[model] = res
        learned[model] = M.load_policy(res.model, f"maxent-{model}")
        walls[f"train_{model}_s"] = res.stats["fit_time_s"]
        h = {k: [r[k] for r in res.records] for k in M.HISTORY_KEYS}
        curves.append(
            pd.DataFrame(
                {
                    "model": model,
                    "epoch": np.arange(1, len(h["log_lik"]) + 1),
                    **{
                        k: h[k]
                        for k in (
                            "log_lik",
                            "accuracy",
                            "loss",
                            "grad_norm",
                            "reward_std",
                            "wall_time_s",
                        )
                    },
                }
            )
        )
        log(
            f"maxent-{model}: log_lik {h['log_lik'][0]:.3f} -> {h['log_lik'][-1]:.3f}, acc "
            f"{h['accuracy'][-1]:.3f}, {res.stats['fit_time_s']:.1f} s"
        )
        res.save(out / f"maxent_{model}.pt")
    curves_df = pd.concat(curves, ignore_index=True)
    curves_df.to_csv(out / "learning_curves.csv", index=False)

    policies: dict[str, Policy] = {
        "random": RandomPolicy(),
        "expert": expert,
        "maxent-deep": learned["deep"],
        "maxent-linear": learned["linear"],
    }
    if not args.no_bc:
        t0 = time.perf_counter()
        bres = bc.train(bc.BCConfig(), Demos(tuple(demos)), seed=args.seed)
        walls["train_bc_s"] = time.perf_counter() - t0
        policies["bc"] = bres.policy

    # 2. evaluation ------------------------------------------------------------------------
    frames, summaries = [], []
    for preset, n in (("fast", args.eval_episodes), ("full", args.full_episodes)):
        if n < 1:
            continue
        df, summ, times = eval_all(policies, preset, n, progress, args.workers)
        frames.append(df)
        summaries.append(summ)
        walls.update({f"eval_{preset}_{k}_s": v for k, v in times.items()})
    results_df = pd.concat(frames, ignore_index=True)
    results_df.to_csv(out / "results.csv", index=False)
    summary = pd.concat(summaries, ignore_index=True)
    summary.to_csv(out / "summary.csv", index=False)

    # 3. reward quality on graded trajectories ---------------------------------------------
    levels = [float(x) for x in args.eps_levels.split(",")]
    rows = []
    t0 = time.perf_counter()
    true_reward = load_spec(args.expert).reward
    for j, eps_level in enumerate(levels):
        seeds = [GRADED_SEED_BASE + 1000 * j + i for i in range(args.graded_episodes)]
        graded = collect(EpsilonExpert(expert, eps_level), "fast", seeds, workers=args.workers)
        for ep in graded:
            tr = ep.trajectory
            row = {
                "eps": eps_level,
                "seed": tr.seed,
                "length": len(tr),
                "crashed": tr.crashed,
                "true_return": tr.ret,
                "expert_reward_return": float(true_reward(tr.features).sum()),
            }
            for name, pol in learned.items():
                row[f"learned_return_{name}"] = float(pol.reward(tr.features).sum())
            rows.append(row)
    walls["graded_s"] = time.perf_counter() - t0
    quality = pd.DataFrame(rows)
    quality.to_csv(out / "reward_quality.csv", index=False)
    corr = {}
    for c in ["expert_reward_return"] + [f"learned_return_{m}" for m in results]:
        rho, p = spearman(quality[c].to_numpy(), quality.true_return.to_numpy())
        corr[c.replace("learned_return_", "maxent-")] = {"spearman": rho, "p": p}
        log(f"spearman {c}: {rho:.3f} (p={p:.2g})")
    walls["total_s"] = time.perf_counter() - t_all

    # 4. report ----------------------------------------------------------------------------
    plots(out, curves_df, summary, quality)
    manifest = {
        "command": " ".join(["python", "scripts/bench_maxent.py", *(argv or sys.argv[1:])]),
        "expert": args.expert,
        "demo_seeds": demo_seeds,
        "eval_seeds": {"first": EVAL_SEED_BASE, "fast": args.eval_episodes},
        "full_episodes": args.full_episodes,
        "graded": {"levels": levels, "per_level": args.graded_episodes},
        "configs": {m: {**config_dict(r.config), "preset": "fast"} for m, r in results.items()},
        "n_states": len(grid),
        "wall_times_s": walls,
        "spearman": corr,
    }
    text = summary_text(args, configs, summary, curves_df, quality, corr, walls, len(grid))
    write_summary(out, text, manifest)
    log(f"wrote {out} in {walls['total_s']:.0f} s")
    return 0


def deep_text(cfg: M.MaxEntConfig, linear: M.MaxEntConfig) -> str:
    skip = (
        f", plus a linear map (MLP part penalized by {cfg.residual_l2:g})"
        if cfg.linear_skip
        else ""
    )
    objective = (
        "the planner's lookahead values (each action's 3 simulated steps, then the soft grid "
        "value where it ends)"
        if cfg.lookahead_likelihood
        else "the soft Q-values of the grid MDP's root"
    )
    return (
        f"Deep reward: MLP with hidden widths {list(cfg.hidden_sizes)} (ReLU){skip}, Adam weight "
        f"decay {cfg.weight_decay:g}, reward penalty {cfg.reward_l2:g}; the linear reward: weight "
        f"decay {linear.weight_decay:g}, reward penalty {linear.reward_l2:g}. Both maximize the "
        "demonstrated actions' likelihood under "
        f"a softmax (temperature {cfg.temperature:g}) of {objective}."
    )


def summary_text(
    args: argparse.Namespace,
    configs: dict[str, M.MaxEntConfig],
    summary: pd.DataFrame,
    curves: pd.DataFrame,
    quality: pd.DataFrame,
    corr: dict[str, dict[str, float]],
    walls: dict[str, Any],
    n_states: int,
) -> str:
    def ci(r: pd.Series, c: str, fmt: str = "{:.2f}") -> str:
        if c not in r or pd.isna(r[c]):
            return ""
        return f"{fmt.format(r[c])} [{fmt.format(r[c + '_lo'])}, {fmt.format(r[c + '_hi'])}]"

    lines = [
        "# MaxEnt IRL benchmark",
        "",
        f"Demonstrations: {args.episodes} `{args.expert}` expert episodes on `fast` "
        f"({n_states} states); {args.epochs} epochs. Evaluation on held-out seeds from "
        f"{EVAL_SEED_BASE}: {args.eval_episodes} episodes on `fast`, {args.full_episodes} on "
        "`full` (trained on `fast` only). Mean [95% bootstrap interval]; normalized score "
        "against random and the expert on the same seeds.",
        "",
        deep_text(configs["deep"], configs["linear"]),
        "",
        "The MaxEnt policies are the expert's planner (TTC-grid value iteration + 3-step "
        "lookahead on simulator copies) scoring with the learned reward, its grid backup "
        + (
            "soft at the training temperature"
            if configs["deep"].soft_planning
            else "hard (max), as the expert's"
        )
        + ". BC decides from observations alone, without simulator access.",
        "",
        "| preset | policy | n | normalized | return | crash rate | mean speed |",
        "|---|---|---|---|---|---|---|",
    ]
    for _, r in summary.iterrows():
        lines.append(
            f"| {r.preset} | {r.policy} | {int(r.episodes)} | {ci(r, 'normalized')} | "
            f"{ci(r, 'return')} | {ci(r, 'crashed')} | {ci(r, 'mean_speed', '{:.1f}')} |"
        )
    lines += ["", "## Transfer fast -> full (normalized score)", ""]
    s = summary.set_index(["preset", "policy"])
    if "full" in summary.preset.values:
        lines += ["| policy | fast | full | drop |", "|---|---|---|---|"]
        for p in [p for p in summary.policy.unique() if p not in ("random", "expert")]:
            f, g = s.loc[("fast", p), "normalized"], s.loc[("full", p), "normalized"]
            lines.append(f"| {p} | {f:.2f} | {g:.2f} | {f - g:+.2f} |")
        lines.append("")
        lines.append(
            f"Only {args.full_episodes} `full` episodes per policy: the `full` figures are "
            "indicative, their intervals wide."
        )
    lines += [
        "",
        "## Reward quality (graded trajectories)",
        "",
        f"Expert with epsilon-random actions, eps in {{{args.eps_levels}}}, "
        f"{args.graded_episodes} trajectories per level on `fast`. Spearman correlation between "
        "the reward's return over the stored features and the true env return:",
        "",
        "| reward | Spearman rho | p |",
        "|---|---|---|",
    ]
    for k, v in corr.items():
        name = "expert's true weights (reference)" if k == "expert_reward_return" else k
        lines.append(f"| {name} | {v['spearman']:.3f} | {v['p']:.2g} |")
    lev = quality.groupby("eps")[["true_return", "length", "crashed"]].mean()
    lines += ["", "| eps | mean true return | mean length | crash rate |", "|---|---|---|---|"]
    for e, r in lev.iterrows():
        lines.append(f"| {e:g} | {r.true_return:.2f} | {r.length:.1f} | {r.crashed:.2f} |")
    lines += ["", "## Training", "", "| model | epoch 1 log-lik | final log-lik | final acc |"]
    lines.append("|---|---|---|---|")
    for m, g in curves.groupby("model"):
        lines.append(
            f"| {m} | {g.log_lik.iloc[0]:.3f} | {g.log_lik.iloc[-1]:.3f} | "
            f"{g.accuracy.iloc[-1]:.3f} |"
        )
    lines += ["", "Wall times (s): " + ", ".join(f"{k} {v:.1f}" for k, v in walls.items())]
    lines += [
        "",
        "Plots: `plots/learning_curves.png`, `plots/scores.png`, `plots/reward_quality.png`.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(exit_code(main, "bench_maxent"))
