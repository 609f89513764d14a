"""Performance benchmark: env stepping vs. expert collection, expert latency split, worker scaling.

    python scripts/bench_perf.py --out reports/perf [--episodes 8] [--preset fast]

Prints and writes ``perf.json`` and ``perf.md``:
* plain env steps/s (random actions, no policy cost);
* expert collection steps/s with one worker, and the expert's time per decision split into
  value iteration (TTC grid + features + VI) and lookahead;
* collection throughput with 1 and 2 workers on the same seeds, and the speed-up.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from drive_il.data.rollout import collect, run_episode
from drive_il.envs import make_env
from drive_il.experts import load_expert


def plain_steps_per_s(preset: str, steps: int, seed: int) -> float:
    env = make_env(preset)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(int(rng.integers(5)))
        if term or trunc:
            env.reset(seed=int(rng.integers(1 << 30)))
    return steps / (time.perf_counter() - t0)


def expert_latency(preset: str, episodes: int, seed: int) -> dict[str, float]:
    expert = load_expert("fast")
    env = make_env(preset)
    steps = 0
    t0 = time.perf_counter()
    for i in range(episodes):
        steps += len(run_episode(expert, env, seed + i).trajectory)
    wall = time.perf_counter() - t0
    t = expert.timings
    return {
        "collect_steps_per_s_1worker": steps / wall,
        "decision_ms_vi": 1000 * t.vi / t.decisions,
        "decision_ms_lookahead": 1000 * t.lookahead / t.decisions,
        "decision_ms_total": 1000 * (t.vi + t.lookahead) / t.decisions,
        "decisions": t.decisions,
    }


def scaling(preset: str, episodes: int, seed: int) -> dict[str, float]:
    expert = load_expert("fast")
    seeds = list(range(seed, seed + episodes))
    out = {}
    for w in (1, 2):
        t0 = time.perf_counter()
        eps = collect(expert, preset, seeds, workers=w)
        wall = time.perf_counter() - t0
        out[f"episodes_per_s_{w}w"] = episodes / wall
        out[f"steps_per_s_{w}w"] = sum(len(e.trajectory) for e in eps) / wall
    out["speedup_2w"] = out["episodes_per_s_2w"] / out["episodes_per_s_1w"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--steps", type=int, default=300, help="plain env steps to time")
    ap.add_argument("--seed", type=int, default=500_000)
    ap.add_argument("--out", default="reports/perf")
    args = ap.parse_args()

    res: dict[str, float | str | int] = {"preset": args.preset, "episodes": args.episodes}
    res["plain_env_steps_per_s"] = plain_steps_per_s(args.preset, args.steps, args.seed)
    res.update(expert_latency(args.preset, args.episodes, args.seed))
    res["env_step_ms"] = 1000.0 / float(res["plain_env_steps_per_s"])
    res["expert_overhead_in_env_steps"] = float(res["decision_ms_total"]) / float(
        res["env_step_ms"]
    )
    res.update(scaling(args.preset, args.episodes, args.seed + 1000))

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "perf.json").write_text(json.dumps(res, indent=2))
    lines = [
        "# Performance",
        "",
        f"`python scripts/bench_perf.py --preset {args.preset} --episodes {args.episodes}`",
        "",
        "| metric | value |",
        "|---|---|",
    ]
    lines += [
        f"| {k} | {v:.3f} |" if isinstance(v, float) else f"| {k} | {v} |" for k, v in res.items()
    ]
    (out / "perf.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
