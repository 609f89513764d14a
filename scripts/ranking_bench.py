"""The ranking learners (T-REX, D-REX, MWAL) against a ladder of suboptimal demonstrators.

For each training seed: the ladder's demonstrations on that seed's episode block (disjoint across
seeds), training, then the policy's episodes on the evaluation seeds; the expert and the random
policy on the same seeds give the normalized score ``(R - R_random) / (R_expert - R_random)``.
A learned reward is also scored on held-out ladder trajectories (other seeds): its Spearman
correlation with the true return, and the extrapolation picture (true against predicted return of
the demonstrations, the held-out trajectories and the policy's episodes).

    python scripts/ranking_bench.py --learner trex --seeds 0,1,2 --out reports/ranking/trex

Writes OUT/results.json, OUT/summary.md, OUT/manifest.json and OUT/extrapolation-sSEED.png.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np


def _episodes(policy: Any, seeds: list[int]) -> list[Any]:
    from drive_il.data.rollout import collect

    return collect(policy, "fast", seeds)


def _references(path: Path, seeds: list[int]) -> dict[str, Any]:
    """Expert and random returns on the evaluation seeds (cached in ``path``)."""
    if path.exists():
        cached: dict[str, Any] = json.loads(path.read_text())
        if cached["seeds"] == seeds:
            return cached
    from drive_il.policies import load_policy

    ref: dict[str, Any] = {"seeds": seeds}
    for name in ("expert:fast", "random"):
        eps = _episodes(load_policy(name), seeds)
        ref[name] = {
            "return": float(np.mean([e.trajectory.ret for e in eps])),
            "crash_rate": float(np.mean([e.trajectory.crashed for e in eps])),
        }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(ref, indent=1))
    return ref


def _heldout(ladder: str, seeds: list[int], cache: Path) -> list[Any]:
    """The ladder's trajectories on ``seeds`` (kept in ``cache``, outside the repository)."""
    from drive_il.data import load_dataset, save_dataset
    from drive_il.ladder import collect_ladder

    if cache.exists():
        trajs, meta = load_dataset(cache)
        if [int(t.seed) for t in trajs] == seeds:
            return trajs
    trajs = [e.episode.trajectory for e in collect_ladder(ladder, "fast", seeds)]
    save_dataset(cache, trajs, {"expert": ladder, "preset": "fast", "seeds": seeds}, overwrite=True)
    return trajs


def _config(learner: str, opts: list[str]) -> Any:
    from drive_il.algos.registry import get
    from drive_il.cli.options import with_overrides

    return with_overrides(get(learner).default_config(), opts)


