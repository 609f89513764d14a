"""Why the model-based OPE estimate misses the crashing candidates: two models beside the
nearest-neighbour one, on the same independent logs.

    python scripts/ope_model_probe.py --pool DIR [--pool DIR ...] --truth CSV \\
        --candidate POLICY ... [--rollout POLICY ...] --out DIR [--logs 5] [--log-episodes 200]

For each log (the k-th disjoint block of ``--log-episodes`` episodes of the pools, as
``bench_ope_loggers.py`` draws its independent logs) and each ``--candidate`` (a logger or a
recorded policy of the pool, its truth in ``--truth``):

* ``knn``: :func:`drive_il.ope.model_based.knn_model_value`, the report's model.
* ``knn+hazard``: the same with a learned termination model, h(s, a) = P(the step ends in a
  crash | observation, action), a gradient-boosted classifier fitted on the log; its
  discrimination and calibration are measured on the next log (independent episodes).
* ``mlp`` (``--rollout`` policies only, which decide from the observation alone): a parametric
  model of the log, an MLP predicting the next standardized observation (plus a residual drawn
  from its training errors), the classifier's crash probability and a gradient-boosted
  regression of the reward, rolled out from the log's first observations under the policy.

Writes ``probe.csv``, ``hazard.csv`` and ``summary.md`` under ``--out``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from drive_il.bench.report import write_summary
from drive_il.cli import exit_code
from drive_il.errors import DriveILError
from drive_il.ope.loggers import LoggerLog, load_logger_log, target_dists_on_log
from drive_il.ope.model_based import knn_model_value
from drive_il.spaces import N_ACTIONS

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_ope_loggers import concat, log_indices, md  # noqa: E402


@dataclass(frozen=True)
class Steps:
    """A log's steps, flattened: standardized observation (by ``mean`` and ``sd``), action,
    reward, crash flag, logger, first step of an episode."""

    mean: np.ndarray
    sd: np.ndarray
    z: np.ndarray
    z_next: np.ndarray
    acts: np.ndarray
    rews: np.ndarray
    crash: np.ndarray
    logger: np.ndarray
    first: np.ndarray


def steps(log: LoggerLog, mean: np.ndarray | None = None, sd: np.ndarray | None = None) -> Steps:
    trs = log.trajectories
    x = np.concatenate([tr.obs[:-1] for tr in trs]).astype(np.float64)
    x1 = np.concatenate([tr.obs[1:] for tr in trs]).astype(np.float64)
    mean = x.mean(axis=0) if mean is None else mean
    sd = x.std(axis=0) + 1e-6 if sd is None else sd
    ends = [np.arange(len(tr.acts)) == len(tr.acts) - 1 for tr in trs]
    return Steps(
        mean=mean,
        sd=sd,
        z=(x - mean) / sd,
        z_next=(x1 - mean) / sd,
        acts=np.concatenate([tr.acts for tr in trs]).astype(np.int64),
        rews=np.concatenate([tr.rews for tr in trs]).astype(np.float64),
        crash=np.concatenate([e & bool(tr.terminated) for e, tr in zip(ends, trs)]),
        logger=np.concatenate([np.full(len(tr.acts), g) for tr, g in zip(trs, log.logger)]),
        first=np.concatenate([np.arange(len(tr.acts)) == 0 for tr in trs]),
    )


def with_action(z: np.ndarray, acts: np.ndarray) -> np.ndarray:
    return np.column_stack([z, np.eye(N_ACTIONS)[acts]])


def all_actions(model: Any, z: np.ndarray) -> np.ndarray:
    """(n, N_ACTIONS): the classifier's crash probability for every action at every state."""
    cols = [model.predict_proba(with_action(z, np.full(len(z), a)))[:, 1] for a in range(N_ACTIONS)]
    return np.column_stack(cols)


def fit_hazard(s: Steps, seed: int) -> Any:
    from sklearn.ensemble import HistGradientBoostingClassifier

    clf = HistGradientBoostingClassifier(max_iter=300, learning_rate=0.05, random_state=seed)
    return clf.fit(with_action(s.z, s.acts), s.crash)


def fit_reward(s: Steps, seed: int) -> Any:
    from sklearn.ensemble import HistGradientBoostingRegressor

    reg = HistGradientBoostingRegressor(max_iter=300, learning_rate=0.05, random_state=seed)
    return reg.fit(with_action(s.z, s.acts)[~s.crash], s.rews[~s.crash])


