"""The report's figures (matplotlib, Agg): the headline interval plot, score and crash rate
against demonstrations with bands, performance profiles, probability of improvement, per-run
curves averaged over seeds, and off-policy estimates against the truth.

Every function takes tables computed by :mod:`drive_il.bench.report` (the numbers the tables
show) and writes one PNG; none computes a figure of its own beyond drawing.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

REFERENCE_COLOR = "#888888"
DPI = 100


def pyplot() -> Any:
    """matplotlib's pyplot on the Agg backend (off-screen)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: Path, *, dpi: int = DPI, tight: bool = True) -> Path:
    """Lay out (``tight``), write and close ``fig``; the reports' and the scripts' one way."""
    if tight:
        fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path


def headline(mt: pd.DataFrame, path: Path) -> Path:
    """Normalized score per algorithm: IQM (filled) and mean (open) with their 95 % intervals,
    best IQM on top; references (expert, random) in grey."""
    plt = pyplot()
    mt = mt.sort_values("normalized_iqm", ascending=True)
    # rows 0.42 in apart, closer beyond 10 so that the figure and the table below it stay on
    # the first screen (the page's layout check)
    fig, ax = plt.subplots(figsize=(7.5, min(0.42 * len(mt), 4.2) + 1.2))
    y = np.arange(len(mt))
    for i, (_, r) in enumerate(mt.iterrows()):
        color = REFERENCE_COLOR if r["reference"] else "#1f5fa8"
        ax.plot([r["normalized_iqm_lo"], r["normalized_iqm_hi"]], [i + 0.12] * 2, color=color, lw=3)
        ax.plot(r["normalized_iqm"], i + 0.12, "o", color=color, ms=7)
        ax.plot([r["normalized_lo"], r["normalized_hi"]], [i - 0.12] * 2, color=color, lw=1.2)
        ax.plot(r["normalized"], i - 0.12, "o", mfc="white", color=color, ms=6)
    ax.set_yticks(y, mt["display"])
    for x in (0.0, 1.0):
        ax.axvline(x, color="#cccccc", lw=1, zorder=0)
    ax.set_xlabel("normalized score (0: random, 1: the demonstrator)")
    ax.plot([], [], "o", color="black", label="IQM, 95% CI")
    ax.plot([], [], "o", mfc="white", color="black", label="mean, 95% CI")
    ax.legend(loc="lower right", fontsize=8, frameon=False)
    ax.grid(axis="x", alpha=0.3)
    return save_figure(fig, path)


def budget_bands(bt: pd.DataFrame, path: Path, col: str, ylabel: str) -> Path | None:
    """``col`` (with ``col_lo``/``col_hi``) against demonstration budget, a band per learner."""
    if bt.empty:
        return None
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, g in bt.groupby("display", sort=False):
        g = g.sort_values("budget")
        (line,) = ax.plot(g["budget"], g[col], marker="o", label=str(label))
        ax.fill_between(
            g["budget"], g[f"{col}_lo"], g[f"{col}_hi"], alpha=0.2, color=line.get_color()
        )
    if bt["budget"].nunique() > 1:
        ax.set_xscale("log")
    ax.set_xlabel("demonstration episodes")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return save_figure(fig, path)


def profiles(
    curves: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]], taus: np.ndarray, path: Path
) -> Path | None:
    """Performance profiles ``P(normalized score > tau)`` with their bands."""
    if not curves:
        return None
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, (p, lo, hi) in curves.items():
        (line,) = ax.plot(taus, p, label=label)
        ax.fill_between(taus, lo, hi, alpha=0.15, color=line.get_color())
    ax.set_xlabel("normalized score tau")
    ax.set_ylabel("share of evaluation episodes above tau")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return save_figure(fig, path)


def improvement(poi: pd.DataFrame, baseline: str, path: Path) -> Path | None:
    """``P(X > baseline)`` per learner with its 95 % interval; 0.5 marked."""
    if poi.empty:
        return None
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 0.4 * len(poi) + 1.2))
    y = np.arange(len(poi))
    ax.errorbar(poi["p"], y, xerr=[poi["p"] - poi["lo"], poi["hi"] - poi["p"]], fmt="o", capsize=3)
    ax.set_yticks(y, poi["algorithm"])
    ax.axvline(0.5, color="#cccccc", lw=1, zorder=0)
    ax.set_xlim(0, 1)
    ax.set_xlabel(f"probability of improvement over {baseline}")
    ax.grid(axis="x", alpha=0.3)
    return save_figure(fig, path)


def averaged_curves(curves: list[dict[str, Any]], path: Path) -> Path:
    """Curves of one plot: those sharing a label and x values (the same learner over seeds) as
    their mean with a band from the lowest to the highest seed; any other as its own line."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    groups: dict[tuple[str, tuple[float, ...]], list[list[float]]] = defaultdict(list)
    for c in curves:
        groups[(c.get("group", c.get("label", "")), tuple(map(float, c["x"])))].append(
            list(map(float, c["y"]))
        )
    for (label, x), ys in groups.items():
        arr = np.asarray(ys, dtype=float)
        (line,) = ax.plot(
            x, arr.mean(0), marker=".", label=f"{label} (n={len(ys)})" if label else None
        )
        if len(ys) > 1:
            ax.fill_between(x, arr.min(0), arr.max(0), alpha=0.2, color=line.get_color())
    ax.set_xlabel(curves[0].get("xlabel", ""))
    ax.set_ylabel(curves[0].get("ylabel", ""))
    ax.set_title(curves[0]["plot"].replace("_", " "))
    ax.grid(alpha=0.3)
    if any(label for label, _ in groups):
        ax.legend(fontsize=7)
    return save_figure(fig, path)


def ope_scatter(est: pd.DataFrame, path: Path) -> Path | None:
    """Off-policy estimate against on-policy truth, one panel per estimator, the diagonal drawn,
    the estimate's interval as a vertical bar and the truth's standard error as a horizontal one;
    log axes when the values span more than two orders of magnitude."""
    if est.empty:
        return None
    plt = pyplot()
    names = list(dict.fromkeys(est["estimator"]))
    cols = min(3, len(names))
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 3.1 * rows), squeeze=False)
    vals = np.concatenate([est["truth"].to_numpy(float), est["estimate"].to_numpy(float)])
    vals = vals[np.isfinite(vals)]
    lo, hi = (float(vals.min()), float(vals.max())) if vals.size else (0.0, 1.0)
    pad = 0.05 * (hi - lo or 1.0)
    log = vals.size and lo > 0 and hi / lo > 100
    for ax, name in zip(axes.flat, names):
        g = est[est["estimator"] == name]
        yerr = None
        if {"ci_lo", "ci_hi"} <= set(g):
            yerr = [
                (g["estimate"] - g["ci_lo"]).clip(lower=0),
                (g["ci_hi"] - g["estimate"]).clip(lower=0),
            ]
        xerr = g["truth_se"] if "truth_se" in g else None
        ax.errorbar(g["truth"], g["estimate"], xerr=xerr, yerr=yerr, fmt="o", ms=4, capsize=2)
        ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], color="#999999", lw=1, zorder=0)
        ax.set_xlim(lo - pad, hi + pad)
        ax.set_ylim(lo - pad, hi + pad)
        if log:
            ax.set_xscale("log")
            ax.set_yscale("log")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(names) :]:
        ax.axis("off")
    fig.supxlabel("on-policy return (truth)", fontsize=9)
    fig.supylabel("off-policy estimate", fontsize=9)
    return save_figure(fig, path)
