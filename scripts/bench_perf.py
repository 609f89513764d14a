"""Performance benchmark: where an env step's time goes, for the plain env and expert collection.

    python scripts/bench_perf.py --out reports/perf --baseline ../old-checkout [--repeats 3]
    python scripts/bench_perf.py --json /tmp/perf.json       # one run of the importable drive_il

With ``--baseline`` the benchmark runs alternately (new, old, new, old, ...) in child processes,
one with ``PYTHONPATH`` at this checkout, one at the baseline checkout, and reports the median of
each figure side by side; each child measures:

1. **plain env**: ``--steps`` random actions with the features observation: steps/s, the floor
   every rollout pays, and per step highway-env's simulation (vehicle behaviour ``Road.act`` and
   kinematics + collisions ``Road.step``, also per simulation frame), the native observation,
   our observation (TTC grid, leader/follower search, the rest), and highway-env's
   reward/termination/info with the wrappers;
2. **expert collection**: ``--episodes`` episodes of the ``fast`` expert (``run_episode``): steps/s
   and per step the same parts plus the planner (grid features and value iteration; the lookahead:
   copying the nearby vehicles, simulating, scoring) and the rollout's own work; where this
   version has both lookaheads, the episodes are run with each (same seeds);
3. **BC forward**: a BC MLP's ``action_probs`` on one observation (the default architecture;
   the forward pass does not depend on the weights).

Times are exclusive: a part's figure leaves out the parts measured inside it. Every collection
prints a digest (sha256 of the episodes' observations, actions, rewards and features): equal
digests are identical episodes. ``perf.json`` and ``perf.md`` go to ``--out``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


# -- exclusive timers ----------------------------------------------------------------------------
class Meter:
    """Exclusive wall time per named part: a part's time excludes the parts timed inside it."""

    def __init__(self) -> None:
        self.time: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self.stack: list[list[Any]] = []  # [name, start, child time]
        self.undo: list[Callable[[], None]] = []

    @contextmanager
    def part(self, name: str) -> Iterator[None]:
        self.stack.append([name, time.perf_counter(), 0.0])
        try:
            yield
        finally:
            name, t0, child = self.stack.pop()
            dt = time.perf_counter() - t0
            self.time[name] += dt - child
            self.calls[name] += 1
            if self.stack:
                self.stack[-1][2] += dt

    def inside(self, names: set[str]) -> bool:
        return any(frame[0] in names for frame in self.stack)

    def wrap(
        self,
        owner: Any,
        attr: str,
        name: str,
        *,
        only_in: set[str] | None = None,
        not_in: set[str] | None = None,
    ) -> None:
        """Time ``owner.attr`` as part ``name`` (only inside / not inside the given parts)."""
        if owner is None or not hasattr(owner, attr):
            return
        original = owner.__dict__[attr] if attr in getattr(owner, "__dict__", {}) else None
        func = getattr(owner, attr)

        def timed(*args: Any, **kwargs: Any) -> Any:
            if (only_in is not None and not self.inside(only_in)) or (
                not_in is not None and self.inside(not_in)
            ):
                return func(*args, **kwargs)
            with self.part(name):
                return func(*args, **kwargs)

        setattr(owner, attr, timed)
        self.undo.append(lambda: setattr(owner, attr, original if original is not None else func))

    def reset(self) -> None:
        self.time.clear()
        self.calls.clear()

    def restore(self) -> None:
        while self.undo:
            self.undo.pop()()


def _module(name: str) -> Any:
    try:
        return __import__(name, fromlist=["_"])
    except ImportError:
        return None


