"""What each run of a sweep does: name -> ``fn(spec, ctx) -> row`` (:func:`algorithms`).

Every learner in :data:`drive_il.algos.registry.LEARNERS` runs through one function,
:func:`run_learner` (demonstrations, config, train, save, evaluate); the other run kinds are the
references (``expert``, ``random``), the demonstrations themselves (``demos``) and the
off-policy evaluation of the learned policies (``ope``).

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

import numpy as np

from drive_il.bench.store import RUNNER_KEYS, RunContext, RunSpec
from drive_il.errors import DriveILError
from drive_il.seeds import DEMO_SEED_STRIDE, EVAL_SEED_BASE, demo_seeds
from drive_il.types import Policy, RandomPolicy, Trajectory

AlgoFn = Callable[[RunSpec, RunContext], dict[str, Any]]


def expert_of(spec: RunSpec) -> str:
    """The expert a run names in its ``expert`` option (the default expert when absent): the
    style an ``expert`` run evaluates, the demonstrator every other run learns from or logs."""
    from drive_il.experts import DEFAULT_EXPERT

    return str(spec.opts.get("expert", DEFAULT_EXPERT))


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
    from drive_il.ladder import collect_ladder, is_ladder

    seeds = demo_seeds(seed, budget)
    if is_ladder(expert):  # a ladder of suboptimal demonstrators (ranking learners)
        ladder = collect_ladder(expert, preset, seeds, obs_type=obs_type)
        trajs = [e.episode.trajectory for e in ladder]
    else:
        eps = collect(load_expert(expert), preset, seeds, obs_type=obs_type)
        trajs = [e.trajectory for e in eps]
    meta = {"expert": expert, "preset": preset, "obs_type": obs_type, "seeds": seeds}
    save_dataset(demos_path(ctx, expert, preset, obs_type, seed), trajs, meta, overwrite=True)
    return trajs


def eval_row(policy: Policy, spec: RunSpec, obs_type: str = "features") -> dict[str, Any]:
    """Evaluate on the spec's evaluation preset (and its transfer preset, if any): one record per
    episode tagged with its ``eval_preset``."""
    import pandas as pd

    from drive_il.eval import evaluate  # the simulator: imported by runs, not by a sweep's names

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
    expert = expert_of(spec)
    trajs = _collect_demos(
        ctx, expert, spec.preset, spec.opts.get("obs_type", "features"), spec.seed, spec.budget
    )
    return {
        "policy": f"demos:{expert}",
        "demo_return": sum(t.ret for t in trajs) / len(trajs),
        "demo_crash_rate": sum(t.crashed for t in trajs) / len(trajs),
        "demo_steps": sum(len(t) for t in trajs),
    }


def run_expert(spec: RunSpec, ctx: RunContext) -> dict[str, Any]:
    from drive_il.experts import load_expert

    expert = load_expert(expert_of(spec), temperature=spec.opts.get("temperature", 0.0))
    row = eval_row(expert, spec)
    t = expert.timings
    row["decision_ms_vi"] = 1000 * t.vi / max(t.decisions, 1)
    row["decision_ms_lookahead"] = 1000 * t.lookahead / max(t.decisions, 1)
    return row


def run_random(spec: RunSpec, ctx: RunContext) -> dict[str, Any]:
    return eval_row(RandomPolicy(), spec)


RUNS: dict[str, AlgoFn] = {
    "demos": run_demos,
    "expert": run_expert,
    "random": run_random,
}


# -- phase 1: learners ---------------------------------------------------------------------------
def _learner_setup(spec: RunSpec, ctx: RunContext) -> tuple[list[Trajectory], str]:
    obs_type = spec.opts.get("obs_type", "features")
    demos = load_demos(ctx, expert_of(spec), spec.preset, obs_type, spec.seed, spec.budget)
    return demos, obs_type


def compounding_curves(policy: Policy, spec: RunSpec, label: str, episodes: int) -> list[dict]:
    """Per time step: the learner's disagreement with the expert on its own states (up to
    equivalent actions, :func:`~drive_il.algos.cloning.labels.disagrees`), and the cumulative crash
    probability (episodes labeled by the expert, on evaluation seeds)."""
    import numpy as np

    from drive_il.algos.cloning.labels import disagrees, tie_labeler
    from drive_il.data.rollout import collect
    from drive_il.experts import load_expert

    eps = collect(
        policy,
        spec.eval_preset,
        [EVAL_SEED_BASE + i for i in range(episodes)],
        obs_type=getattr(policy, "obs_type", "features"),
        labeler=tie_labeler(load_expert(expert_of(spec))),
    )
    horizon = max(len(e.trajectory) for e in eps)
    dis, alive, crash = np.zeros(horizon), np.zeros(horizon), np.zeros(horizon)
    for e in eps:
        t = e.trajectory
        assert e.labels is not None  # collected with a labeler
        learner = t.behavior_probs.argmax(1)
        dis[: len(t)] += disagrees(learner, e.labels)
        alive[: len(t)] += 1
        if t.crashed:
            crash[len(t) - 1 :] += 1
    x = list(range(1, horizon + 1))
    return [
        {
            "plot": "compounding_disagreement",
            "label": label,
            "x": x,
            "y": (dis / np.maximum(alive, 1)).tolist(),
            "xlabel": "time step",
            "ylabel": "disagreement with the expert",
        },
        {
            "plot": "compounding_crash",
            "label": label,
            "x": x,
            "y": (crash / len(eps)).tolist(),
            "xlabel": "time step",
            "ylabel": "cumulative crash probability",
        },
    ]


def _evaluated(policy: Any, spec: RunSpec, model: Path, extra: dict) -> dict[str, Any]:
    """The row of a trained learner: its evaluation, model path, extras, and (when the sweep asks
    for it at this budget) the compounding-error curves."""
    row = eval_row(policy, spec, getattr(policy, "obs_type", "features"))
    clash = sorted((set(row) | {"model", *RUNNER_KEYS}) & set(extra) - {"curves", "tables"})
    if clash:  # a learner's summary must not shadow the row's own columns
        raise AssertionError(f"{spec.algo} summary keys {clash} shadow the bench row's")
    row.update(extra)
    row["model"] = str(model)
    n = int(spec.opts.get("compounding", 0))
    if n and spec.budget == spec.opts.get("curves_budget", spec.budget):
        row.setdefault("curves", []).extend(compounding_curves(policy, spec, "", n))
    return row


SWEEP_OPTION_FIELDS = {
    "mu_episodes": "episodes",
    "round_eval": "eval_episodes",
    "timesteps": "total_timesteps",
}
"""Sweep options named otherwise than the config field they set."""
RUN_OPTIONS = ("expert", "label", "compounding", "curves_budget", "transfer", "transfer_episodes")
"""Sweep options that steer the run itself, not the learner's config."""


