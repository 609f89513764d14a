"""Evaluation: one row per episode, summaries with bootstrap intervals, normalized scores.

Evaluation seeds lie in the validation, evaluation or holdout band (:mod:`drive_il.seeds`), never
among the training seeds.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from drive_il.data.rollout import collect
from drive_il.envs import EnvPreset
from drive_il.seeds import EVAL_SEED_BASE, eval_seeds
from drive_il.types import Policy

METRICS = (
    "return",
    "length",
    "crashed",
    "mean_speed",
    "lane_changes",
    "right_lane_share",
    "distance",
)


def evaluate(
    policy: Policy,
    preset: str | EnvPreset = "fast",
    episodes: int = 100,
    seed: int = EVAL_SEED_BASE,
    *,
    obs_type: str = "features",
    workers: int = 1,
    progress: bool = False,
) -> pd.DataFrame:
    """Roll ``policy`` out on evaluation seeds ``seed .. seed + episodes - 1``: one row per
    episode with the columns ``policy, seed`` and :data:`METRICS`."""
    eps = collect(
        policy,
        preset,
        eval_seeds(episodes, seed),
        obs_type=obs_type,
        workers=workers,
        progress=progress,
        desc=f"eval {policy.name}",
    )
    df = pd.DataFrame([e.stats for e in eps])
    df["crashed"] = df["crashed"].astype(float)
    return df


def bootstrap_ci(
    x: Sequence[float] | np.ndarray,
    *,
    n_boot: int = 2000,
    level: float = 0.95,
    seed: int = 0,
    stat: Any = np.mean,
) -> tuple[float, float]:
    """Two-sided percentile bootstrap interval of ``stat(x)``."""
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return (float("nan"), float("nan"))
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(n_boot, x.size))
    stats = stat(x[idx], axis=1)
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(stats, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def normalized_score(ret: float | np.ndarray, random_ret: float, expert_ret: float) -> Any:
    """``(R - R_random) / (R_expert - R_random)``: 0 is random, 1 is the expert."""
    denom = expert_ret - random_ret
    if abs(denom) < 1e-9:
        raise ValueError("expert and random returns coincide: normalized score undefined")
    return (np.asarray(ret) - random_ret) / denom


def summarize(
    df: pd.DataFrame,
    *,
    random_return: float | None = None,
    expert_return: float | None = None,
    seed: int = 0,
) -> pd.DataFrame:
    """Per policy: mean and 95% bootstrap interval of every metric, plus the normalized score
    when the reference returns (random and expert, on the same seeds) are given."""
    rows = []
    for name, g in df.groupby("policy", sort=False):
        row: dict[str, Any] = {"policy": name, "episodes": len(g)}
        for m in METRICS:
            if m not in g:
                continue
            row[m] = float(g[m].mean())
            row[f"{m}_lo"], row[f"{m}_hi"] = bootstrap_ci(g[m].to_numpy(), seed=seed)
        if random_return is not None and expert_return is not None:
            ns = normalized_score(g["return"].to_numpy(), random_return, expert_return)
            row["normalized"] = float(ns.mean())
            row["normalized_lo"], row["normalized_hi"] = bootstrap_ci(ns, seed=seed)
        rows.append(row)
    return pd.DataFrame(rows)


def format_summary(summary: pd.DataFrame) -> str:
    """A plain-text table: mean [lo, hi] per metric."""
    cols = ["return", "crashed", "mean_speed", "lane_changes", "right_lane_share"]
    if "normalized" in summary:
        cols = ["normalized", *cols]
    lines = []
    header = f"{'policy':<28}{'n':>5}" + "".join(f"{c:>24}" for c in cols)
    lines.append(header)
    for _, r in summary.iterrows():
        cells = "".join(
            f"{r[c]:>8.3f} [{r[c + '_lo']:.2f}, {r[c + '_hi']:.2f}]".rjust(24) for c in cols
        )
        lines.append(f"{str(r['policy']):<28}{int(r['episodes']):>5}{cells}")
    return "\n".join(lines)