def instrument(meter: Meter) -> None:
    """Wrap the parts of an env step and of a decision (whatever this version provides)."""
    from highway_env.envs.common.abstract import AbstractEnv
    from highway_env.envs.common.observation import TimeToCollisionObservation
    from highway_env.road.road import Road

    import drive_il.envs as envs
    import drive_il.features as features
    import drive_il.planners.ttc_vi as ttc_vi

    rollout = _module("drive_il.data.rollout")
    fast_sim = _module("drive_il.planners.fast_sim")
    look = {"lookahead"}
    meter.wrap(AbstractEnv, "_simulate", "env.sim.other")
    meter.wrap(Road, "act", "env.sim.behaviour", only_in={"env.sim.other"})
    meter.wrap(Road, "step", "env.sim.kinematics", only_in={"env.sim.other"})
    meter.wrap(TimeToCollisionObservation, "observe", "env.native_obs")
    meter.wrap(getattr(features, "SharedTTCObservation", None), "observe", "env.native_obs")
    wrapper = getattr(envs, "FeatureObservation", None)
    if wrapper is None and hasattr(envs, "_feature_observation"):  # built lazily in later versions
        wrapper = envs._feature_observation()
    meter.wrap(wrapper, "observation", "features.other")
    meter.wrap(features, "compute_ttc_grid", "features.ttc_grid")
    meter.wrap(features, "_leader_gap_speed", "features.leader_search", not_in=look)
    meter.wrap(features, "_straight_leader_gaps", "features.leader_search", not_in=look)
    meter.wrap(rollout, "reward_features", "rollout.reward_features")
    meter.wrap(ttc_vi.TTCPlanner, "q_values", "planner.vi.other")
    meter.wrap(ttc_vi.TTCPlanner, "grid_values", "planner.vi.other")
    meter.wrap(ttc_vi, "grid_features", "planner.vi.grid_features")
    meter.wrap(ttc_vi, "value_iteration", "planner.vi.value_iteration")
    meter.wrap(ttc_vi.TTCPlanner, "lookahead_q", "lookahead")
    meter.wrap(ttc_vi, "light_copy", "lookahead.copy")
    meter.wrap(ttc_vi, "nearby_vehicles", "lookahead.copy", only_in=look)
    meter.wrap(ttc_vi, "simulate_policy_step", "lookahead.simulate")
    meter.wrap(ttc_vi, "reward_features", "lookahead.score_states")
    if fast_sim is not None:
        meter.wrap(fast_sim, "simulate", "lookahead.simulate")
        meter.wrap(fast_sim, "read_scene", "lookahead.copy")
        meter.wrap(fast_sim, "replicate", "lookahead.copy")
        meter.wrap(fast_sim, "ego_features", "lookahead.score_states")


# -- measurements --------------------------------------------------------------------------------
def digest(episodes: list[Any]) -> str:
    h = hashlib.sha256()
    for e in episodes:
        t = e.trajectory
        for a in (t.obs, t.acts, t.rews, t.features):
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


_FRAMES = [1]
"""Simulation frames per policy step of the preset being measured."""


def per_step(meter: Meter, steps: int, wall: float) -> dict[str, float]:
    """Exclusive ms per env step of every part, and the unmeasured rest of the wall time."""
    out = {f"ms_{k}": 1000 * v / steps for k, v in sorted(meter.time.items())}
    out["ms_rest"] = 1000 * (wall - sum(meter.time.values())) / steps
    sim = sum(meter.time[k] for k in ("env.sim.behaviour", "env.sim.kinematics", "env.sim.other"))
    out["ms_sim_per_frame"] = 1000 * sim / (steps * _FRAMES[0])
    return out


def plain_env(meter: Meter, preset: str, steps: int, seed: int) -> dict[str, Any]:
    from drive_il.envs import make_env

    env = make_env(preset)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    meter.wrap(env, "step", "env.step.other")
    meter.wrap(env, "reset", "env.reset")
    meter.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(int(rng.integers(5)))
        if term or trunc:
            env.reset(seed=int(rng.integers(1 << 30)))
    wall = time.perf_counter() - t0
    out: dict[str, Any] = {
        "steps": steps,
        "steps_per_s": steps / wall,
        "ms_per_step": 1000 * wall / steps,
    }
    out |= per_step(meter, steps, wall)
    env.close()
    return out


def collection(
    meter: Meter, preset: str, episodes: int, seed: int, lookahead: str
) -> dict[str, Any]:
    from drive_il.data.rollout import run_episode
    from drive_il.envs import make_env
    from drive_il.experts import load_expert

    expert = load_expert("fast")
    if lookahead == "reference":
        import drive_il.planners.ttc_vi as ttc_vi

        expert.rollouts = ttc_vi.reference_rollouts  # type: ignore[attr-defined]
    env = make_env(preset)
    meter.wrap(env, "step", "env.step.other")
    meter.wrap(env, "reset", "env.reset")
    meter.reset()
    eps = []
    t0 = time.perf_counter()
    for i in range(episodes):
        eps.append(run_episode(expert, env, seed + i))
    wall = time.perf_counter() - t0
    steps = sum(len(e.trajectory) for e in eps)
    t = expert.timings
    out: dict[str, Any] = {
        "lookahead": lookahead,
        "episodes": episodes,
        "steps": steps,
        "steps_per_s": steps / wall,
        "ms_per_step": 1000 * wall / steps,
        "decision_ms": 1000 * (t.vi + t.lookahead) / t.decisions,
        "decision_ms_vi": 1000 * t.vi / t.decisions,
        "decision_ms_lookahead": 1000 * t.lookahead / t.decisions,
        "mean_return": float(np.mean([e.trajectory.ret for e in eps])),
        "digest": digest(eps),
    }
    out |= per_step(meter, steps, wall)
    env.close()
    return out


