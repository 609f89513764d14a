"""Re-evaluate a bench_apprenticeship report's per-step mixtures on other evaluation seeds.

Rebuilds each style's per-step mixture policy (every variant in the report) from its
``iterations.csv`` and ``manifest.json`` -- the w_i mapped to planner weights with the run's own
feature scales and weight bound, and the lambda_i -- and rolls it out, with the style's expert, on
``--episodes`` evaluation seeds from ``--first-seed``. It first checks the rebuild against the
report: the first style's first variant, on the report's own held-out seeds, must reproduce the
report's mean speed and crash rate. Writes one CSV row per (style, policy) with the bench's
metrics (lane TV, relative speed, crash ratio against the expert on the same seeds).

    R=reports/apprenticeship-fast-collision26-12
    python scripts/confirm_apprenticeship.py $R --first-seed 1000030 --episodes 60 \
        --out $R/fresh60.csv
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_apprenticeship as bench  # noqa: E402

from drive_il.algos.base import config_from_dict  # noqa: E402
from drive_il.algos.reward.apprenticeship import ApprenticeshipConfig  # noqa: E402
from drive_il.algos.reward.model import feature_columns, full_weights  # noqa: E402
from drive_il.algos.reward.planner_policy import PlannerMixture  # noqa: E402
from drive_il.cli import exit_code  # noqa: E402
from drive_il.data.rollout import collect  # noqa: E402
from drive_il.errors import DriveILError  # noqa: E402
from drive_il.experts import load_expert  # noqa: E402
from drive_il.seeds import EVAL_SEED_BASE  # noqa: E402


def run_config(
    manifest: dict[str, Any], style: str, variant: str
) -> tuple[ApprenticeshipConfig, str]:
    """The configuration the report's ``style``/``variant`` run trained with, and its preset."""
    key = f"{style}/{variant}"
    if key not in manifest.get("configs", {}):
        raise DriveILError(f"the report has no run {key}")
    fields = dict(manifest["configs"][key])
    preset = str(fields.pop("preset"))
    return config_from_dict(ApprenticeshipConfig, fields), preset


def mixture(
    manifest: dict[str, Any], iterations: pd.DataFrame, style: str, variant: str
) -> tuple[ApprenticeshipConfig, str, PlannerMixture]:
    """The run's config, preset and per-step mixture policy of ``style``/``variant``."""
    cfg, preset = run_config(manifest, style, variant)
    rows = iterations[(iterations["style"] == style) & (iterations["variant"] == variant)]
    rows = rows.sort_values("iteration")
    cols, scales = feature_columns(cfg.features), cfg.scales()
    w = np.array(
        [
            full_weights(
                r[[f"w_{f}" for f in cfg.features]].to_numpy(float), cols, scales, cfg.weight_bound
            )  # fmt: skip
            for _, r in rows.iterrows()
        ]
    )
    name = f"app-{style}/{variant}"
    return cfg, preset, PlannerMixture(w, rows["lambda"].to_numpy(float), cfg.planner, name=name)


def figures(ev: dict[str, Any]) -> dict[str, Any]:
    """The CSV columns of a ``bench.behaviour`` result (all but the mu vector)."""
    return {k: v for k, v in ev.items() if k != "mu"}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("report", help="a bench_apprenticeship output directory")
    ap.add_argument("--first-seed", type=int, required=True, help="first evaluation seed")
    ap.add_argument("--episodes", type=int, default=60)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", required=True, help="CSV to write")
    args = ap.parse_args(argv)
    rep = Path(args.report)
    try:
        manifest = json.loads((rep / "manifest.json").read_text())
        iterations = pd.read_csv(rep / "iterations.csv")
        results = pd.read_csv(rep / "results.csv", keep_default_na=False, na_values=[""])
    except (OSError, ValueError) as e:
        raise DriveILError(f"{rep} is not a readable bench_apprenticeship report: {e}") from None
    if args.first_seed < EVAL_SEED_BASE or args.episodes < 1:
        raise DriveILError(f"--first-seed must be >= {EVAL_SEED_BASE} and --episodes >= 1")
    styles = list(dict.fromkeys(iterations["style"]))
    variants = list(dict.fromkeys(iterations["variant"]))
    n_run = int(results.loc[results["policy"] == "expert", "episodes"].iloc[0])  # its seeds
    run_seeds = list(range(EVAL_SEED_BASE, EVAL_SEED_BASE + n_run))
    cfg, preset, pol = mixture(manifest, iterations, styles[0], variants[0])
    ev = bench.behaviour(collect(pol, preset, run_seeds, workers=args.workers), cfg)
    row = results[(results["style"] == styles[0]) & (results["policy"] == f"{variants[0]}-mixture")]
    want = (float(row["mean_speed"].iloc[0]), float(row["crash_rate"].iloc[0]))
    if not np.allclose((ev["mean_speed"], ev["crash_rate"]), want, rtol=0, atol=1e-9):
        raise DriveILError(
            f"rebuilt {styles[0]}/{variants[0]} mixture gives mean speed {ev['mean_speed']:.6f}, "
            f"crash {ev['crash_rate']:.4f}; the report has {want[0]:.6f}, {want[1]:.4f}"
        )
    print(f"rebuild reproduces the report ({styles[0]}/{variants[0]})", flush=True)
    seeds = list(range(args.first_seed, args.first_seed + args.episodes))
    rows: list[dict[str, Any]] = []
    for style in styles:
        cfg0, preset0 = run_config(manifest, style, variants[0])
        exp = bench.behaviour(
            collect(load_expert(style), preset0, seeds, workers=args.workers), cfg0
        )
        rows.append({"style": style, "policy": "expert", **figures(exp)})
        for variant in variants:
            cfg, preset, pol = mixture(manifest, iterations, style, variant)
            app = bench.behaviour(collect(pol, preset, seeds, workers=args.workers), cfg)
            vs_expert = bench.compare(app, exp)
            rows.append(
                {"style": style, "policy": f"{variant}-mixture", **figures(app), **vs_expert}
            )
            print(style, variant, {k: round(v, 3) for k, v in vs_expert.items()})
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows).to_csv(args.out, index=False)
    return 0


if __name__ == "__main__":
    sys.exit(exit_code(main, "confirm_apprenticeship"))
