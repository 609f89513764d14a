"""Do the posterior's 95 % lower bounds hold? Every policy is rolled out once on evaluation
seeds; under every model's reward posterior (Bayesian IRL or REX, one per training seed) its
high-confidence normalized lower bound ``1 - VaR_0.95(nEVD)`` (``drive-il posterior``) is
compared with its true normalized value ``(R_pi - R_random) / (R_expert - R_random)`` on the same
seeds (environment return; also under the demonstrator's own reward from experts/NAME.toml).

    nice python scripts/bayes_coverage.py --model birl-s0=/tmp/m/birl-s0.pt ... \\
        --policy expert:fast --policy expert:fast+eps=0.25 ... --expert fast \\
        --episodes 20 --seed 3300000 --out reports/bayes/coverage

``--policies CSV`` reads the policies' returns and feature expectations from an earlier run's
``policies.csv`` instead of rolling them out again (the posteriors are evaluated anew).
``--reference rollouts`` measures the EVD against the expert's and the random policy's rollouts
on the same evaluation seeds instead of the posterior's own demonstrations and random
reference, so that the bound and the true normalized value share their reference.

A Bayesian REX posterior over a T-REX embedding (``brex --feature-source trex``) values each
policy by its rollouts' mean embedding counts, computed from the rollouts' per-step features:
it needs the rollouts, so ``--policies`` (which holds hand-crafted feature expectations only) is
refused for such a model.

Writes ``pairs.csv`` (one row per model x policy), ``policies.csv`` (per policy: true return,
crash rate, feature expectations) and ``coverage.md`` under ``--out``; prints the summary.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from drive_il.algos.reward.planner_policy import feature_expectations
from drive_il.algos.reward.posterior import RewardPosterior, posterior_of_model
from drive_il.cli.common import exit_code
from drive_il.data.rollout import collect
from drive_il.errors import DriveILError
from drive_il.experts import load_spec
from drive_il.policies import check_policy_spec, load_policy
from drive_il.seeds import eval_seeds
from drive_il.spaces import REWARD_FEATURES

MU_COLUMNS = [f"mu_{n}" for n in REWARD_FEATURES]
"""policies.csv's feature-expectation columns, in REWARD_FEATURES order."""


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    rx, ry = pd.Series(x).rank().to_numpy(), pd.Series(y).rank().to_numpy()
    return float(np.corrcoef(rx, ry)[0, 1])


def rollout_policies(
    specs: list[str], args: argparse.Namespace
) -> tuple[pd.DataFrame, dict[str, list[np.ndarray]]]:
    """Each policy's rollouts on the evaluation seeds: return, crash rate, the expert's own
    reward and the undiscounted feature expectations; and its rollouts' per-step features."""
    seeds = eval_seeds(args.episodes, args.seed)
    w_expert = np.asarray(load_spec(args.expert).reward.weights, dtype=float)
    prow, steps = [], {}
    for s in specs:
        eps = collect(load_policy(s), args.preset, seeds, progress=True, desc=s)
        steps[s] = [e.trajectory.features for e in eps]
        mu = feature_expectations(steps[s], 1.0)
        prow.append(
            {
                "policy": s,
                "return": float(np.mean([e.stats["return"] for e in eps])),
                "crash_rate": float(np.mean([e.stats["crashed"] for e in eps])),
                "expert_reward": float(w_expert @ mu),
                **{c: float(v) for c, v in zip(MU_COLUMNS, mu, strict=True)},
            }
        )
    return pd.DataFrame(prow).set_index("policy"), steps


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", action="append", required=True, metavar="NAME=PATH")
    ap.add_argument(
        "--policy",
        action="append",
        default=[],
        metavar="POLICY",
        help="a policy to roll out (repeat); with --policies, a row of that file (default: all)",
    )
    ap.add_argument("--expert", default="fast", help="the demonstrator (normalization, reward)")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=3_300_000)
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--alpha", type=float, default=0.05)
    ap.add_argument("--delta", type=float, default=0.05)
    ap.add_argument(
        "--reference",
        choices=("demos", "rollouts"),
        default="demos",
        help="EVD against the posterior's demonstrations, or the expert's evaluation rollouts",
    )
    ap.add_argument("--policies", type=Path, help="an earlier run's policies.csv (no rollouts)")
    ap.add_argument("--out", type=Path, required=True)
    run(ap.parse_args(argv))


