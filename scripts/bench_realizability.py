"""Realizability check for BC and DAgger: how much of the planner's decision does the
observation carry?

    python scripts/bench_realizability.py --episodes 100 --folds 5 --workers 2 \\
        --out reports/realizability

The expert decides with a 3-step lookahead on a copy of the simulator (other vehicles' IDM and
MOBIL state included); BC and DAgger see only the observation. DAgger removes the train/test
distribution shift, not this gap, so this script measures it directly, on the expert's own
state distribution and independently of any rollout loop:

1. ``--episodes`` expert demonstrations on ``fast`` (seeds 0, 1, ...: the training range); each
   is re-simulated from its seed and actions (highway-env is deterministic given both; checked
   against the stored observations) and the planner's ``Q(s, .)`` is queried at every visited
   state, together with highway-env's Kinematics of the 8 nearest vehicles.
2. Episode-grouped K-fold cross-validation of observation -> action learners, scored on the
   held-out folds by accuracy and by the cost-sensitive loss of AggreVaTe (Ross & Bagnell 2014),

       regret(s) = max_a Q(s, a) - Q(s, pi(s)),

   the planner's own value lost by acting as the learner does. Equivalent actions (IDLE and
   FASTER at top speed) cost 0 though accuracy counts them as errors; ``costly`` is the share of
   states with regret > 1 (a fifth of the -5 collision weight, or a lost speed bin for ~5 s).
   Learners: the project's BC MLP with hard labels and with soft labels ``softmax(Q / T)``
   (distillation), and gradient-boosted trees (scikit-learn), a different model class.
   Observations: ``features`` (the 125-d policy input), ``+kinematics`` (the 8 nearest vehicles'
   presence, x, y, vx, vy relative to the ego vehicle), ``+delta`` (change since the previous
   step: accelerations and lateral drift that one frame does not show).
3. Learning curve: the BC MLP on ``features`` with 25 %, 50 % and 100 % of each fold's training
   episodes.

A regret that stays put as the data grows, for every model class and observation, is information
the observation lacks, not a training or DAgger problem.

Writes ``results.csv`` (one row per fold, learner, observation and data fraction),
``summary.csv``/``summary.md``, ``manifest.json`` and ``plots/learning_curve.png``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from drive_il.algos.cloning import bc
from drive_il.algos.cloning.arrays import softmax
from drive_il.bench.report import write_summary
from drive_il.cli import exit_code
from drive_il.data.rollout import collect, replay
from drive_il.envs import make_env
from drive_il.errors import DriveILError
from drive_il.experts import load_expert
from drive_il.types import Trajectory

PRESET = "fast"
KIN_VEHICLES = 8
COSTLY_REGRET = 1.0
SOFT_TEMPERATURE = 1.0

Predictor = Callable[[np.ndarray], np.ndarray]
"""Observations (N, D) -> actions (N,)."""

_WORKER: dict[str, Any] = {}


def log(msg: str) -> None:
    print(f"[bench_realizability] {msg}", file=sys.stderr, flush=True)


def _resimulate(job: tuple[str, Trajectory]) -> tuple[np.ndarray, np.ndarray]:
    """(Q (T, A), Kinematics (T, KIN_VEHICLES * 5)) along one demonstration, re-simulated."""
    expert_name, tr = job
    if "env" not in _WORKER:
        from highway_env.envs.common.observation import KinematicObservation

        env = make_env(PRESET)
        _WORKER["env"] = env
        _WORKER["kin"] = KinematicObservation(
            env.unwrapped,
            vehicles_count=KIN_VEHICLES,
            features=["presence", "x", "y", "vx", "vy"],
            absolute=False,
            normalize=True,
            see_behind=True,
            clip=True,
        )
        _WORKER["expert"] = load_expert(expert_name)
    env, kin, expert = _WORKER["env"], _WORKER["kin"], _WORKER["expert"]
    qs, ks = [], []
    for _ in replay(env, tr):
        qs.append(expert.q_values(env.unwrapped))
        ks.append(kin.observe().reshape(-1))
    return np.asarray(qs), np.asarray(ks, dtype=np.float32)


def state_table(expert: str, episodes: int, workers: int, progress: bool) -> dict[str, np.ndarray]:
    """Demonstrations and, per visited state: observations, actions, episode, Q, Kinematics."""
    demos = [
        e.trajectory
        for e in collect(
            load_expert(expert), PRESET, list(range(episodes)), workers=workers, progress=progress
        )
    ]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        sims = list(pool.map(_resimulate, [(expert, tr) for tr in demos]))
    feats = np.concatenate([tr.obs[:-1] for tr in demos]).astype(np.float32)
    group = np.concatenate([np.full(len(tr), i) for i, tr in enumerate(demos)])
    prev = np.concatenate([np.concatenate([tr.obs[:1], tr.obs[:-2]]) for tr in demos])
    return {
        "features": feats,
        "+kinematics": np.concatenate([feats, np.concatenate([k for _, k in sims])], axis=1),
        "+delta": np.concatenate([feats, feats - prev.astype(np.float32)], axis=1),
        "acts": np.concatenate([tr.acts for tr in demos]),
        "group": group,
        "q": np.concatenate([q for q, _ in sims]),
        "returns": np.array([tr.ret for tr in demos]),
        "crashed": np.array([tr.crashed for tr in demos]),
    }


def fit_bc(x: np.ndarray, acts: np.ndarray, q: np.ndarray, g: np.ndarray, seed: int) -> Predictor:
    pol = bc.train_on_arrays(bc.BCConfig(), x, acts, seed=seed, obs_type="table", groups=g).policy
    return lambda z: pol.batch_probs(z).argmax(axis=1)


def fit_bc_soft(
    x: np.ndarray, acts: np.ndarray, q: np.ndarray, g: np.ndarray, seed: int
) -> Predictor:
    labels = softmax(q / SOFT_TEMPERATURE).astype(np.float32)
    pol = bc.train_on_arrays(bc.BCConfig(), x, labels, seed=seed, obs_type="table", groups=g).policy
    return lambda z: pol.batch_probs(z).argmax(axis=1)


def fit_trees(
    x: np.ndarray, acts: np.ndarray, q: np.ndarray, g: np.ndarray, seed: int
) -> Predictor:
    from sklearn.ensemble import HistGradientBoostingClassifier

    clf = HistGradientBoostingClassifier(max_iter=300, learning_rate=0.05, random_state=seed)
    clf.fit(x, acts)
    return lambda z: clf.predict(z).astype(np.int64)


LEARNERS: dict[str, Callable[..., Predictor]] = {
    "bc-mlp": fit_bc,
    f"bc-mlp soft T={SOFT_TEMPERATURE:g}": fit_bc_soft,
    "boosted trees": fit_trees,
}


def scores(q: np.ndarray, expert_acts: np.ndarray, acts: np.ndarray) -> dict[str, float]:
    """Accuracy, mean regret and costly share of ``acts`` on states with planner values ``q``."""
    regret = q.max(axis=1) - q[np.arange(len(acts)), acts]
    return {
        "accuracy": float(np.mean(acts == expert_acts)),
        "regret": float(regret.mean()),
        "costly": float(np.mean(regret > COSTLY_REGRET)),
    }


def folds(n_episodes: int, k: int, seed: int) -> list[np.ndarray]:
    """Episode indices of each of ``k`` folds (a seeded permutation)."""
    return np.array_split(np.random.default_rng(seed).permutation(n_episodes), k)


def cross_validate(
    table: dict[str, np.ndarray], k: int, seed: int, fractions: tuple[float, ...]
) -> pd.DataFrame:
    g, acts, q = table["group"], table["acts"], table["q"]
    rows = []
    for i, held in enumerate(folds(int(g.max()) + 1, k, seed)):
        test = np.isin(g, held)
        train_eps = np.setdiff1d(np.unique(g), held)
        jobs = [(lr, ob, 1.0) for lr in LEARNERS for ob in ("features", "+kinematics", "+delta")]
        jobs += [("bc-mlp", "features", f) for f in fractions if f < 1.0]
        for learner, obs, frac in jobs:
            used = train_eps[: max(1, round(frac * len(train_eps)))]
            tr = np.isin(g, used)
            t0 = time.perf_counter()
            predict = LEARNERS[learner](table[obs][tr], acts[tr], q[tr], g[tr], seed + i)
            row = {
                "fold": i,
                "learner": learner,
                "observation": obs,
                "fraction": frac,
                "train_episodes": len(used),
                "train_states": int(tr.sum()),
                "test_states": int(test.sum()),
                "fit_s": time.perf_counter() - t0,
            }
            row.update(scores(q[test], acts[test], predict(table[obs][test])))
            rows.append(row)
        log(f"fold {i + 1}/{k} done")
    return pd.DataFrame(rows)


def summarize(results: pd.DataFrame) -> pd.DataFrame:
    keys = ["learner", "observation", "fraction"]
    agg = results.groupby(keys, sort=False).agg(
        train_episodes=("train_episodes", "mean"),
        accuracy=("accuracy", "mean"),
        regret=("regret", "mean"),
        regret_sd=("regret", "std"),
        costly=("costly", "mean"),
        costly_sd=("costly", "std"),
    )
    return agg.reset_index()


def expert_reference(table: dict[str, np.ndarray]) -> dict[str, float]:
    """How often the expert's best action is tied, and the regret of a constant IDLE policy."""
    q = table["q"]
    srt = np.sort(q, axis=1)
    idle = scores(q, table["acts"], np.ones(len(q), dtype=np.int64))
    return {
        "states": len(q),
        "tied_best_share": float(np.mean(srt[:, -1] - srt[:, -2] <= 1e-9)),
        "idle_regret": idle["regret"],
        "idle_costly": idle["costly"],
        "expert_return": float(table["returns"].mean()),
        "expert_crash_rate": float(table["crashed"].mean()),
    }