def learner_config(entry: Any, spec: RunSpec) -> Any:
    """The learner's default config with the sweep's options for it applied, then sized to the
    run's budget by the learner's ``for_budget`` (when it has one), checked."""
    import dataclasses

    cfg = entry.default_config()
    fields = {f.name for f in dataclasses.fields(cfg)}
    changes = {}
    for key, value in spec.opts.items():
        if key in RUN_OPTIONS:
            continue
        name = SWEEP_OPTION_FIELDS.get(key, key)
        if name not in fields:
            raise DriveILError(f"sweep option {key!r} is not a field of {type(cfg).__name__}")
        changes[name] = value
    cfg = dataclasses.replace(cfg, **changes)
    for_budget = getattr(entry.load(), "for_budget", None)
    if for_budget is not None:
        cfg = for_budget(cfg, spec.budget)
    cfg.validate()
    return cfg


def run_learner(spec: RunSpec, ctx: RunContext) -> dict[str, Any]:
    """Any registered learner: its demonstrations (the first ``budget`` of the training seed's,
    none for a learner that starts without any), its config, training, the saved model, and the
    evaluation row with the learner's summary, its module's ``bench_curves`` and its records
    (:func:`records_table`)."""
    from drive_il.algos.base import Demos
    from drive_il.algos.registry import get

    entry = get(spec.algo)
    obs_type = spec.opts.get("obs_type", "features")
    expert = expert_of(spec)
    cfg = learner_config(entry, spec)
    if entry.min_demos > 0:
        trajs = load_demos(ctx, expert, spec.preset, obs_type, spec.seed, spec.budget)
    else:
        trajs = []
    demos = Demos(
        tuple(trajs),
        expert=expert,
        preset=spec.preset,
        obs_type=obs_type,
        source={"bench": spec.run_id, "expert": expert, "preset": spec.preset},
    )
    mod = entry.load()
    res = mod.train(cfg, demos, seed=spec.seed, workers=ctx.workers)
    path = res.save(ctx.model_path(spec.run_id), extra={"seed": spec.seed, "run_id": spec.run_id})
    extra: dict[str, Any] = {k: v for k, v in res.summary().items() if k != "algo"}
    curves = getattr(mod, "bench_curves", None)
    if curves is not None:
        extra["curves"] = curves(res)
    hook = getattr(mod, "bench_tables", None)  # the learner's own report tables, if any
    tables = hook(res) if hook is not None else records_table(mod, spec.algo, res.records)
    if any(tables.values()):
        extra["tables"] = tables
    return _evaluated(res.policy, spec, path, extra)


def records_table(mod: Any, algo: str, records: list[dict[str, Any]]) -> dict[str, Any]:
    """A learner's records as one report table: named by its module's ``RECORDS_TABLE`` (else
    ``ALGO_records``; DAgger and the peer's DAgger share ``dagger_rounds``), with the keys of its
    ``RECORDS_COLUMNS`` (else all)."""
    columns = getattr(mod, "RECORDS_COLUMNS", None)
    rows = records if columns is None else [{k: r[k] for k in columns if k in r} for r in records]
    return {str(getattr(mod, "RECORDS_TABLE", f"{algo}_records")): rows}


