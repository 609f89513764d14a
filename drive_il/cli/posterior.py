"""``drive-il posterior MODEL --policy POLICY ...``: policies valued under a saved reward
posterior (``birl``, ``birl-active``, ``birl-sufficient`` or ``brex``): each policy is rolled
out once on evaluation seeds, its feature expectations give its value under every posterior
sample (see :mod:`drive_il.algos.reward.posterior`): the posterior mean, the high-confidence
lower bound on the ``alpha``-quantile, the EVD to the demonstrations with its ``1 - alpha``
VaR, and a reward-hacking flag; the policies are ranked by the lower bound.

A ``brex`` posterior over a T-REX embedding (``--feature-source trex``) values a policy by its
rollouts' mean embedding counts."""

from __future__ import annotations

import argparse
from typing import Any

from drive_il.cli import common


def add_parser(sub: Any) -> None:
    from drive_il.seeds import EVAL_SEED_BASE

    p = sub.add_parser(
        "posterior",
        help="value policies under a saved reward posterior (birl, birl-active, birl-sufficient, "
        "brex)",
        description=__doc__.split("\n\n")[0].replace("``", "") if __doc__ else None,
    )
    p.add_argument(
        "model",
        metavar="MODEL",
        help="a model saved by drive-il train birl | birl-active | birl-sufficient | brex",
    )
    p.add_argument(
        "--policy",
        action="append",
        required=True,
        metavar="POLICY",
        help=common.POLICY_HELP + " (repeat for several)",
    )
    common.add_preset_option(p)
    p.add_argument("--episodes", type=common.positive_int, default=20, help="rollouts per policy")
    p.add_argument(
        "--seed", type=common.integer, default=EVAL_SEED_BASE, help="first seed; episode i: seed+i"
    )
    p.add_argument(
        "--alpha", type=common.finite_float, default=0.05, help="quantile of the bounds, in (0, 1)"
    )
    p.add_argument(
        "--delta",
        type=common.finite_float,
        default=0.05,
        help="confidence of the bound on the quantile, in (0, 1) (0.5: the plain quantile)",
    )
    p.add_argument("--workers", type=common.workers, default=1, help="worker processes")
    common.add_output_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> dict[str, Any]:
    from drive_il.errors import DriveILError
    from drive_il.policies import check_policy_spec
    from drive_il.seeds import eval_seeds

    for name, x in (("--alpha", args.alpha), ("--delta", args.delta)):
        if not 0.0 < x < 1.0:
            raise DriveILError(f"{name} must lie in (0, 1), got {x}")
    for spec in args.policy:
        check_policy_spec(spec)
    seeds = eval_seeds(args.episodes, args.seed)

    from drive_il.algos.reward.posterior import policy_under_posterior, posterior_of_model
    from drive_il.data.rollout import collect
    from drive_il.policies import load_policy

    post, kind = posterior_of_model(args.model)
    rows = []
    for spec in args.policy:
        policy = load_policy(spec)
        eps = collect(policy, args.preset, seeds, workers=args.workers, progress=not args.quiet)
        rows.append({"policy": spec, **policy_under_posterior(post, eps, args.alpha, args.delta)})
    rows.sort(key=lambda r: -r.get("normalized_lower", r["value_lower"]))
    for r in rows:
        common.announce(
            args,
            f"{r['policy']}: value mean {r['value_mean']:.3f}, {args.alpha:g}-quantile lower "
            f"bound {r['value_lower']:.3f}; EVD mean {r['evd_mean']:.3f}, "
            f"{1 - args.alpha:g}-VaR {r['evd_var']:.3f}"
            + (f", normalized {r['nevd_var']:.3f}" if "nevd_var" in r else "")
            + (" [possible reward hacking]" if r["hacking_flag"] else "")
            + f"; true return {r['return']:.2f}, crash {r['crash_rate']:.0%}",
        )
    return {
        "model": args.model,
        "kind": kind,
        "samples": len(post.samples),
        "alpha": args.alpha,
        "delta": args.delta,
        "episodes": args.episodes,
        "first_seed": args.seed,
        "policies": rows,
    }