def bc_forward(reps: int = 300) -> dict[str, Any]:
    """ms per ``action_probs`` of an (untrained) BC MLP of the default architecture."""
    import torch

    torch.set_num_threads(1)
    from drive_il.features import OBS_DIM

    bc = _module("drive_il.algos.bc")  # BC's home at 367b62a; later versions split it
    cfg_mod = bc if hasattr(bc, "BCPolicy") else _module("drive_il.algos.cloning.bc")
    net_mod = bc if hasattr(bc, "BCPolicy") else _module("drive_il.algos.cloning.mlp")
    cfg = cfg_mod.BCConfig()
    policy = net_mod.BCPolicy(
        net_mod.MLP(OBS_DIM, cfg.hidden_sizes),
        obs_type="features",
        obs_shape=(OBS_DIM,),
        config=cfg,
    )
    obs = np.random.default_rng(0).uniform(-1, 1, (reps, OBS_DIM)).astype(np.float32)
    for o in obs[:20]:
        policy.action_probs(o)
    t0 = time.perf_counter()
    for o in obs:
        policy.action_probs(o)
    return {
        "hidden_sizes": list(cfg.hidden_sizes),
        "ms_action_probs": 1000 * (time.perf_counter() - t0) / reps,
    }


def measure(args: argparse.Namespace) -> dict[str, Any]:
    import drive_il.planners.ttc_vi as ttc_vi
    from drive_il.envs import get_preset, make_env

    probe = make_env(get_preset(args.preset)).unwrapped
    _FRAMES[0] = int(probe.config["simulation_frequency"] // probe.config["policy_frequency"])
    meter = Meter()
    instrument(meter)
    paths = ["fast", "reference"] if hasattr(ttc_vi, "reference_rollouts") else ["original"]
    res: dict[str, Any] = {"preset": args.preset, "lookaheads": paths}
    res["plain"] = plain_env(meter, args.preset, args.steps, args.seed)
    for path in paths:
        res[f"collect_{path}"] = collection(meter, args.preset, args.episodes, args.seed, path)
    for path in paths:
        c = res[f"collect_{path}"]
        env_ms = sum(v for k, v in c.items() if k.startswith(("ms_env.", "ms_features.")))
        c["env_ms_per_step"] = env_ms
        c["decision_in_env_steps_same_steps"] = c["decision_ms"] / env_ms
        c["decision_in_plain_env_steps"] = c["decision_ms"] / res["plain"]["ms_per_step"]
        c["collect_vs_plain"] = c["steps_per_s"] / res["plain"]["steps_per_s"]
    res["bc"] = bc_forward()
    meter.restore()
    if args.scaling:
        res["scaling"] = scaling(args.preset, args.episodes, args.seed + 1000)
    return res


def scaling(preset: str, episodes: int, seed: int) -> dict[str, float]:
    from drive_il.data.rollout import collect
    from drive_il.experts import load_expert

    expert = load_expert("fast")
    seeds = list(range(seed, seed + episodes))
    out = {}
    for w in (1, 2):
        t0 = time.perf_counter()
        eps = collect(expert, preset, seeds, workers=w)
        out[f"steps_per_s_{w}w"] = sum(len(e.trajectory) for e in eps) / (time.perf_counter() - t0)
    out["speedup_2w"] = out["steps_per_s_2w"] / out["steps_per_s_1w"]
    return out


# -- alternating runs and the report -------------------------------------------------------------
def child(checkout: Path, args: argparse.Namespace, out: Path) -> dict[str, Any]:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--json", str(out)]
    cmd += ["--preset", args.preset, "--episodes", str(args.episodes), "--steps", str(args.steps)]
    cmd += ["--seed", str(args.seed)]
    env = dict(os.environ, PYTHONPATH=str(checkout))
    subprocess.run(cmd, check=True, env=env)
    return json.loads(out.read_text())


def git_label(checkout: Path) -> str:
    """``<commit>`` of a checkout, ``+changes`` when its tracked files differ from it."""

    def git(*words: str) -> str:
        cmd = ["git", "-C", str(checkout), *words]
        return subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip()

    try:
        head = git("rev-parse", "--short", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + (" +changes" if dirty else "")


def flatten(res: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for k, v in res.items():
        if isinstance(v, dict):
            flat |= flatten(v, f"{prefix}{k}.")
        else:
            flat[f"{prefix}{k}"] = v
    return flat


def medians(runs: list[dict[str, Any]]) -> dict[str, Any]:
    flats = [flatten(r) for r in runs]
    out: dict[str, Any] = {}
    for k in flats[0]:
        vals = [f.get(k) for f in flats]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            out[k] = float(np.median(vals))
        else:
            out[k] = vals[0] if all(v == vals[0] for v in vals) else vals
    return out


PARTS = (
    (
        "env.sim.behaviour",
        "highway-env simulation: vehicle behaviour (Road.act: IDM, MOBIL, steering)",
    ),
    ("env.sim.kinematics", "highway-env simulation: kinematics and collisions (Road.step)"),
    ("env.sim.other", "highway-env simulation: the rest of _simulate"),
    ("env.native_obs", "highway-env native observation (TimeToCollision, under the wrapper)"),
    ("env.step.other", "highway-env reward, termination, info; gymnasium wrappers"),
    ("env.reset", "env resets"),
    ("features.ttc_grid", "our observation: TTC grid (compute_ttc_grid)"),
    ("features.leader_search", "our observation and features: leader/follower search per lane"),
    ("features.other", "our observation: the rest of observation_features"),
    ("planner.vi.grid_features", "planner: features on the TTC grid"),
    ("planner.vi.value_iteration", "planner: value iteration"),
    ("planner.vi.other", "planner: the rest of grid_values"),
    ("lookahead.copy", "lookahead: copying the nearby vehicles"),
    ("lookahead.simulate", "lookahead: simulating the candidates"),
    ("lookahead.score_states", "lookahead: features of the simulated states"),
    ("lookahead", "lookahead: candidates, scoring Q"),
    ("rollout.reward_features", "rollout: reward features after each step"),
    ("rest", "Python overhead (rollout loop, checks, trajectory assembly, timers)"),
)


def headline(run: dict[str, Any]) -> dict[str, float]:
    """The run's plain and collection steps/s and decision ms (each lookahead it ran)."""
    out = {"plain_steps_per_s": run["plain"]["steps_per_s"]}
    for k, v in run.items():
        if k.startswith("collect_"):
            out[f"{k}_steps_per_s"] = v["steps_per_s"]
            out[f"{k}_decision_ms"] = v["decision_ms"]
    return out


def pair_ratios(new_runs: list[dict[str, Any]], old_runs: list[dict[str, Any]]) -> dict[str, float]:
    """Medians over alternating (new, old) run pairs of new / old steps/s and old / new decision
    time: the machine's drift between pairs cancels."""
    pairs = list(zip(new_runs, old_runs))
    if not pairs:
        return {}
    out = {
        "plain_steps_per_s_new_over_old": [
            n["plain"]["steps_per_s"] / o["plain"]["steps_per_s"] for n, o in pairs
        ],
        "collect_steps_per_s_new_over_old": [
            n["collect_fast"]["steps_per_s"] / o["collect_original"]["steps_per_s"]
            for n, o in pairs
        ],
        "decision_ms_old_over_new": [
            o["collect_original"]["decision_ms"] / n["collect_fast"]["decision_ms"]
            for n, o in pairs
        ],
    }
    return {k: float(np.median(v)) for k, v in out.items()}


def report(
    new: dict[str, Any],
    old: dict[str, Any] | None,
    ratios: dict[str, float],
    args: argparse.Namespace,
) -> str:
    runs: list[tuple[str, dict[str, Any], str]] = []
    for p in ("fast", "reference"):
        if f"collect_{p}.steps_per_s" in new:
            runs.append((f"new, {p} lookahead", new, f"collect_{p}."))
    if old is not None:
        runs.append(("old", old, "collect_original."))
    head = " | ".join(r[0] for r in runs)
    lines = [
        "# Performance",
        "",
        f"`{args.command}`",
        "",
        f"Preset `{args.preset}`; {args.steps} plain steps (random actions) and {args.episodes} "
        f"episodes of the `fast` expert from seed {args.seed}; the median of {args.repeats} runs "
        "per version, the versions run alternately"
        + f"; new: `{args.new_label}`"
        + (f", old: `{args.baseline_label}`" if old is not None else "")
        + ". Each run is one process on one core. Times are exclusive milliseconds per env step.",
        "",
        "## Headline",
        "",
        "| figure | " + head + " |",
        "|---|" + "---|" * len(runs),
    ]
    rows = [
        ("plain env steps/s (the floor)", "plain.steps_per_s", False),
        ("plain env ms/step", "plain.ms_per_step", False),
        ("highway-env simulation ms/frame (plain env)", "plain.ms_sim_per_frame", False),
        ("expert collection steps/s", "steps_per_s", True),
        ("collection steps/s / plain env steps/s (same run)", "collect_vs_plain", True),
        ("decision ms (grid VI + lookahead)", "decision_ms", True),
        ("decision ms, grid VI", "decision_ms_vi", True),
        ("decision ms, lookahead", "decision_ms_lookahead", True),
        ("decision / plain env step (same run)", "decision_in_plain_env_steps", True),
        ("env work per collection step, ms (simulation, observations)", "env_ms_per_step", True),
        ("decision / env work of the same steps", "decision_in_env_steps_same_steps", True),
        ("mean return", "mean_return", True),
        ("trajectory digest", "digest", True),
        ("BC MLP action_probs ms (one observation)", "bc.ms_action_probs", False),
    ]
    for label, key, per_path in rows:
        vals = [m.get(c + key if per_path else key) for _, m, c in runs]
        lines.append(f"| {label} | " + " | ".join(_fmt(v) for v in vals) + " |")
    if ratios:
        lines += ["", "Paired (new run i against old run i, median over pairs):", ""]
        lines += [f"- {k}: {v:.3f}" for k, v in ratios.items()]
    for title, kind in (("Plain env", "plain."), ("Expert collection", None)):
        lines += ["", f"## {title}: ms per env step", "", "| part | " + head + " |"]
        lines.append("|---|" + "---|" * len(runs))
        for part, label in PARTS:
            vals = [m.get((kind or c) + "ms_" + part) for _, m, c in runs]
            if any(v for v in vals):
                lines.append(f"| {label} | " + " | ".join(_fmt(v) for v in vals) + " |")
        vals = [m.get((kind or c) + "ms_per_step") for _, m, c in runs]
        lines.append("| **total** | " + " | ".join(_fmt(v) for v in vals) + " |")
    return "\n".join(lines) + "\n"


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--steps", type=int, default=300, help="plain env steps to time")
    ap.add_argument("--seed", type=int, default=500_000)
    ap.add_argument("--out", type=Path, default=None, help="write perf.json and perf.md here")
    ap.add_argument("--json", type=Path, default=None, help="one in-process run, as JSON")
    ap.add_argument("--baseline", type=Path, default=None, help="checkout of the old version")
    ap.add_argument("--repeats", type=int, default=3, help="alternating runs per version")
    ap.add_argument("--scaling", action="store_true", help="also time 1 and 2 workers")
    args = ap.parse_args()
    args.command = "python scripts/bench_perf.py " + " ".join(sys.argv[1:])
    if args.json is not None:
        args.json.write_text(json.dumps(measure(args), indent=1))
        return
    tmp = Path(os.environ.get("TMPDIR", "/tmp")) / f"bench_perf_{os.getpid()}.json"
    new_runs, old_runs = [], []
    for _ in range(args.repeats):
        new_runs.append(child(ROOT, args, tmp))
        if args.baseline is not None:
            old_runs.append(child(args.baseline.resolve(), args, tmp))
    tmp.unlink(missing_ok=True)
    new = medians(new_runs)
    old = medians(old_runs) if old_runs else None
    args.new_label = git_label(ROOT)
    args.baseline_label = git_label(args.baseline) if args.baseline else ""
    ratios = pair_ratios(new_runs, old_runs)
    text = report(new, old, ratios, args)
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        payload = {
            "command": args.command,
            "new": new,
            "old": old,
            "paired_ratios": ratios,
            "per_run": {
                "new": [headline(r) for r in new_runs],
                "old": [headline(r) for r in old_runs],
            },
        }
        (args.out / "perf.json").write_text(json.dumps(payload, indent=1) + "\n")
        (args.out / "perf.md").write_text(text)


if __name__ == "__main__":
    main()