# -- phase 2: off-policy evaluation of the learned policies --------------------------------------
def _ope_targets(ctx: RunContext, preset: str, expert: str) -> list[tuple[str, str, list[float]]]:
    """(label, policy spec, on-policy returns) of one finished run per algorithm: the largest
    budget, the lowest seed, evaluated on ``preset``; of the experts, the demonstrator only."""
    from drive_il.bench.report import label_of
    from drive_il.bench.store import RowStore

    best: dict[str, dict[str, Any]] = {}
    for r in RowStore(ctx.root).all_rows():
        spec = r["spec"]
        if (
            r.get("status") != "ok"
            or spec["phase"] != 1
            and spec["algo"] not in ("expert", "random")
        ):
            continue
        if spec["eval_preset"] != preset or not r.get("episodes"):
            continue
        if spec["algo"] == "expert" and dict(spec["options"]).get("expert") != expert:
            continue
        lab = label_of(r)
        key = (-spec["budget"], spec["seed"])
        if lab not in best or key < (-best[lab]["spec"]["budget"], best[lab]["spec"]["seed"]):
            best[lab] = r
    out = []
    for lab, r in sorted(best.items()):
        algo = r["spec"]["algo"]
        pol = {"expert": f"expert:{expert}", "random": "random"}.get(algo, r.get("model"))
        if pol:
            rets = [e["return"] for e in r["episodes"] if e.get("eval_preset", preset) == preset]
            out.append((lab, pol, rets))
    return out


def run_ope(spec: RunSpec, ctx: RunContext) -> dict[str, Any]:
    """Log a softmax expert, estimate every learned policy's value offline, compare with the
    on-policy truth of its evaluation run (Spearman and regret@1 across policies, as in DOPE)."""
    from drive_il.ope import ESTIMATORS, ranking
    from drive_il.ope.logs import log_behavior
    from drive_il.ope.offline import evaluate_offline
    from drive_il.ope.targets import target_probs_many
    from drive_il.policies import load_policy
    from drive_il.seeds import LOG_SEED_BASE

    o = spec.opts
    temp = float(o.get("temperature", 0.2))
    expert = expert_of(spec)
    logged = log_behavior(
        expert,
        temperature=temp,
        preset=spec.preset,
        episodes=spec.budget,
        seed=LOG_SEED_BASE + spec.seed * DEMO_SEED_STRIDE,
        workers=ctx.workers,
    )
    targets = _ope_targets(ctx, spec.eval_preset, expert)
    policies = [load_policy(p) for _, p, _ in targets]
    dists = target_probs_many(policies, logged, preset=spec.preset, workers=ctx.workers)
    recs = []
    for (lab, _, rets), d in zip(targets, dists):
        truth = float(np.mean(rets))
        se = float(np.std(rets, ddof=1) / np.sqrt(len(rets))) if len(rets) > 1 else float("nan")
        df = evaluate_offline(logged, d, estimators=o.get("estimators", ESTIMATORS))
        for _, e in df.iterrows():
            recs.append(
                {
                    "policy": lab,
                    "estimator": e["estimator"],
                    "estimate": e["value"],
                    "truth": truth,
                    "truth_se": se,
                    "rel_error": abs(e["value"] - truth) / max(abs(truth), 1e-9),
                    "ci_lo": e["ci_lo"],
                    "ci_hi": e["ci_hi"],
                    "ci_covers": bool(e["ci_lo"] <= truth <= e["ci_hi"]),
                    "ess_over_n": e["ess_over_n"],
                }
            )
    summary = ranking.selection_table(
        sorted(recs, key=lambda r: r["estimator"]), value="estimate", truth="truth"
    )
    for row in summary:
        rs = [r for r in recs if r["estimator"] == row["estimator"]]
        row["median_rel_error"] = float(np.median([r["rel_error"] for r in rs]))
        row["ci_coverage"] = float(np.mean([r["ci_covers"] for r in rs]))
    return {
        "policy": f"expert:{expert}@T={temp:g} (behavior)",
        "logged_episodes": len(logged),
        "tables": {"ope_estimates": recs, "ope_summary": summary},
    }


def _registered_learners() -> dict[str, AlgoFn]:
    from drive_il.algos.registry import LEARNERS

    return {name: run_learner for name in LEARNERS}


RUNS.update(
    {
        "ope": run_ope,
    }
)


def algorithms() -> dict[str, AlgoFn]:
    """Every run a sweep may name: the fixed runs of :data:`RUNS` and every learner registered
    at the time of the call (a learner registered after this module's import included)."""
    return {**RUNS, **_registered_learners()}
