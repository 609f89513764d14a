"""Compounding error, measured: BC against DAgger on their own states, step by step.

Ross, Gordon & Bagnell (2011): a cloned policy that errs with probability eps per step on the
expert's states drifts to states the expert never showed, where it errs more, so its mistakes
compound (O(T^2 eps) against DAgger's O(T eps)). This script takes the learners a bench folder
trained (their stored models, one per training seed), drives each on the same fresh evaluation
seeds with the expert labelling every state it visits, and reports

* the **distribution shift**: each learner's disagreement with the expert on the expert's own
  states (the same seeds, driven by the expert) against on its own states;
* per time step ``t``: the **disagreement** ``P(a_t not among the expert's best | alive at t)``
  and the **hazard** ``P(crash at t | alive at t)``, with 95 % bootstrap bands;
* the **growth** of each as the slope of a least-squares line through the per-step indicators
  (a linear probability model in ``t``), with a 95 % interval from a bootstrap that resamples
  whole episodes within each training seed, and the slope difference between the learners.

    python scripts/compounding.py --train-seeds 0,1,2,3,4 --expert cautious --budget 20 \\
        --learners bc,dagger --episodes 20 --first-seed 4500000 \\
        --out reports/compounding-cautious-20

(``--bench DIR`` takes a bench folder's stored models instead of training them.)

Writes ``steps.csv`` (one row per learner, training seed, episode and step), ``slopes.csv``,
``shift.csv``, ``plots/*.png``, ``summary.md`` and ``manifest.json`` under ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from drive_il.cli.common import exit_code
from drive_il.errors import DriveILError

REPS = 2000
"""Bootstrap resamples."""


def bench_models(bench: Path, learners: list[str]) -> list[tuple[str, int, Path, str]]:
    """``(learner, training seed, model path, expert)`` of every successful run of ``learners``
    at its largest budget in the bench folder ``bench``."""
    from drive_il.bench.runs import expert_of
    from drive_il.bench.store import RowStore, RunSpec

    rows = [r for r in RowStore(bench).all_rows() if r.get("status") == "ok"]
    out = []
    for algo in learners:
        mine = [r for r in rows if r["spec"]["algo"] == algo]
        if not mine:
            raise DriveILError(f"{bench} holds no successful {algo} run")
        top = max(r["spec"]["budget"] for r in mine)
        for r in sorted(mine, key=lambda r: r["spec"]["seed"]):
            if r["spec"]["budget"] != top:
                continue
            path = bench / "models" / f"{r['run_id']}.pt"
            if not path.is_file():
                raise DriveILError(f"{path}: the run's model is not stored (re-run the bench)")
            spec = RunSpec(**{**r["spec"], "options": tuple(map(tuple, r["spec"]["options"]))})
            out.append((algo, int(r["spec"]["seed"]), path, expert_of(spec)))
    return out


def train_models(
    learners: list[str], seeds: list[int], expert: str, budget: int, folder: Path, workers: int
) -> list[tuple[str, int, Path, str]]:
    """Each learner trained as the bench trains it at ``budget`` demonstrations of ``expert``
    (its default config sized by its ``for_budget``; the bench's demonstration seeds), one
    model per training seed under ``folder``; a model already there is reused."""
    from drive_il.algos.registry import get
    from drive_il.bench.runs import learner_config
    from drive_il.bench.store import make_spec
    from drive_il.data.demos import ExpertSource, load_demos

    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for algo in learners:
        entry = get(algo)
        for seed in seeds:
            path = folder / f"{algo}-b{budget}-s{seed}.pt"
            if not path.is_file():
                opts: dict[str, Any] = {"expert": expert}
                if "eval_episodes" in {f.name for f in dataclasses.fields(entry.config_class())}:
                    opts["round_eval"] = 0  # no evaluation after each DAgger round
                spec = make_spec(algo, seed=seed, budget=budget, preset="fast",
                                 eval_preset="fast", eval_episodes=0, options=opts)  # fmt: skip
                cfg = learner_config(entry, spec)
                n = budget if entry.min_demos > 0 else 0
                demos = load_demos(ExpertSource(expert, n, seed, preset="fast"), workers=workers)
                res = entry.load().train(cfg, demos, seed=seed, workers=workers)
                res.save(path, extra={"seed": seed, "expert": expert, "budget": budget})
                print(f"trained {path.name} in {res.train_time_s:.0f} s", file=sys.stderr)
            out.append((algo, seed, path, expert))
    return out


def step_rows(episodes: list[Any], learner: str, seed: int) -> list[dict[str, Any]]:
    """One row per step of each episode: disagreement with the expert's labels, crash at it."""
    from drive_il.algos.cloning.labels import disagrees

    rows = []
    for i, e in enumerate(episodes):
        t = e.trajectory
        dis = disagrees(t.behavior_probs.argmax(1), e.labels)
        for k in range(len(t)):
            rows.append(
                {
                    "learner": learner,
                    "train_seed": seed,
                    "episode": i,
                    "t": k + 1,
                    "disagree": float(dis[k]),
                    "crash": float(t.crashed and k == len(t) - 1),
                }
            )
    return rows


def episode_stats(df: pd.DataFrame, col: str) -> tuple[np.ndarray, np.ndarray]:
    """Per episode the sufficient statistics of the least-squares line of ``col`` on ``t``
    (n, sum t, sum t^2, sum y, sum t y), and each episode's training seed (its stratum)."""
    g = df.assign(tt=df["t"] ** 2, ty=df["t"] * df[col]).groupby(["train_seed", "episode"])
    s = g.agg(
        n=("t", "size"), st=("t", "sum"), stt=("tt", "sum"), sy=(col, "sum"), sty=("ty", "sum")
    )
    return s.to_numpy(dtype=float), s.index.get_level_values("train_seed").to_numpy()


def slope_of(stats: np.ndarray) -> np.ndarray:
    """Least-squares slopes from summed statistics ``(..., 5)``."""
    n, st, stt, sy, sty = np.moveaxis(stats, -1, 0)
    return (sty - st * sy / n) / (stt - st**2 / n)


def slope_draws(stats: np.ndarray, strata: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The slope on ``REPS`` resamples of whole episodes, each training seed resampled on its
    own (episodes of one seed share a model, so they are the resampled unit within it)."""
    weights = np.zeros((REPS, len(stats)))
    for s in np.unique(strata):
        idx = np.flatnonzero(strata == s)
        picks = rng.integers(0, len(idx), size=(REPS, len(idx)))
        np.add.at(weights, (np.arange(REPS)[:, None], idx[picks]), 1.0)
    return slope_of(weights @ stats)


def slopes(steps: pd.DataFrame, seed: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per learner and quantity the slope per step with its 95 % interval, and per quantity
    the difference between the first two learners (their draws are independent)."""
    rng = np.random.default_rng(seed)
    recs, draws = [], {}
    pairs = [(lr, c) for lr in steps["learner"].unique() for c in ("disagree", "crash")]
    for learner, col in pairs:
        stats, strata = episode_stats(steps[steps["learner"] == learner], col)
        d = slope_draws(stats, strata, rng)
        draws[learner, col] = d
        lo, hi = np.percentile(d, [2.5, 97.5])
        point = float(slope_of(stats.sum(0)))
        recs.append({"learner": learner, "quantity": col, "slope": point, "lo": lo, "hi": hi})
    table = pd.DataFrame(recs)
    learners = list(steps["learner"].unique())
    diffs = []
    if len(learners) >= 2:
        a, b = learners[:2]
        for col in ("disagree", "crash"):
            d = draws[a, col] - draws[b, col]
            pa = table.query("learner == @a and quantity == @col")["slope"].iloc[0]
            pb = table.query("learner == @b and quantity == @col")["slope"].iloc[0]
            lo, hi = np.percentile(d, [2.5, 97.5])
            diffs.append(
                {"quantity": col, "difference": f"{a} - {b}", "slope": pa - pb, "lo": lo, "hi": hi}
            )
    return table, pd.DataFrame(diffs)


def per_step(steps: pd.DataFrame, col: str, seed: int) -> pd.DataFrame:
    """Per learner and step: the mean of ``col`` over the episodes alive at it, with a 95 %
    percentile band from resampling those episodes."""
    rng = np.random.default_rng(seed)
    recs = []
    for (learner, t), g in steps.groupby(["learner", "t"]):
        y = g[col].to_numpy()
        boot = rng.choice(y, size=(REPS, len(y))).mean(1) if len(y) > 1 else np.full(1, y.mean())
        lo, hi = np.percentile(boot, [2.5, 97.5])
        recs.append(
            {"learner": learner, "t": t, "mean": y.mean(), "lo": lo, "hi": hi, "alive": len(y)}
        )
    return pd.DataFrame(recs)


def shift_table(shift: pd.DataFrame) -> pd.DataFrame:
    """Per learner: disagreement on the expert's states and on its own, mean over training
    seeds with a 95 % bootstrap interval over them."""
    from drive_il.bench import stats

    recs = []
    for learner, g in shift.groupby("learner", sort=False):
        rec: dict[str, Any] = {"learner": learner, "seeds": len(g)}
        for col in ("on_expert_states", "on_own_states"):
            m, lo, hi = stats.interval([g[col].to_numpy()], "mean")
            rec[col] = f"{m:.3f} [{lo:.3f}, {hi:.3f}]"
        recs.append(rec)
    return pd.DataFrame(recs)


def plot_curves(curves: pd.DataFrame, ylabel: str, path: Path, min_alive: int) -> Path:
    from drive_il.bench.figures import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for learner, g in curves[curves["alive"] >= min_alive].groupby("learner", sort=False):
        ax.plot(g["t"], g["mean"], label=str(learner))
        ax.fill_between(g["t"], g["lo"], g["hi"], alpha=0.25)
    ax.set_xlabel("time step t")
    ax.set_ylabel(ylabel)
    ax.legend(frameon=False)
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def verdict(diff: pd.DataFrame, a: str, b: str) -> str:
    lines = []
    for _, r in diff.iterrows():
        what = "per-step disagreement" if r["quantity"] == "disagree" else "hazard"
        span = f"{r['slope']:+.4f} per step [{r['lo']:+.4f}, {r['hi']:+.4f}]"
        if r["lo"] > 0:
            lines.append(f"{a}'s {what} grows faster than {b}'s: slope difference {span}.")
        elif r["hi"] < 0:
            lines.append(f"{a}'s {what} grows slower than {b}'s: slope difference {span}.")
        else:
            lines.append(f"The {what} slopes of {a} and {b} are not told apart: difference {span}.")
    return " ".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--bench", help="a bench folder with stored models")
    src.add_argument(
        "--train-seeds", help="train the learners here instead, e.g. 0,1,2,3,4 (see --expert)"
    )
    ap.add_argument("--expert", default="cautious", help="with --train-seeds: the demonstrator")
    ap.add_argument("--budget", type=int, default=20, help="with --train-seeds: demonstrations")
    ap.add_argument("--learners", default="bc,dagger", help="comma-separated, compared in order")
    ap.add_argument("--episodes", type=int, default=20, help="episodes per model")
    ap.add_argument("--first-seed", type=int, default=4_500_000, help="first evaluation seed")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    from drive_il.cli.common import check_output
    from drive_il.seeds import eval_seeds

    if args.episodes < 2:
        raise DriveILError(f"--episodes must be >= 2, got {args.episodes}")
    seeds = eval_seeds(args.episodes, args.first_seed)
    out = check_output(args.out, overwrite=True, kind="dir")
    learners = [s for s in args.learners.split(",") if s]
    if args.bench is not None:
        models = bench_models(Path(args.bench), learners)
    else:
        from drive_il.seeds import check_training_seed

        train_seeds = [check_training_seed(int(x)) for x in args.train_seeds.split(",") if x]
        if args.budget < 1:
            raise DriveILError(f"--budget must be >= 1, got {args.budget}")
        models = train_models(learners, train_seeds, args.expert, args.budget, out / "models",
                              args.workers)  # fmt: skip
    experts = {m[3] for m in models}
    if len(experts) != 1:
        raise DriveILError(f"the models were trained on several demonstrators: {sorted(experts)}")
    expert_name = experts.pop()

    from drive_il.algos.cloning.labels import disagreement, tie_labeler
    from drive_il.bench.report import write_summary
    from drive_il.data.rollout import collect
    from drive_il.experts import load_expert
    from drive_il.policies import load_policy

    t0 = time.perf_counter()
    labeler = tie_labeler(load_expert(expert_name))
    preset = "fast"
    ref = collect(
        load_policy(f"expert:{expert_name}"), preset, seeds, labeler=labeler, workers=args.workers
    )
    ref_obs = np.concatenate([e.trajectory.obs[: len(e.trajectory)] for e in ref])
    ref_labels = np.concatenate([e.labels for e in ref])
    rows: list[dict[str, Any]] = []
    shift = []
    for learner, seed, path, _ in models:
        policy = load_policy(str(path))
        eps = collect(policy, preset, seeds, labeler=labeler, workers=args.workers)
        mine = step_rows(eps, learner, seed)
        rows += mine
        shift.append(
            {
                "learner": learner,
                "train_seed": seed,
                "on_expert_states": disagreement(policy, ref_obs, ref_labels),
                "on_own_states": float(np.mean([r["disagree"] for r in mine])),
                "crash_rate": float(np.mean([e.trajectory.crashed for e in eps])),
            }
        )
        print(f"{learner} seed {seed}: {shift[-1]}", file=sys.stderr, flush=True)
    steps = pd.DataFrame(rows)
    (out / "plots").mkdir(parents=True, exist_ok=True)
    steps.to_csv(out / "steps.csv", index=False)
    sl, diff = slopes(steps, seed=0)
    sl.to_csv(out / "slopes.csv", index=False)
    shift_df = pd.DataFrame(shift)
    shift_df.to_csv(out / "shift.csv", index=False)
    min_alive = max(10, len(seeds))
    plot_curves(
        per_step(steps, "disagree", 1),
        "disagreement with the expert | alive",
        out / "plots" / "disagreement.png",
        min_alive,
    )
    plot_curves(
        per_step(steps, "crash", 2),
        "hazard P(crash at t | alive)",
        out / "plots" / "hazard.png",
        min_alive,
    )
    learners = list(dict.fromkeys(m[0] for m in models))  # the order of --learners
    wall = time.perf_counter() - t0
    command = " ".join(
        ["python", "scripts/compounding.py", *(argv if argv is not None else sys.argv[1:])]
    )
    by_learner = "; ".join(
        f"{a}: seeds {sorted(s for b, s, _, _ in models if b == a)}" for a in learners
    )
    text = "\n".join(
        [
            f"# Compounding error: {', '.join(learners)} with the `{expert_name}` demonstrator",
            "",
            f"`{command}` ({wall:.0f} s)",
            "",
            f"{len(models)} models ({by_learner}), each driven on evaluation seeds "
            f"{seeds[0]}-{seeds[-1]} ({len(seeds)} episodes a model) on `{preset}` with the "
            "expert labelling every visited state; the expert drives the same seeds for the "
            "states it would show.",
            "",
            verdict(diff, learners[0], learners[1]) if len(diff) else "",
            "",
            "## Distribution shift: disagreement on the expert's states and on the learner's own",
            "",
            shift_table(shift_df).to_markdown(index=False),
            "",
            "## Growth per step (least-squares slope, 95 % episode bootstrap within seeds)",
            "",
            sl.to_markdown(index=False, floatfmt=".4f"),
            "",
            diff.to_markdown(index=False, floatfmt=".4f") if len(diff) else "",
            "",
            "![disagreement](plots/disagreement.png) ![hazard](plots/hazard.png)",
            "",
            f"Curves drawn where at least {min_alive} episodes are alive; slopes use every step.",
        ]
    )
    manifest = {
        "command": command,
        "expert": expert_name,
        "seeds": [seeds[0], seeds[-1]],
        "models": [str(m[2]) for m in models],
        "wall_time_s": wall,
    }
    write_summary(out, text, manifest)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(exit_code(main, "compounding"))