def run(args: argparse.Namespace) -> None:
    bad = [m for m in args.model if "=" not in m]
    if bad:
        raise DriveILError(f"--model {bad[0]!r}: expected NAME=PATH")
    models = dict(m.split("=", 1) for m in args.model)
    ref = [f"expert:{args.expert}", "random"]
    if args.policies:
        known = pd.read_csv(args.policies)["policy"].tolist()
        missing = [p for p in [*ref, *args.policy] if p not in known]
        if missing:
            raise DriveILError(f"{args.policies} has no row for {missing}")
        chosen = args.policy or known
    elif not args.policy:
        raise DriveILError("give --policy (repeat) or --policies CSV")
    else:
        chosen = args.policy
        for s in [*ref, *chosen]:
            check_policy_spec(s)
    specs = ref + [p for p in chosen if p not in ref]
    posts = {name: posterior_of_model(path) for name, path in models.items()}
    if any(p.value_gamma != 1.0 for p, _ in posts.values()):
        raise DriveILError("the bounds here need value_gamma = 1 posteriors")
    embedded = [name for name, (p, _) in posts.items() if p.embedding is not None]
    if embedded and args.policies:
        raise DriveILError(
            f"{embedded[0]} is a posterior over a T-REX embedding: it needs the "
            "policies' rollouts, not --policies (hand-crafted feature expectations only)"
        )
    steps: dict[str, list[np.ndarray]] = {}
    if args.policies:
        pol = pd.read_csv(args.policies).set_index("policy").loc[specs]
    else:
        pol, steps = rollout_policies(specs, args)

    def mu_under(post: RewardPosterior, s: str) -> np.ndarray:
        """Policy ``s``'s feature expectations on ``post``'s features."""
        if post.embedding is None:
            return post.subset_mu(pol.loc[s, MU_COLUMNS].to_numpy(float))
        return post.policy_mu(steps[s])

    for col in ("return", "expert_reward"):
        lo, hi = pol.loc["random", col], pol.loc[ref[0], col]
        pol[f"true_{col}"] = (pol[col] - lo) / (hi - lo)
    if args.reference == "rollouts":
        posts = {
            name: (
                dataclasses.replace(
                    post, mu_demo=mu_under(post, ref[0]), mu_random=mu_under(post, "random")
                ),
                kind,
            )
            for name, (post, kind) in posts.items()
        }
    skip = {"random", ref[0]} if args.reference == "rollouts" else {"random"}
    rows = []
    for name, (post, kind) in posts.items():
        for s in specs:
            if s in skip:
                continue  # a reference: normalized to 0 (or 1) by definition
            r = post.evaluate(mu_under(post, s), args.alpha, args.delta)
            r["normalized_lower"] = 1.0 - r["nevd_var"]
            rows.append(
                {
                    "model": name,
                    "kind": kind,
                    "policy": s,
                    "bound": r["normalized_lower"],
                    "nevd_var": r["nevd_var"],
                    "value_mean": r["value_mean"],
                    "value_lower": r["value_lower"],
                    "true_return": pol.loc[s, "true_return"],
                    "true_expert_reward": pol.loc[s, "true_expert_reward"],
                    "hacking_flag": r["hacking_flag"],
                }
            )
    pairs = pd.DataFrame(rows)
    pairs["holds"] = pairs["bound"] <= pairs["true_return"]
    pairs["holds_expert_reward"] = pairs["bound"] <= pairs["true_expert_reward"]
    args.out.mkdir(parents=True, exist_ok=True)
    pairs.to_csv(args.out / "pairs.csv", index=False)
    pol.to_csv(args.out / "policies.csv")
    rho = {
        m: spearman(g["bound"].to_numpy(), g["true_return"].to_numpy())
        for m, g in pairs.groupby("model")
    }
    lines = [
        f"{len(pairs)} (policy, model) pairs, {pairs['policy'].nunique()} policies, "
        f"{len(models)} posteriors; {args.episodes} episodes per policy from seed {args.seed}; "
        f"EVD reference: {args.reference}.",
        "",
        f"- bound <= true normalized return: {pairs['holds'].mean():.1%} "
        f"({int(pairs['holds'].sum())}/{len(pairs)})",
        f"- bound <= true normalized value under the {args.expert} reward: "
        f"{pairs['holds_expert_reward'].mean():.1%}",
        "- Spearman(bound, true return) per posterior: "
        + ", ".join(f"{m} {v:.3f}" for m, v in rho.items())
        + f" (mean {np.mean(list(rho.values())):.3f})",
        "",
        "| policy | true return | crash | true normalized | "
        + " | ".join(f"bound {m}" for m in models)
        + " |",
        "|---" * (4 + len(models)) + "|",
    ]
    for s in specs:
        if s in skip:
            continue
        b = pairs[pairs["policy"] == s].set_index("model")["bound"]
        lines.append(
            f"| {s} | {pol.loc[s, 'return']:.2f} | {pol.loc[s, 'crash_rate']:.0%} | "
            f"{pol.loc[s, 'true_return']:.3f} | " + " | ".join(f"{b[m]:.3f}" for m in models) + " |"
        )
    text = "\n".join(lines) + "\n"
    (args.out / "coverage.md").write_text(text)
    print(text)


if __name__ == "__main__":
    sys.exit(exit_code(main, "bayes_coverage"))
