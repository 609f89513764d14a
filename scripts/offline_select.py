"""Checkpoint selection by off-policy evaluation for the offline Q-learners (reports/offline-rl).

    python scripts/offline_select.py --log LOGS/mixed --train-episodes 150 \
        --learners fqi,cql,bcq --seeds 0,1,2 --eval-episodes 30 --eval-seed 4110000 \
        --out reports/offline-rl/selection

An offline learner has to pick its checkpoint without deploying it. Each learner is trained on
the log's first ``--train-episodes`` episodes (its checkpoints every K gradient steps kept in
the model); the log's remaining episodes are held out, and every checkpoint is scored on them
without a rollout:

- ``fqe``: the direct method, ``(1/n) sum_i V(s_0^i)`` of a linear FQE fit of the checkpoint's
  greedy policy (Le, Voloshin & Yue 2019), cross-fitted over two folds of the held-out episodes;
- ``wdr``: weighted doubly robust (Thomas & Brunskill 2016) with the behaviour probabilities the
  log recorded and the same FQE as its model (uncovered target mass reported, not refused).

Then every checkpoint is rolled out on the evaluation seeds (its true value) and, per (learner,
training seed), the report gives the checkpoint each estimator selects, its normalized true
score against the best checkpoint's (the regret) and against the last checkpoint's. Both ends of
the normalized score (the ``fast`` expert and the random policy) are rolled out on the same
seeds. The estimates are undiscounted (gamma 1), as the score is. Results are written after
every run; a rerun with the same ``--out`` continues.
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
from offline_rl import config_for, rollout, summary

from drive_il.cli.common import exit_code
from drive_il.errors import DriveILError

ESTIMATES = ("fqe", "wdr")


def held_out_estimates(policy: Any, held_out: list[Any]) -> dict[str, float]:
    """The checkpoint's value on the held-out episodes by each of :data:`ESTIMATES`: one FQE
    fit (the inputs :func:`drive_il.ope.offline.evaluate_offline` gives it) serves as the
    direct estimate and as WDR's model."""
    from drive_il.ope.estimators import estimate_from_distributions
    from drive_il.ope.fqe import fqe_values
    from drive_il.ope.fqe_features import default_fqe_features

    dists = [policy.batch_probs(np.asarray(tr.obs[:-1])) for tr in held_out]
    rewards, actions = [tr.rews for tr in held_out], [tr.acts for tr in held_out]
    q, v = fqe_values(
        default_fqe_features(held_out),
        actions,
        rewards,
        [tr.dones for tr in held_out],
        dists,
        gamma=1.0,
        n_iterations=max(len(tr) for tr in held_out),
        ridge=1.0,
        folds=2,
    )
    wdr = estimate_from_distributions(
        rewards,
        [tr.behavior_probs for tr in held_out],
        dists,
        actions,
        estimator="wdr",
        gamma=1.0,
        on_uncovered="report",
        q_values=q,
        v_values=v,
        n_bootstrap=1,
    )
    return {
        "fqe": float(np.mean([vi[0] for vi in v])),
        "wdr": float(wdr.value),
        "wdr_uncovered_mass": float(wdr.uncovered_mass),
        "wdr_ess_over_n": float(wdr.ess / wdr.n),
    }


def normalized(ret: float, refs: dict[str, Any]) -> float:
    lo, hi = refs["random"]["return"], refs["expert"]["return"]
    return (ret - lo) / (hi - lo)


def selection(run: dict[str, Any], refs: dict[str, Any]) -> dict[str, Any]:
    """Per estimator: the selected checkpoint, its true normalized score, the regret against the
    best checkpoint and the gain over the last."""
    true = [normalized(c["return"], refs) for c in run["checkpoints"]]
    best, last = max(true), true[-1]
    out: dict[str, Any] = {"best": best, "last": last, "best_index": int(np.argmax(true))}
    for name in ESTIMATES:
        est = [c["estimates"][name] for c in run["checkpoints"]]
        pick = int(np.nanargmax(est))
        out[name] = {
            "index": pick,
            "true": true[pick],
            "regret": best - true[pick],
            "over_last": true[pick] - last,
        }
    return out


