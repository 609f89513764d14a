"""Offline RL against behavioral cloning on the same logs (reports/offline-rl).

    python scripts/offline_rl.py --log mixed=/tmp/orl/logs/mixed --log eps03=/tmp/orl/logs/eps03 \
        --split-loggers mixed --plan mixed:0,clean:0,eps03:0,mixed:1,mixed:2 \
        --eval-episodes 50 --eval-seed 4100000 --out reports/offline-rl/results.json

Every learner of :data:`LEARNERS` is trained on each (log, training seed) of ``--plan`` and its
policy rolled out on the evaluation seeds ``--eval-seed ..``; the expert and the random policy
are rolled out once on the same seeds (the normalized score's ends). ``--split-loggers NAME``
adds the logs of each logger of the mixed log ``NAME`` (the episodes it drove), named after
the logger's expert (``clean`` for ``expert:fast``; ``mixed#2`` gives ``clean#2``). A plan
item ``LOG/N:SEED`` trains on the log's first ``N`` episodes (the dataset-size curve); ``#k``
names one of several independent logs of the same kind, which the figures pool. For the
Q-learners, each evaluation episode also records the network's value of its own greedy policy
at the start state, ``max_a Q(s0, a)``, and the episode's discounted return (the Monte Carlo
value). Results are written after every run (a partial file is a valid one).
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

LEARNERS = ("bc", "bc-greedy", "filtered-bc", "fqi", "cql", "bcq")
"""What every log is given to; filtered-bc acts greedily (see the report)."""
SPLIT_NAMES = {"expert:fast": "clean"}
"""A logger's sub-log name where it is not the style's own (``expert:cautious`` -> ``cautious``)."""


def split_name(policy: str) -> str:
    return SPLIT_NAMES.get(policy, policy.removeprefix("expert:"))


def load_logs(specs: list[str], split: list[str]) -> dict[str, Any]:
    from drive_il.data.demos import DatasetSource
    from drive_il.data.io import load_extras

    logs: dict[str, Any] = {}
    for spec in specs:
        name, _, path = spec.partition("=")
        demos = DatasetSource(Path(path)).load()
        logs[name] = demos
        if name in split:
            extras = load_extras(path)
            for i, policy in enumerate(_loggers(path)):
                keep = tuple(
                    tr for tr, ex in zip(demos.trajectories, extras) if int(ex["logger"]) == i
                )
                _, hash_, index = name.partition("#")
                sub = split_name(policy) + hash_ + index
                logs[sub] = dataclasses.replace(demos, trajectories=keep)
    return logs


def _loggers(path: str) -> list[str]:
    from drive_il.data.io import read_metadata

    return [lg["policy"] for lg in read_metadata(path)["loggers"]]


def plan_item(item: str) -> tuple[str, int | None, int]:
    """``LOG[/N]:SEED`` as (log name, first-N episodes or None for all, training seed)."""
    head, _, seed_text = item.partition(":")
    log, _, size_text = head.partition("/")
    return log, (int(size_text) if size_text else None), int(seed_text)


def config_for(name: str, steps: int, sets: dict[str, float] | None = None) -> Any:
    """The learner's default config (filtered BC greedy, the Q-learners at ``steps`` gradient
    steps), with ``sets``' ``LEARNER.FIELD`` values for this learner replaced (validated)."""
    from drive_il.algos.registry import get

    cfg = get(name).default_config()
    if name == "filtered-bc":
        cfg = dataclasses.replace(cfg, bc=dataclasses.replace(cfg.bc, greedy=True))
    if hasattr(cfg, "q"):
        cfg = dataclasses.replace(cfg, q=dataclasses.replace(cfg.q, steps=steps))
    mine = {k.partition(".")[2]: v for k, v in (sets or {}).items() if k.partition(".")[0] == name}
    if mine:
        cfg = dataclasses.replace(cfg, **mine)
        cfg.validate()
    return cfg


def parse_sets(items: list[str], learners: list[str]) -> dict[str, float]:
    """``LEARNER.FIELD=NUMBER`` items (a top-level numeric field of a learner that runs)."""
    from drive_il.algos.registry import get
    from drive_il.cli.options import field_value
    from drive_il.errors import DriveILError

    out: dict[str, float] = {}
    for item in items:
        key, eq, text = item.partition("=")
        name, dot, field = key.partition(".")
        if not eq or not dot or name not in learners:
            raise DriveILError(f"--set {item!r}: use LEARNER.FIELD=NUMBER for one of {learners}")
        cfg = get(name).default_config()
        cur = getattr(cfg, field, None)
        if isinstance(cur, bool) or not isinstance(cur, (int, float)):
            raise DriveILError(f"--set {item!r}: {name} has no numeric field {field!r}")
        try:
            out[key] = field_value(cfg, field, text)
        except DriveILError as e:
            raise DriveILError(f"--set {item!r}: {e}") from None
    return out


def rollout(policy: Any, seeds: list[int], gamma: float) -> list[dict[str, Any]]:
    from drive_il.algos.offline.data import discounted_returns
    from drive_il.data.rollout import collect

    eps = collect(policy, "fast", seeds, obs_type="features")
    rows = []
    for e in eps:
        tr = e.trajectory
        row = {
            "seed": tr.seed,
            "return": tr.ret,
            "crashed": tr.crashed,
            "length": len(tr),
            "mc_value": discounted_returns(tr.rews, gamma),
        }
        values = getattr(policy, "values", None)
        if values is not None:
            row["q_value"] = float(values(tr.obs[:1])[0])
        rows.append(row)
    return rows