def _plot(path: Path, demo: tuple, held: tuple, pol: tuple, title: str) -> None:
    from drive_il.bench.figures import pyplot, save_figure

    plt = pyplot()

    fig, ax = plt.subplots(figsize=(5.2, 4))
    ax.scatter(*held, s=14, c="0.6", label="held-out ladder trajectories")
    ax.scatter(*demo, s=18, c="tab:blue", label="demonstrations")
    ax.scatter(*pol, s=14, c="tab:red", marker="x", label="learned policy")
    b = int(np.argmax(demo[0]))
    ax.scatter(
        [demo[0][b]],
        [demo[1][b]],
        s=120,
        facecolors="none",
        edgecolors="k",
        label="best demonstration",
    )
    ax.set_xlabel("true return")
    ax.set_ylabel("predicted return (learned reward)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    save_figure(fig, path, dpi=110)


def _rounds(
    res: Any, seeds: list[int], r_rand: float, r_exp: float, every: int, final: dict[str, Any]
) -> list[dict[str, Any]]:
    """Every ``every``-th round's reward driving the final policy's planner: score against the
    queries asked. The last round's reward is the final policy's: its row is ``final``'s (all
    the evaluation episodes) instead of a second rollout."""
    from drive_il.algos.reward.model import reward_from_state
    from drive_il.algos.reward.planner_policy import planner_policy
    from drive_il.eval import normalized_score

    out = []
    n = len(res.records)
    for i, (rec, state) in enumerate(zip(res.records, res.model["round_rewards"], strict=True)):
        if i == n - 1:
            out.append({"queries": rec["queries"], **final})
            continue
        if (i + 1) % every:
            continue
        pol = planner_policy(reward_from_state(state), res.config.trex.planner, res.algo)
        eps = _episodes(pol, seeds)
        ret = float(np.mean([e.trajectory.ret for e in eps]))
        out.append(
            {
                "queries": rec["queries"],
                "episodes": len(seeds),
                "normalized": float(normalized_score(ret, r_rand, r_exp)),
                "crash_rate": float(np.mean([e.trajectory.crashed for e in eps])),
            }
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--learner", required=True)
    ap.add_argument("--ladder", default="ladder-fast")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--episodes", type=int, default=18, help="ladder demonstrations per seed")
    ap.add_argument("--eval-seed", type=int, default=1_230_000)
    ap.add_argument("--eval-episodes", type=int, default=100)
    ap.add_argument("--heldout-seed", type=int, default=600_000)
    ap.add_argument("--heldout-episodes", type=int, default=36)
    ap.add_argument(
        "--round-episodes",
        type=int,
        default=0,
        help="also score each round's reward (preferences) on the first N evaluation seeds",
    )
    ap.add_argument("--round-every", type=int, default=1, help="score every K-th round")
    ap.add_argument("--opt", action="append", default=[], help="config field=value")
    ap.add_argument("--out", required=True)
    ap.add_argument("--cache", default="/tmp/ranking-bench-cache", help="held-out trajectories")
    a = ap.parse_args()
    import torch

    torch.set_num_threads(1)  # the machine is shared; one thread is also the fastest here

    from drive_il.algos.registry import get
    from drive_il.algos.reward.model import reward_from_state
    from drive_il.data.demos import ExpertSource
    from drive_il.eval import normalized_score
    from drive_il.ope.ranking import spearman
    from drive_il.seeds import eval_seeds

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = _config(a.learner, a.opt)
    seeds_eval = eval_seeds(a.eval_episodes, a.eval_seed)
    ref = _references(out.parent / f"references-{a.eval_seed}-{a.eval_episodes}.json", seeds_eval)
    r_exp, r_rand = ref["expert:fast"]["return"], ref["random"]["return"]
    held_seeds = list(range(a.heldout_seed, a.heldout_seed + a.heldout_episodes))
    cache = Path(a.cache) / f"heldout-{a.ladder}-{a.heldout_seed}-{a.heldout_episodes}"
    held = _heldout(a.ladder, held_seeds, cache)
    held_ret = [t.ret for t in held]
    rows = []
    for seed in [int(s) for s in a.seeds.split(",")]:
        t0 = time.perf_counter()
        demos = ExpertSource(a.ladder, a.episodes, seed).collect()
        res = get(a.learner).load().train(cfg, demos, seed=seed)
        eps = _episodes(res.policy, seeds_eval)
        rets = np.array([e.trajectory.ret for e in eps])
        demo_ret = [t.ret for t in demos.trajectories]
        row: dict[str, Any] = {
            "seed": seed,
            "demos": len(demos),
            "best_demo_return": max(demo_ret),
            "best_demo_normalized": float(normalized_score(max(demo_ret), r_rand, r_exp)),
            "mean_demo_normalized": float(
                normalized_score(float(np.mean(demo_ret)), r_rand, r_exp)
            ),
            "return": float(rets.mean()),
            "normalized": float(normalized_score(rets.mean(), r_rand, r_exp)),
            "crash_rate": float(np.mean([e.trajectory.crashed for e in eps])),
            "wall_time_s": time.perf_counter() - t0,
            "train_time_s": float(res.train_time_s),
            **{k: v for k, v in res.stats.items() if isinstance(v, (int, float, str))},
        }
        if "reward" in res.model:
            rw = reward_from_state(res.model["reward"])
            pred_held = [float(rw(t.features).sum()) for t in held]
            pred_pol = [float(rw(e.trajectory.features).sum()) for e in eps]
            pred_demo = [float(rw(t.features).sum()) for t in demos.trajectories]
            row["spearman_heldout"] = float(spearman(pred_held, held_ret))
            row["spearman_heldout_and_policy"] = float(
                spearman(pred_held + pred_pol, held_ret + list(rets))
            )
            _plot(
                out / f"extrapolation-s{seed}.png",
                (demo_ret, pred_demo),
                (held_ret, pred_held),
                (list(rets), pred_pol),
                f"{a.learner} seed {seed}: policy {row['normalized']:.2f} normalized, "
                f"best demo {row['best_demo_normalized']:.2f}",
            )
        if a.round_episodes and "round_rewards" in res.model:
            final = {k: row[k] for k in ("normalized", "crash_rate")} | {"episodes": len(eps)}
            row["rounds"] = _rounds(
                res, seeds_eval[: a.round_episodes], r_rand, r_exp, a.round_every, final
            )
        rows.append(row)
        print(json.dumps(row), flush=True)
    summary = {
        "learner": a.learner,
        "options": a.opt,
        "references": ref,
        "heldout_best_normalized": float(normalized_score(max(held_ret), r_rand, r_exp)),
        "rows": rows,
        "mean_normalized": float(np.mean([r["normalized"] for r in rows])),
        "mean_crash_rate": float(np.mean([r["crash_rate"] for r in rows])),
    }
    from drive_il.bench.report import write_json, write_summary

    write_json(out / "results.json", summary)
    cols = ["seed", "best_demo_normalized", "normalized", "return", "crash_rate"]
    cols += [c for c in ("heldout_accuracy", "spearman_heldout") if c in rows[0]]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append(
            "| "
            + " | ".join(f"{r[c]:.3g}" if isinstance(r[c], float) else str(r[c]) for c in cols)
            + " |"
        )
    write_summary(out, "\n".join(lines), {"results": "results.json", "options": a.opt})
    print(json.dumps({k: v for k, v in summary.items() if k != "rows"}))


if __name__ == "__main__":
    main()
