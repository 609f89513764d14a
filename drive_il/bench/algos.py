"""The algorithms a sweep can run: name -> ``fn(spec, ctx) -> row``.

Every row that evaluates a policy carries ``policy`` and ``episodes`` (one dict per evaluation
episode, the columns of :func:`drive_il.eval.evaluate`). Learners save their model under
``OUT/models/<run_id>.pt`` and return its path as ``model``, so later phases (OPE, videos) can
load it. Demonstrations are collected once per (expert, preset, obs type, seed) at the largest
budget of the sweep; a learner with budget ``b`` uses the first ``b`` episodes (nested budgets).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from drive_il.bench.runner import RunContext, RunSpec
from drive_il.envs import DriveILError
from drive_il.eval import EVAL_SEED_BASE, evaluate
from drive_il.types import Policy, RandomPolicy, Trajectory

AlgoFn = Callable[[RunSpec, RunContext], dict[str, Any]]
DEMO_SEED_STRIDE = 10_000


def demo_seeds(seed: int, budget: int) -> list[int]:
    """Demonstration seeds of training seed ``seed``: nested prefixes, below EVAL_SEED_BASE."""
    first = seed * DEMO_SEED_STRIDE
    if budget > DEMO_SEED_STRIDE or first + budget > EVAL_SEED_BASE:
        raise DriveILError(f"training seed {seed} / budget {budget} reach the evaluation seeds")
    return list(range(first, first + budget))


def demos_path(ctx: RunContext, expert: str, preset: str, obs_type: str, seed: int) -> Path:
    return ctx.root / "cache" / f"demos-{expert}-{preset}-{obs_type}-s{seed}"


def load_demos(
    ctx: RunContext, expert: str, preset: str, obs_type: str, seed: int, budget: int
) -> list[Trajectory]:
    """The first ``budget`` demonstrations, from the cache written by the ``demos`` run (or
    collected now, deterministically, if the cache is missing or too small)."""
    from drive_il.data import load_dataset

    path = demos_path(ctx, expert, preset, obs_type, seed)
    if path.exists():
        trajs, _ = load_dataset(path)
        if len(trajs) >= budget:
            return trajs[:budget]
    return _collect_demos(ctx, expert, preset, obs_type, seed, budget)[:budget]


def _collect_demos(
    ctx: RunContext, expert: str, preset: str, obs_type: str, seed: int, budget: int
) -> list[Trajectory]:
    from drive_il.data import save_dataset
    from drive_il.data.rollout import collect
    from drive_il.experts import load_expert

    seeds = demo_seeds(seed, budget)
    eps = collect(load_expert(expert), preset, seeds, obs_type=obs_type)
    trajs = [e.trajectory for e in eps]
    meta = {"expert": expert, "preset": preset, "obs_type": obs_type, "seeds": seeds}
    save_dataset(demos_path(ctx, expert, preset, obs_type, seed), trajs, meta, overwrite=True)
    return trajs


def eval_row(policy: Policy, spec: RunSpec, obs_type: str = "features") -> dict[str, Any]:
    """Evaluate on the spec's evaluation preset (and its transfer preset, if any): one record per
    episode tagged with its ``eval_preset``."""
    import pandas as pd

    targets = [(spec.eval_preset, spec.eval_episodes)]
    if spec.opts.get("transfer"):
        targets.append((spec.opts["transfer"], int(spec.opts["transfer_episodes"])))
    frames = []
    for preset, n in targets:
        df = evaluate(policy, preset, n, EVAL_SEED_BASE, obs_type=obs_type)
        df["eval_preset"] = preset
        frames.append(df)
    df = pd.concat(frames, ignore_index=True)
    main = df[df["eval_preset"] == spec.eval_preset]
    return {
        "policy": policy.name,
        "episodes": df.to_dict(orient="records"),
        "return": float(main["return"].mean()),
        "crash_rate": float(main["crashed"].mean()),
    }


# -- phase 0 -------------------------------------------------------------------------------------
def run_demos(spec: RunSpec, ctx: RunContext) -> dict[str, Any]:
    o = spec.opts
    trajs = _collect_demos(
        ctx,
        o.get("expert", "fast"),
        spec.preset,
        o.get("obs_type", "features"),
        spec.seed,
        spec.budget,
    )
    return {
        "policy": f"demos:{o.get('expert', 'fast')}",
        "demo_return": sum(t.ret for t in trajs) / len(trajs),
        "demo_crash_rate": sum(t.crashed for t in trajs) / len(trajs),
        "demo_steps": sum(len(t) for t in trajs),
    }


def run_expert(spec: RunSpec, ctx: RunContext) -> dict[str, Any]:
    from drive_il.experts import load_expert

    expert = load_expert(
        spec.opts.get("expert", "fast"), temperature=spec.opts.get("temperature", 0.0)
    )
    row = eval_row(expert, spec)
    t = expert.timings
    row["decision_ms_vi"] = 1000 * t.vi / max(t.decisions, 1)
    row["decision_ms_lookahead"] = 1000 * t.lookahead / max(t.decisions, 1)
    return row


def run_random(spec: RunSpec, ctx: RunContext) -> dict[str, Any]:
    return eval_row(RandomPolicy(), spec)


ALGOS: dict[str, AlgoFn] = {
    "demos": run_demos,
    "expert": run_expert,
    "random": run_random,
}