def summary(rows: list[dict[str, Any]]) -> dict[str, float]:
    out = {
        "return": float(np.mean([r["return"] for r in rows])),
        "crash_rate": float(np.mean([r["crashed"] for r in rows])),
        "mc_value": float(np.mean([r["mc_value"] for r in rows])),
        "episodes": len(rows),
    }
    if rows and "q_value" in rows[0]:
        out["q_value"] = float(np.mean([r["q_value"] for r in rows]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", action="append", required=True, metavar="NAME=PATH")
    ap.add_argument("--split-loggers", action="append", default=[], metavar="NAME")
    ap.add_argument("--plan", required=True, help="comma-separated LOG:SEED runs, in order")
    ap.add_argument("--learners", default=",".join(LEARNERS))
    ap.add_argument("--eval-episodes", type=int, default=50)
    ap.add_argument("--eval-seed", type=int, default=4_100_000)
    ap.add_argument("--steps", type=int, default=5_000, help="Q-learners' gradient steps")
    ap.add_argument(
        "--expert", default="fast",
        help="the expert whose return is the normalized score's 1 (rolled out on the same seeds)",
    )  # fmt: skip
    ap.add_argument("--set", action="append", default=[], metavar="LEARNER.FIELD=X",
                    help="a learner's config value, e.g. cql.alpha=0.3 (repeatable)")  # fmt: skip
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    sets = parse_sets(args.set, args.learners.split(","))

    import torch

    from drive_il.algos.registry import get
    from drive_il.errors import DriveILError
    from drive_il.experts import load_expert
    from drive_il.seeds import eval_seeds
    from drive_il.types import RandomPolicy

    torch.set_num_threads(1)
    expert = load_expert(args.expert)  # an unknown name is bad input, before any work
    out = Path(args.out)
    res: dict[str, Any] = json.loads(out.read_text()) if out.exists() else {}
    res.setdefault("runs", [])
    # results files from before --expert hold the fast expert's references
    reference = res.get("reference_expert", "fast" if res.get("references") else args.expert)
    if reference != args.expert:
        raise DriveILError(
            f"{out} normalizes by expert {reference!r}; --expert {args.expert!r} would mix two"
        )
    res["reference_expert"] = reference
    out.parent.mkdir(parents=True, exist_ok=True)
    command = "python scripts/offline_rl.py " + " ".join(
        [f"--log {s}" for s in args.log]
        + [f"--split-loggers {s}" for s in args.split_loggers]
        + [f"--plan {args.plan}", f"--learners {args.learners}"]
        + [f"--eval-episodes {args.eval_episodes}", f"--eval-seed {args.eval_seed}"]
        + [f"--steps {args.steps}"]
        + ([f"--expert {args.expert}"] if args.expert != "fast" else [])
        + [f"--set {s}" for s in args.set]
        + [f"--out {args.out}"]
    )
    res["sets"] = sets
    if res.get("command"):  # the first invocation of a results file that predates "commands"
        res.setdefault("commands", []).append(res.pop("command"))
    res.setdefault("commands", []).append(command)
    seeds = eval_seeds(args.eval_episodes, args.eval_seed)
    gamma = config_for("fqi", args.steps).q.gamma
    logs = load_logs(args.log, args.split_loggers)
    res["logs"] = {
        name: {
            "episodes": len(d),
            "steps": d.steps,
            "mean_return": float(np.mean([t.ret for t in d.trajectories])),
            "crash_rate": float(np.mean([t.crashed for t in d.trajectories])),
            "seeds": [d.trajectories[0].seed, d.trajectories[-1].seed],
        }
        for name, d in logs.items()
    }

    def save() -> None:
        out.write_text(json.dumps(res, indent=1))

    refs = res.setdefault("references", {})
    for name, make in (("random", RandomPolicy), ("expert", lambda: expert)):
        if name not in refs:
            t0 = time.perf_counter()
            rows = rollout(make(), seeds, gamma)
            refs[name] = {**summary(rows), "eval_time_s": time.perf_counter() - t0}
            save()
            print(name, refs[name], flush=True)
    done = {(r["log"], r.get("size"), r["seed"], r["learner"]) for r in res["runs"]}
    for item in args.plan.split(","):
        log, size, seed = plan_item(item)
        data = logs[log]
        if size is not None:
            data = dataclasses.replace(data, trajectories=data.trajectories[:size])
        for name in args.learners.split(","):
            if (log, size, seed, name) in done:
                continue
            entry = get(name)
            cfg = config_for(name, args.steps, sets)
            t0 = time.perf_counter()
            fit = entry.load().train(cfg, data, seed=seed)
            t1 = time.perf_counter()
            rows = rollout(fit.policy, seeds, gamma)
            run = {
                "log": log,
                "size": size,
                "train_episodes": len(data),
                "transitions": data.steps,
                "data_return": float(np.mean([t.ret for t in data.trajectories])),
                "seed": seed,
                "learner": name,
                "train_time_s": fit.train_time_s,
                "eval_time_s": time.perf_counter() - t1,
                "train_wall_s": t1 - t0,
                **summary(rows),
                "records": [
                    {k: v for k, v in r.items() if isinstance(v, (int, float))} for r in fit.records
                ],
            }
            res["runs"].append(run)
            save()
            print(log, seed, name, {k: run[k] for k in ("return", "crash_rate", "train_time_s")},
                  run.get("q_value"), run["mc_value"], flush=True)  # fmt: skip


if __name__ == "__main__":
    from drive_il.cli import exit_code

    sys.exit(exit_code(main, "offline_rl"))
