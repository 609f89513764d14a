"""The vectorized lookahead against the reference: same rollouts, Q-values and greedy actions.

    python scripts/check_fast_planner.py --states 10000 [--seed 200000] [--preset fast]
    python scripts/check_fast_planner.py --states 0 --returns reports/sample-quick

States come from episodes on seeds ``seed, seed + 1, ...`` driven in turn by four behaviours,
so that risky situations (crashes, aborted lane changes, close cut-ins) are covered:

* ``expert``  the greedy ``fast`` expert;
* ``eps0.3``  the expert, a uniformly random action with probability 0.3;
* ``random``  uniformly random actions;
* ``weaver``  lane changes and FASTER at random with probability 0.8, the expert otherwise.

In every visited state the lookahead of the experts' planner (3 steps, radius 50 m) is simulated
by :func:`~drive_il.planners.ttc_vi.reference_rollouts` and by
:func:`~drive_il.planners.ttc_vi.fast_rollouts`; the rollouts (features, steps, crash flags, end
cells), the Q-values of the ``fast``, ``right_lane`` and ``cautious`` experts and their greedy
actions are compared for exact equality. ``--returns DIR`` re-evaluates those experts on the
evaluation seeds of a committed report's ``results.csv`` and compares every episode's metrics.
The summary is printed and, with ``--out``, written as JSON.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from drive_il.envs import make_env
from drive_il.experts import load_expert
from drive_il.features import N_ACTIONS, ttc_grid
from drive_il.planners.ttc_vi import (
    Rollouts,
    TTCPlanner,
    candidate_groups,
    fast_rollouts,
    q_to_probs,
    reference_rollouts,
)

EXPERTS = ("fast", "right_lane", "cautious")
BEHAVIOURS = ("expert", "eps0.3", "random", "weaver")
FIELDS = ("phi", "steps", "crashed", "end", "rep")


def same_rollouts(a: Rollouts, b: Rollouts) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in FIELDS)


def with_rollouts(planner: TTCPlanner, ro: Rollouts) -> TTCPlanner:
    """The planner scoring the given (precomputed) rollouts."""
    return TTCPlanner(planner.reward, planner.cfg, rollouts=lambda *_: ro)


def behaviour_action(kind: str, greedy: int, rng: np.random.Generator) -> int:
    if kind == "random" or (kind == "eps0.3" and rng.random() < 0.3):
        return int(rng.integers(N_ACTIONS))
    if kind == "weaver" and rng.random() < 0.8:
        return int(rng.choice([0, 2, 3]))
    return greedy


def check_states(n_states: int, seed: int, preset: str) -> dict[str, Any]:
    """Compare both lookaheads on ``n_states`` visited states (see the module doc)."""
    planners = {name: load_expert(name) for name in EXPERTS}
    cfg = planners["fast"].cfg
    env = make_env(preset)
    counts: Counter[str] = Counter()
    mismatches: list[dict[str, Any]] = []
    t_ref = t_fast = 0.0
    ep = 0
    while counts["states"] < n_states:
        kind = BEHAVIOURS[ep % len(BEHAVIOURS)]
        s = seed + ep
        ep += 1
        env.reset(seed=s)
        u = env.unwrapped
        rng = np.random.default_rng(s)
        done = False
        while not done and counts["states"] < n_states:
            shape = ttc_grid(u).shape
            groups = candidate_groups(u)
            t0 = time.perf_counter()
            ref = reference_rollouts(u, cfg, shape, groups)
            t1 = time.perf_counter()
            fast = fast_rollouts(u, cfg, shape, groups)
            t_fast += time.perf_counter() - t1
            t_ref += t1 - t0
            counts["states"] += 1
            counts[f"states_{kind}"] += 1
            counts["candidate_crashes"] += int(ref.crashed[list(groups)].sum())
            if fast is None:
                counts["fallbacks"] += 1
                fast = ref
            ok = same_rollouts(ref, fast)
            greedy = 1
            for name, planner in planners.items():
                q_ref = with_rollouts(planner, ref).q_values(u)
                q_new = with_rollouts(planner, fast).q_values(u)
                a_ref = int(q_to_probs(q_ref, 0.0).argmax())
                a_new = int(q_to_probs(q_new, 0.0).argmax())
                counts[f"action_mismatch_{name}"] += int(a_ref != a_new)
                counts[f"q_mismatch_{name}"] += int(not np.array_equal(q_ref, q_new))
                if name == "fast":
                    greedy = a_ref
            if not ok:
                counts["rollout_mismatch"] += 1
                mismatches.append({"seed": s, "behaviour": kind, "sim_step": int(u.steps)})
            _, _, term, trunc, _ = env.step(behaviour_action(kind, greedy, rng))
            done = term or trunc
    env.close()
    n = counts["states"]
    out: dict[str, Any] = {
        "states": n,
        "episodes": ep,
        "seeds": [seed, seed + ep - 1],
        "preset": preset,
        "counts": dict(sorted(counts.items())),
        "mismatches": mismatches[:20],
        "ms_per_state_reference": 1000 * t_ref / max(n, 1),
        "ms_per_state_fast": 1000 * t_fast / max(n, 1),
    }
    return out


def check_returns(report: Path, preset: str) -> dict[str, Any]:
    """Re-evaluate the experts on a report's evaluation seeds; compare every episode's metrics."""
    import pandas as pd

    from drive_il.eval import METRICS, evaluate

    df = pd.read_csv(report / "results.csv")
    out: dict[str, Any] = {"report": str(report)}
    for name in EXPERTS:
        rows = df[(df["policy"] == f"expert:{name}") & (df["eval_preset"] == preset)]
        rows = rows.sort_values("seed")
        if rows.empty:
            continue
        seeds = rows["seed"].tolist()
        if seeds != list(range(seeds[0], seeds[0] + len(seeds))):
            raise SystemExit(f"{report}: expert:{name} seeds are not consecutive")
        new = evaluate(load_expert(name), preset, len(seeds), seeds[0]).sort_values("seed")
        diff = {m: int((new[m].to_numpy(float) != rows[m].to_numpy(float)).sum()) for m in METRICS}
        out[name] = {
            "seeds": [seeds[0], seeds[-1]],
            "episodes_differing": diff,
            "mean_return_report": float(rows["return"].mean()),
            "mean_return_now": float(new["return"].mean()),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=200_000)
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--returns", type=Path, default=None, help="a report directory")
    ap.add_argument("--out", type=Path, default=None, help="write the summary as JSON here")
    args = ap.parse_args()
    res: dict[str, Any] = {}
    if args.states > 0:
        res["states"] = check_states(args.states, args.seed, args.preset)
    if args.returns is not None:
        res["returns"] = check_returns(args.returns, args.preset)
    text = json.dumps(res, indent=1)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