def table(folders: list[Path]) -> str:
    """The selection of every run in ``folders`` (each an ``--out`` of this script) as a
    markdown table, then each estimator's mean regret and gain over the last checkpoint."""
    runs = [r for f in folders for r in json.loads((f / "results.json").read_text())["runs"]]
    head = "| learner | seed | best (checkpoint) | last | " + " | ".join(
        f"{e}: picked, true, regret" for e in ESTIMATES
    )
    lines = [head + " |", "|---" * (4 + len(ESTIMATES)) + "|"]
    for r in sorted(runs, key=lambda r: (r["learner"], r["seed"])):
        sel = r["selection"]
        cells = [f"{r['learner']}", f"{r['seed']}", f"{sel['best']:.3f} ({sel['best_index']})"]
        cells.append(f"{sel['last']:.3f}")
        cells += [f"{sel[e]['index']}, {sel[e]['true']:.3f}, {sel[e]['regret']:.3f}"
                  for e in ESTIMATES]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    for e in ESTIMATES:
        regret = np.mean([r["selection"][e]["regret"] for r in runs])
        gain = np.mean([r["selection"][e]["over_last"] for r in runs])
        lines.append(f"\n{e}: mean regret {regret:.3f}, mean gain over the last {gain:+.3f}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--summarize", nargs="+", type=Path, metavar="DIR", help="print the table")
    ap.add_argument("--log", help="a drive-il log with rewards")
    ap.add_argument("--train-episodes", type=int)
    ap.add_argument("--learners", default="fqi,cql,bcq")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--eval-episodes", type=int, default=30)
    ap.add_argument("--eval-seed", type=int, default=4_110_000)
    ap.add_argument("--steps", type=int, default=5_000, help="gradient steps")
    ap.add_argument("--workers", type=int, default=1, help="rollout processes")
    ap.add_argument("--every", type=int, default=1,
                    help="score every N-th checkpoint (the last always)")  # fmt: skip
    ap.add_argument("--out", help="folder: results.json")
    args = ap.parse_args()
    if args.summarize:
        print(table(args.summarize))
        return
    if args.log is None or args.train_episodes is None or args.out is None:
        raise DriveILError("--log, --train-episodes and --out are required (or --summarize DIR)")
    if args.every < 1:
        raise DriveILError(f"--every must be >= 1, got {args.every}")

    import torch

    from drive_il.algos.offline.qnet import policy_from_model
    from drive_il.algos.peers.common import keep_round
    from drive_il.algos.registry import get
    from drive_il.bench.report import provenance
    from drive_il.data.demos import DatasetSource
    from drive_il.experts import load_expert
    from drive_il.seeds import eval_seeds
    from drive_il.types import RandomPolicy

    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "results.json"
    res: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {}
    res.setdefault("provenance", []).append(provenance())
    log = DatasetSource(Path(args.log)).load()
    if not 0 < args.train_episodes < len(log):
        raise SystemExit(f"--train-episodes must lie in 1 .. {len(log) - 1}")
    train = dataclasses.replace(log, trajectories=log.trajectories[: args.train_episodes])
    held_out = list(log.trajectories[args.train_episodes :])
    res["log"] = {"path": args.log, "train": len(train), "held_out": len(held_out)}
    seeds = eval_seeds(args.eval_episodes, args.eval_seed)

    def save() -> None:
        path.write_text(json.dumps(res, indent=1))

    refs = res.setdefault("references", {})
    for name, make in (("random", RandomPolicy), ("expert", lambda: load_expert("fast"))):
        if name not in refs:
            refs[name] = summary(rollout(make(), seeds, 1.0))
            save()
    runs = res.setdefault("runs", [])
    done = {(r["learner"], r["seed"]) for r in runs}
    for seed in (int(s) for s in args.seeds.split(",")):
        for name in args.learners.split(","):
            if (name, seed) in done:
                continue
            t0 = time.perf_counter()
            fit = get(name).load().train(config_for(name, args.steps), train, seed=seed)
            checkpoints = []
            kept = fit.model["checkpoints"]
            for k, ck in enumerate(kept):
                if not keep_round(args.every, k, len(kept)):
                    continue
                policy = policy_from_model(fit.model, name, k)
                t1 = time.perf_counter()
                estimates = held_out_estimates(policy, held_out)
                ope_s = time.perf_counter() - t1
                rows = rollout(policy, seeds, 1.0)
                checkpoints.append(
                    {"step": ck["step"], "estimates": estimates, "ope_s": ope_s, **summary(rows)}
                )
                print(name, seed, ck["step"], estimates, summary(rows)["return"], flush=True)
            run = {"learner": name, "seed": seed, "checkpoints": checkpoints}
            run["selection"] = selection(run, refs)
            run["wall_s"] = time.perf_counter() - t0
            runs.append(run)
            save()
    save()


if __name__ == "__main__":
    sys.exit(exit_code(main, "offline_select"))
