"""Why does a policy crash? Replays each crash and asks the planner expert about its last steps.

    python scripts/diagnose_crashes.py --policy MODEL --expert cautious --seed 200000 \\
        --episodes 100 --workers 2 --out DIR

The policy drives ``--episodes`` episodes from ``--seed`` (default: the evaluation seeds). Each
episode that ends in a crash at step T is re-simulated (highway-env is deterministic given the
seed and the actions; checked against the stored observations) to the states T-k,
k = 1 .. ``--lookback``, and in each of them:

* the expert's ``Q(s, .)`` gives the regret of the policy's action,
  ``max_a Q(s, a) - Q(s, a_policy)`` (AggreVaTe's cost, Ross & Bagnell 2014): the planner's
  value the action lost (a crash costs about the collision weight, 5 for the shipped experts);
* the expert takes over on a copy of the simulator for ``--takeover`` steps: does it still
  crash? If not, the crash was avoidable from there, and the policy's steps from there on
  caused it;
* the observation's own view of the lane the action leads into: a vehicle alongside (leader or
  follower within ``CLOSE_GAP``, a car length), and the TTC risk there. When it shows the
  danger, the information was in the policy's input and the mistake is the policy's; when it
  does not, the observation lacks it.

Writes ``crashes.csv`` (one row per crash and k), ``summary.md`` and ``manifest.json``.
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from drive_il.bench.report import write_summary
from drive_il.cli.common import POLICY_HELP, exit_code
from drive_il.data.rollout import collect, replay
from drive_il.envs import get_preset, make_env
from drive_il.errors import DriveILError
from drive_il.experts import load_expert
from drive_il.features import action_features
from drive_il.planners.ttc_vi import TTCPlanner
from drive_il.policies import load_policy
from drive_il.seeds import EVAL_SEED_BASE
from drive_il.spaces import ACTIONS, GAP_SCALE, LANE_CHANGE_ACTIONS, OBS_DIM
from drive_il.types import Trajectory

CLOSE_GAP = 5.0
"""[m] a leader or follower gap below this (a car length) counts as a vehicle alongside."""


def target_lane_view(obs: np.ndarray, action: int) -> dict[str, Any]:
    """What a ``features`` observation shows of the lane ``action`` leads into: whether it
    exists, a vehicle alongside there (a leader or follower gap below ``CLOSE_GAP``), and its
    TTC risk, read off :func:`~drive_il.features.action_features`. Only for lane changes; other
    actions stay in the current lane (None)."""
    if action not in LANE_CHANGE_ACTIONS or obs.shape != (OBS_DIM,):
        return {"target_lane_exists": None, "alongside_in_view": None, "target_ttc_risk": None}
    f = action_features(obs[None])[0, action]  # exists, risk, leader (3), follower (3), ...
    exists = bool(f[0] > 0.5)
    close = CLOSE_GAP / GAP_SCALE
    alongside = exists and ((f[2] > 0.5 and f[3] < close) or (f[5] > 0.5 and f[6] < close))
    return {
        "target_lane_exists": exists,
        "alongside_in_view": bool(alongside),
        "target_ttc_risk": float(f[1]) if exists else None,
    }


def expert_takes_over(env: Any, expert: TTCPlanner, obs: Any, steps: int) -> bool:
    """True when the greedy ``expert``, driving a copy of ``env`` from its current state for up to
    ``steps`` steps, crashes."""
    sim = copy.deepcopy(env)
    for _ in range(steps):
        a = int(np.argmax(expert.action_probs(obs, sim)))
        obs, _, terminated, truncated, _ = sim.step(a)
        if sim.unwrapped.vehicle.crashed:
            return True
        if terminated or truncated:
            break
    return False


def diagnose(
    env: Any, expert: TTCPlanner, tr: Trajectory, lookback: int, takeover: int
) -> list[dict[str, Any]]:
    """One row per k = 1 .. lookback (as far as the episode goes back) of a crashed episode."""
    n = len(tr.acts)
    wanted = {n - k: k for k in range(1, lookback + 1) if n - k >= 0}
    rows = []
    for t, obs in replay(env, tr):
        if t not in wanted:
            continue
        q = np.asarray(expert.q_values(env.unwrapped), dtype=float)
        a = int(tr.acts[t])
        rows.append(
            {
                "seed": int(tr.seed),
                "crash_step": n,
                "k": wanted[t],
                "action": ACTIONS[a],
                "expert_action": ACTIONS[int(np.argmax(q))],
                "regret": float(q.max() - q[a]),
                "expert_crashes_from_here": expert_takes_over(env, expert, obs, takeover),
                **target_lane_view(np.asarray(tr.obs[t], dtype=float), a),
            }
        )
    return rows


def summarize(df: pd.DataFrame, episodes: int, crashes: int) -> str:
    """Markdown: per k, the policy's regret and how often the expert avoids the crash; at k = 1,
    the crashing actions and what the observation showed of their target lane."""
    lines = [f"{crashes} crashes in {episodes} episodes ({crashes / max(episodes, 1):.1%})", ""]
    if df.empty:
        return "\n".join(lines)
    per_k = df.groupby("k").agg(
        crashes=("seed", "size"),
        mean_regret=("regret", "mean"),
        costly_share=("regret", lambda r: float((r > 1.0).mean())),
        expert_avoids=("expert_crashes_from_here", lambda c: float((~c.astype(bool)).mean())),
    )
    lines += [
        "Per step before the crash (k = 1: the last action): the policy's regret under the "
        "expert's Q, the share of those actions with regret > 1, and the share of crashes the "
        "expert avoids when it takes over there.",
        "",
        per_k.to_markdown(floatfmt=".3f"),
        "",
    ]
    last = df[df["k"] == 1]
    counts = last["action"].value_counts()
    lines.append(
        "Last actions: " + ", ".join(f"{a} {int(c)}" for a, c in counts.items()) + ".",
    )
    lc = last[last["target_lane_exists"].notna()]
    if len(lc):
        shown = int(lc["alongside_in_view"].astype(bool).sum())
        none = int((~lc["target_lane_exists"].astype(bool)).sum())
        lines.append(
            f"Of the {len(lc)} last actions that are lane changes, {shown} lead into a lane where "
            f"the observation shows a vehicle alongside (gap < {CLOSE_GAP:g} m), and {none} "
            "point off the road (the planner treats them as IDLE)."
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--policy", required=True, help=f"the policy that crashes: {POLICY_HELP}")
    ap.add_argument("--expert", default="fast", help="planner expert that judges (experts/NAME)")
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=EVAL_SEED_BASE, help="first episode seed")
    ap.add_argument("--lookback", type=int, default=3, help="steps before each crash to examine")
    ap.add_argument("--takeover", type=int, default=10, help="steps the expert drives a copy")
    ap.add_argument("--workers", type=int, default=1, help="processes for the rollouts")
    ap.add_argument("--out", default="reports/crashes")
    args = ap.parse_args(argv)
    for name in ("episodes", "lookback", "takeover", "workers"):
        if getattr(args, name) < 1:
            raise DriveILError(f"--{name} must be >= 1, got {getattr(args, name)}")
    preset = get_preset(args.preset)
    expert = load_expert(args.expert)
    policy = load_policy(args.policy)
    obs_type = getattr(policy, "obs_type", "features")

    t0 = time.perf_counter()
    seeds = [args.seed + i for i in range(args.episodes)]
    eps = collect(policy, preset, seeds, obs_type=obs_type, workers=args.workers)
    crashed = [e.trajectory for e in eps if e.trajectory.crashed]
    env = make_env(preset, obs_type=obs_type)
    try:
        rows = [
            r for tr in crashed for r in diagnose(env, expert, tr, args.lookback, args.takeover)
        ]
    finally:
        env.close()
    df = pd.DataFrame(rows)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "crashes.csv", index=False)
    command = " ".join(["python", "scripts/diagnose_crashes.py", *(argv or sys.argv[1:])])
    text = summarize(df, len(eps), len(crashed))
    mean_return = float(np.mean([e.stats["return"] for e in eps]))
    header = f"# Crash diagnosis: {policy.name} judged by expert:{args.expert}\n\n`{command}`\n\n"
    header += f"Seeds {seeds[0]}-{seeds[-1]} on `{preset.name}`; mean return {mean_return:.2f}.\n\n"
    manifest = {
        "command": command,
        "policy": args.policy,
        "expert": args.expert,
        "seeds": [seeds[0], seeds[-1]],
        "episodes": len(eps),
        "crashes": len(crashed),
        "mean_return": mean_return,
        "wall_time_s": time.perf_counter() - t0,
    }
    write_summary(out, header + text, manifest)
    print(header + text)
    return 0


if __name__ == "__main__":
    sys.exit(exit_code(main, "diagnose_crashes"))