def fit_dynamics(s: Steps, seed: int, epochs: int) -> tuple[Any, np.ndarray]:
    """An MLP for the change of the standardized observation on the steps that did not end the
    episode in a crash; returns it and its training residuals."""
    import torch

    torch.manual_seed(seed)
    keep = ~s.crash
    xin = torch.tensor(with_action(s.z, s.acts)[keep], dtype=torch.float32)
    delta = torch.tensor((s.z_next - s.z)[keep], dtype=torch.float32)
    net = torch.nn.Sequential(
        torch.nn.Linear(xin.shape[1], 256), torch.nn.ReLU(),
        torch.nn.Linear(256, 256), torch.nn.ReLU(),
        torch.nn.Linear(256, delta.shape[1]),
    )  # fmt: skip
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    rng = np.random.default_rng(seed)
    for _ in range(epochs):
        for batch in np.array_split(rng.permutation(len(xin)), max(1, len(xin) // 256)):
            loss = ((net(xin[batch]) - delta[batch]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        resid = (delta - net(xin)).numpy()
    return net, resid


def mlp_value(
    policy: Any, s: Steps, models: tuple[Any, Any, Any, np.ndarray], horizon: int,
    r_crash: float, repeats: int, seed: int,
) -> tuple[float, float]:  # fmt: skip
    """The parametric model's value of an observation-only policy (mean return of ``repeats``
    rollouts from each of the log's first observations) and its mean crash probability per step
    along the rollouts (while alive)."""
    import torch

    hazard, reward, net, resid = models
    rng = np.random.default_rng(seed)
    values, hazards, alive_steps = [], 0.0, 0
    for _ in range(repeats):
        z = s.z[s.first].copy()
        alive = np.ones(len(z), dtype=bool)
        ret = np.zeros(len(z))
        for _t in range(horizon):
            probs = np.array([policy.action_probs((zi * s.sd + s.mean).astype(np.float32), None)
                              for zi in z])  # fmt: skip
            a = (probs.cumsum(axis=1) > rng.random((len(z), 1))).argmax(axis=1)
            x = with_action(z, a)
            h = hazard.predict_proba(x)[:, 1]
            hazards += float(h[alive].sum())
            alive_steps += int(alive.sum())
            crash = rng.random(len(z)) < h
            ret += alive * np.where(crash, r_crash, reward.predict(x))
            alive &= ~crash
            with torch.no_grad():
                d = net(torch.tensor(x, dtype=torch.float32)).numpy()
            z = z + d + resid[rng.integers(0, len(resid), len(z))]
        values.append(float(ret.mean()))
    return float(np.mean(values)), hazards / max(alive_steps, 1)


def hazard_table(clf: Any, held: Steps, specs: tuple[str, ...]) -> list[dict[str, Any]]:
    """Per logger on held-out episodes: predicted and actual crash rate per step, and AUC."""
    from sklearn.metrics import roc_auc_score

    p = clf.predict_proba(with_action(held.z, held.acts))[:, 1]
    rows = [{"logger": "all", "steps": len(p), "predicted": p.mean(), "actual": held.crash.mean(),
             "auc": roc_auc_score(held.crash, p) if held.crash.any() else np.nan}]  # fmt: skip
    for g, spec in enumerate(specs):
        m = held.logger == g
        if m.any():
            rows.append({"logger": spec, "steps": int(m.sum()), "predicted": p[m].mean(),
                         "actual": held.crash[m].mean(), "auc": np.nan})  # fmt: skip
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--pool", type=Path, action="append", required=True, help="repeatable")
    p.add_argument("--truth", type=Path, required=True, help="CSV: policy, truth")
    p.add_argument("--candidate", action="append", required=True, metavar="POLICY")
    p.add_argument("--rollout", action="append", default=[], metavar="POLICY")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--logs", type=int, default=5)
    p.add_argument("--log-episodes", type=int, default=200)
    p.add_argument("--model-k", type=int, default=5)
    p.add_argument("--repeats", type=int, default=3, help="rollouts per first observation")
    p.add_argument("--epochs", type=int, default=60, help="of the MLP dynamics model")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--hazard-only", action="store_true",
        help="fit and score the termination model only (no value estimates)",
    )  # fmt: skip
    args = p.parse_args(argv)
    return exit_code(lambda: run(args))


def run(args: argparse.Namespace) -> int:
    if min(args.logs, args.log_episodes, args.model_k, args.repeats, args.epochs) < 1:
        raise DriveILError("--logs, --log-episodes, --model-k, --repeats, --epochs must be >= 1")
    if not args.truth.is_file():
        raise DriveILError(f"no truth CSV at {args.truth}")
    truth = pd.read_csv(args.truth)
    if not {"policy", "truth"} <= set(truth.columns):
        raise DriveILError(f"{args.truth} needs the columns policy and truth")
    truth = truth.set_index("policy")["truth"]
    pool = concat([load_logger_log(path)[0] for path in args.pool])
    known = {*pool.specs, *pool.recorded}
    for spec in [*args.candidate, *args.rollout]:
        if spec not in known:
            raise DriveILError(f"{spec!r} is neither a logger nor a recorded policy of the pool")
        if spec not in truth.index:
            raise DriveILError(f"no truth for {spec!r} in {args.truth}")
    for spec in args.rollout:
        if spec not in args.candidate:
            raise DriveILError(f"--rollout {spec!r} must be a --candidate too")
    n = len(pool.trajectories)
    if (args.logs + 1) * args.log_episodes > n:
        raise DriveILError(
            f"{args.logs} logs and a held-out one of {args.log_episodes} episodes need "
            f"{(args.logs + 1) * args.log_episodes}; the pools hold {n}"
        )
    from drive_il.policies import load_policy

    rollers = {spec: load_policy(spec) for spec in args.rollout}
    for spec, pol in rollers.items():
        try:
            pol.action_probs(pool.trajectories[0].obs[0], None)
        except Exception:
            raise DriveILError(
                f"--rollout {spec!r} needs the simulator; the parametric model rolls out "
                "policies that decide from the observation alone"
            ) from None
    specs = [] if args.hazard_only else list(args.candidate)
    dists = dict(zip(specs, target_dists_on_log(pool, specs, [None] * len(specs), preset="fast")))
    horizon = max(len(tr.acts) for tr in pool.trajectories)
    rows: list[dict[str, Any]] = []
    hazard_rows: list[dict[str, Any]] = []
    for k in range(args.logs):
        idx = log_indices(n, args.log_episodes, k)
        log = pool.subset(idx)
        s = steps(log)
        held = steps(pool.subset(log_indices(n, args.log_episodes, k + 1)), s.mean, s.sd)
        seed = args.seed + k
        clf = fit_hazard(s, seed)
        hazard_rows += [{"log": k, **r} for r in hazard_table(clf, held, pool.specs)]
        if args.hazard_only:
            continue
        h = all_actions(clf, s.z)
        lengths = np.cumsum([len(tr.acts) for tr in log.trajectories])[:-1]
        hazard = np.split(h, lengths)
        crashed = [bool(tr.terminated) for tr in log.trajectories]
        r_crash = float(s.rews[s.crash].mean())
        obs = [tr.obs[:-1] for tr in log.trajectories]
        acts = [tr.acts for tr in log.trajectories]
        rews = [tr.rews for tr in log.trajectories]
        models = None
        if rollers:
            models = (clf, fit_reward(s, seed), *fit_dynamics(s, seed, args.epochs))
        for spec in specs:
            sub = [dists[spec][i] for i in idx]
            common = dict(classes=log.action_classes, k=args.model_k)
            # (value, crash probability per step along the model's rollouts, if it rolls out)
            values = {
                "knn": (knn_model_value(obs, acts, rews, sub, **common), np.nan),
                "knn+hazard": (
                    knn_model_value(obs, acts, rews, sub, **common, hazard=hazard, crashed=crashed),
                    np.nan,
                ),
            }
            if spec in rollers and models is not None:
                values["mlp"] = mlp_value(
                    rollers[spec], s, models, horizon, r_crash, args.repeats, seed
                )
            t = float(truth[spec])
            for model, (v, step_hazard) in values.items():
                rows.append({"log": k, "policy": spec, "model": model, "value": v, "truth": t,
                             "rel_error": abs(v - t) / abs(t),
                             "step_hazard": step_hazard})  # fmt: skip
        print(f"log {k} done", file=sys.stderr, flush=True)
    haz = pd.DataFrame(hazard_rows)
    cal = haz.groupby("logger", sort=False)[["steps", "predicted", "actual", "auc"]].mean()
    calibration = [
        "## The termination model on the next log (held out): crash rate per step", "",
        "Per logger: the classifier's mean crash probability at the logger's own steps of the "
        "next log, and the crash rate there; AUC over all its steps.", "",
        md(cal.reset_index()), "",
    ]  # fmt: skip
    args.out.mkdir(parents=True, exist_ok=True)
    haz.to_csv(args.out / "hazard.csv", index=False)
    if args.hazard_only:
        summary = "\n".join([
            "# The termination model alone", "",
            f"{args.logs} independent logs of {args.log_episodes} episodes.", "", *calibration,
        ])  # fmt: skip
        write_summary(args.out, summary, {"argv": sys.argv[1:], "logs": args.logs})
        print(summary)
        return 0
    probe = pd.DataFrame(rows)
    probe.to_csv(args.out / "probe.csv", index=False)
    table = probe.pivot_table(index="policy", columns="model", values="value", aggfunc="mean")
    table.insert(0, "truth", probe.groupby("policy")["truth"].first())
    for model in [c for c in ("knn", "knn+hazard", "mlp") if c in table]:
        table[f"{model} rel. error"] = (table[model] - table["truth"]).abs() / table["truth"]
    mlp = probe[probe["model"] == "mlp"]
    table["mlp crash prob. per step"] = mlp.groupby("policy")["step_hazard"].mean()
    summary = "\n".join([
        "# Model-based OPE: the nearest-neighbour model, with a termination model, and a "
        "parametric model", "",
        f"{args.logs} independent logs of {args.log_episodes} episodes; means over the logs. "
        "The last column: the termination model's crash probability along the parametric "
        "model's rollouts.", "",
        md(table.reset_index()), "", *calibration,
    ])  # fmt: skip
    write_summary(args.out, summary, {"argv": sys.argv[1:], "logs": args.logs})
    print(summary)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