def plot(out: Path, summary: pd.DataFrame) -> None:
    from drive_il.bench.figures import pyplot, save_figure

    plt = pyplot()

    curve = summary[(summary.learner == "bc-mlp") & (summary.observation == "features")]
    curve = curve.sort_values("train_episodes")
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    for a, col, title in ((ax[0], "regret", "mean regret"), (ax[1], "costly", "costly share")):
        a.errorbar(curve.train_episodes, curve[col], yerr=curve[col + "_sd"], marker="o")
        a.set_xlabel("training episodes")
        a.set_title(f"BC MLP on features: {title}")
        a.set_ylim(bottom=0)
    (out / "plots").mkdir(parents=True, exist_ok=True)
    save_figure(fig, out / "plots" / "learning_curve.png", dpi=110)


def summary_text(command: str, summary: pd.DataFrame, ref: dict[str, float], k: int) -> str:
    lines = [
        "# Realizability of the planner expert from observations",
        "",
        f"Command: `{command}`",
        "",
        f"{ref['states']} states of the `fast` expert's demonstrations (return "
        f"{ref['expert_return']:.2f}, crash rate {ref['expert_crash_rate']:.3f}); {k}-fold "
        "cross-validation by episode. Regret = max_a Q(s, a) - Q(s, pi(s)) under the planner's "
        f"own Q; costly = share of held-out states with regret > {COSTLY_REGRET:g}. Mean over "
        "folds (sd).",
        "",
        f"Reference: the expert's best action is tied (equivalent actions) in "
        f"{ref['tied_best_share']:.1%} of states; always IDLE has regret "
        f"{ref['idle_regret']:.3f}, costly {ref['idle_costly']:.3f}.",
        "",
        "| learner | observation | train episodes | accuracy | regret | costly |",
        "|---|---|---|---|---|---|",
    ]
    for _, r in summary.iterrows():
        lines.append(
            f"| {r.learner} | {r.observation} | {r.train_episodes:.0f} | {r.accuracy:.3f} | "
            f"{r.regret:.3f} ({r.regret_sd:.3f}) | {r.costly:.3f} ({r.costly_sd:.3f}) |"
        )
    lines += ["", "![learning curve](plots/learning_curve.png)", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--episodes", type=int, default=100, help="expert demonstrations")
    ap.add_argument("--folds", type=int, default=5, help="cross-validation folds")
    ap.add_argument("--expert", default="fast")
    ap.add_argument("--seed", type=int, default=0, help="fold and training seed")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--out", default="reports/realizability")
    args = ap.parse_args(argv)
    if args.episodes < args.folds or args.folds < 2:
        raise DriveILError("need --folds >= 2 and at least as many --episodes as folds")

    import torch

    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    table = state_table(args.expert, args.episodes, args.workers, not args.quiet)
    t_data = time.perf_counter() - t0
    log(f"{len(table['acts'])} states with planner Q-values ({t_data:.0f} s)")
    results = cross_validate(table, args.folds, args.seed, (0.25, 0.5, 1.0))
    summary = summarize(results)
    ref = expert_reference(table)
    results.to_csv(out / "results.csv", index=False)
    summary.to_csv(out / "summary.csv", index=False)
    plot(out, summary)
    command = " ".join(["python", "scripts/bench_realizability.py", *(argv or sys.argv[1:])])
    manifest = {
        "command": command,
        "expert": args.expert,
        "demo_seeds": [0, args.episodes - 1],
        "reference": ref,
        "wall_times_s": {"data": t_data, "total": time.perf_counter() - t0},
    }
    text = summary_text(command, summary, ref, args.folds)
    write_summary(out, text, manifest)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(exit_code(main, "bench_realizability"))
