"""Report builder: rows of a sweep -> tables, plots, videos, ``summary.md`` and ``report.html``.

Rows may carry, besides ``episodes``:

* ``curves``: a list of ``{"plot", "label", "x", "y", "xlabel", "ylabel"}``; every curve with
  the same ``plot`` name is drawn in one PNG (DAgger rounds, compounding error, convergence);
* ``tables``: ``{name: [records]}``, rendered as extra tables (OPE estimates, confusion matrix).

Normalized scores use the random policy and the demonstrator (the sweep's ``expert``, by default
``fast``) evaluated on the same preset and seeds: ``(R - R_random) / (R_expert - R_random)``.
"""

from __future__ import annotations

import base64
import datetime
import html
import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from drive_il.data.io import git_commit
from drive_il.eval import bootstrap_ci

EPISODE_COLS = ("return", "length", "crashed", "mean_speed", "lane_changes", "right_lane_share")


def label_of(row: dict[str, Any]) -> str:
    spec = row["spec"]
    opts = dict(spec.get("options") or [])
    if spec["algo"] == "expert":
        return f"expert:{opts.get('label', opts.get('expert', 'fast'))}"
    return str(opts.get("label") and f"{spec['algo']}:{opts['label']}" or spec["algo"])


def episodes_frame(rows: list[dict[str, Any]]) -> pd.DataFrame:
    """One row per evaluation episode of every successful run."""
    recs = []
    for r in rows:
        if r.get("status") != "ok" or not r.get("episodes"):
            continue
        spec = r["spec"]
        for e in r["episodes"]:
            recs.append(
                {
                    "run_id": r["run_id"],
                    "algo": spec["algo"],
                    "label": label_of(r),
                    "train_seed": spec["seed"],
                    "budget": spec["budget"],
                    "eval_preset": e.get("eval_preset", spec["eval_preset"]),
                    **{k: v for k, v in e.items() if k != "eval_preset"},
                }
            )
    df = pd.DataFrame(recs)
    if not df.empty:
        df["crashed"] = df["crashed"].astype(float)
    return df


def runs_frame(rows: list[dict[str, Any]]) -> pd.DataFrame:
    recs = []
    for r in rows:
        spec = r["spec"]
        rec = {
            "run_id": r["run_id"],
            "algo": spec["algo"],
            "label": label_of(r),
            "seed": spec["seed"],
            "budget": spec["budget"],
            "phase": spec["phase"],
            "status": r.get("status"),
            "wall_time_s": r.get("wall_time_s"),
            "error": r.get("error", ""),
        }
        for k, v in r.items():
            if isinstance(v, (int, float, str, bool)) and k not in rec and k not in ("policy",):
                rec[k] = v
        recs.append(rec)
    return pd.DataFrame(recs)


def reference_expert(rows: list[dict[str, Any]]) -> str:
    """The sweep's demonstrator: the expert its ``demos`` runs collect from (the default expert
    when there are none). Rows of several demonstrators cannot share one normalized score."""
    from drive_il.errors import DriveILError
    from drive_il.experts import DEFAULT_EXPERT

    names = {
        str(dict(r["spec"].get("options") or []).get("expert", DEFAULT_EXPERT))
        for r in rows
        if r["spec"]["algo"] == "demos"
    }
    if len(names) > 1:
        raise DriveILError(f"one report cannot mix demonstrators: {sorted(names)}")
    return names.pop() if names else DEFAULT_EXPERT


def references(ep: pd.DataFrame, expert: str) -> dict[str, tuple[float, float]]:
    """Per evaluation preset: (random return, the reference ``expert``'s return)."""
    out = {}
    for preset, g in ep.groupby("eval_preset"):
        rnd = g[g["algo"] == "random"]["return"]
        exp = g[g["label"] == f"expert:{expert}"]["return"]
        if len(rnd) and len(exp) and abs(exp.mean() - rnd.mean()) > 1e-9:
            out[str(preset)] = (float(rnd.mean()), float(exp.mean()))
    return out


def add_normalized(ep: pd.DataFrame, refs: dict[str, tuple[float, float]]) -> pd.DataFrame:
    ep = ep.copy()
    ep["normalized"] = np.nan
    for preset, (r0, r1) in refs.items():
        m = ep["eval_preset"] == preset
        ep.loc[m, "normalized"] = (ep.loc[m, "return"] - r0) / (r1 - r0)
    return ep


def iqm(x: np.ndarray) -> float:
    """Interquartile mean (mean of the middle 50%), as in rliable."""
    x = np.sort(np.asarray(x, dtype=float))
    if x.size == 0:
        return float("nan")
    lo, hi = int(np.floor(0.25 * x.size)), int(np.ceil(0.75 * x.size))
    return float(x[lo:hi].mean()) if hi > lo else float(x.mean())


def main_table(ep: pd.DataFrame) -> pd.DataFrame:
    """Per (label, eval preset) at each label's largest budget: mean with a 95% bootstrap interval
    over training seeds when there are 3 or more, else over evaluation episodes; IQM over seeds'
    (or episodes') normalized scores."""
    recs = []
    for (label, preset), g in ep.groupby(["label", "eval_preset"], sort=False):
        g = g[g["budget"] == g["budget"].max()]
        by_seed = g.groupby("train_seed")
        unit = "seeds" if by_seed.ngroups >= 3 else "episodes"
        rec: dict[str, Any] = {
            "algorithm": label,
            "eval_preset": preset,
            "budget": int(g["budget"].max()),
            "seeds": by_seed.ngroups,
            "episodes": len(g),
            "ci_over": unit,
        }
        for col in ("normalized", "return", "crashed", "mean_speed"):
            vals = by_seed[col].mean().to_numpy() if unit == "seeds" else g[col].to_numpy()
            rec[col] = float(np.mean(vals))
            rec[f"{col}_lo"], rec[f"{col}_hi"] = bootstrap_ci(vals)
            if col == "normalized":
                rec["normalized_iqm"] = iqm(vals)
        recs.append(rec)
    return pd.DataFrame(recs)


def budget_table(ep: pd.DataFrame) -> pd.DataFrame:
    learners = ep[ep["budget"] > 0]
    if learners.empty:
        return pd.DataFrame()
    g = learners.groupby(["label", "eval_preset", "budget"])
    return g.agg(
        normalized=("normalized", "mean"),
        crash_rate=("crashed", "mean"),
        episodes=("return", "size"),
        seeds=("train_seed", "nunique"),
    ).reset_index()


# -- plots ---------------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_budget(bt: pd.DataFrame, path: Path, col: str, ylabel: str) -> Path | None:
    if bt.empty or bt["budget"].nunique() < 1:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    for (label, preset), g in bt.groupby(["label", "eval_preset"]):
        g = g.sort_values("budget")
        ax.plot(g["budget"], g[col], marker="o", label=f"{label} ({preset})")
    ax.set_xscale("log")
    ax.set_xlabel("expert demonstration episodes")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_curves(curves: list[dict[str, Any]], path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    for c in curves:
        ax.plot(c["x"], c["y"], marker=".", label=c.get("label", ""))
    ax.set_xlabel(curves[0].get("xlabel", ""))
    ax.set_ylabel(curves[0].get("ylabel", ""))
    ax.set_title(curves[0]["plot"].replace("_", " "))
    ax.grid(alpha=0.3)
    if any(c.get("label") for c in curves):
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# -- manifest, videos ----------------------------------------------------------------------------
def manifest(rows: list[dict[str, Any]], sweep: str, wall: float) -> dict[str, Any]:
    from drive_il.data.io import package_versions

    return {
        "sweep": sweep,
        "created": datetime.datetime.now(datetime.UTC).isoformat(),
        "git_commit": git_commit(),
        "package_versions": package_versions(),
        "wall_time_s": wall,
        "runs": [
            {
                "run_id": r["run_id"],
                "spec": r["spec"],
                "status": r.get("status"),
                "wall_time_s": r.get("wall_time_s"),
                "error": r.get("error"),
            }
            for r in rows
        ],
    }


def policy_for_row(row: dict[str, Any]):
    from drive_il.policies import load_policy

    spec = row["spec"]
    opts = dict(spec.get("options") or [])
    if spec["algo"] == "expert":
        return load_policy(f"expert:{opts.get('expert', 'fast')}")
    if spec["algo"] == "random":
        return load_policy("random")
    if row.get("model"):
        return load_policy(row["model"])
    return None


def make_videos(rows: list[dict[str, Any]], out: Path, preset: str, seed: int) -> dict[str, str]:
    """One short video per algorithm label (its first run that has a policy)."""
    from drive_il.video import render_policy_video

    vids: dict[str, str] = {}
    (out / "videos").mkdir(parents=True, exist_ok=True)
    for r in rows:
        if r.get("status") != "ok" or r["spec"]["algo"] == "demos":
            continue
        label = label_of(r)
        if label in vids:
            continue
        path = out / "videos" / f"{label.replace(':', '_')}.mp4"
        if not path.exists():
            policy = policy_for_row(r)
            if policy is None:
                continue
            render_policy_video(
                policy, path, preset, seed=seed, obs_type=getattr(policy, "obs_type", "features")
            )
        vids[label] = str(path.relative_to(out))
    return vids


# -- writing -------------------------------------------------------------------------------------
def _fmt_ci(r: pd.Series, col: str) -> str:
    return f"{r[col]:.3f} [{r[col + '_lo']:.3f}, {r[col + '_hi']:.3f}]"


def main_table_display(mt: pd.DataFrame) -> pd.DataFrame:
    """The main table with "mean [lo, hi]" cells, as shown in summary.md and report.html."""
    return pd.DataFrame(
        {
            "algorithm": mt["algorithm"],
            "eval": mt["eval_preset"],
            "demos": mt["budget"],
            "seeds": mt["seeds"],
            "episodes": mt["episodes"],
            "normalized (95% CI)": [_fmt_ci(r, "normalized") for _, r in mt.iterrows()],
            "IQM": mt["normalized_iqm"].map(lambda x: f"{x:.3f}"),
            "return": [_fmt_ci(r, "return") for _, r in mt.iterrows()],
            "crash rate": [_fmt_ci(r, "crashed") for _, r in mt.iterrows()],
            "mean speed": mt["mean_speed"].map(lambda x: f"{x:.2f}"),
            "CI over": mt["ci_over"],
        }
    )


def main_table_markdown(mt: pd.DataFrame) -> str:
    return main_table_display(mt).to_markdown(index=False)


def write_report(
    rows: list[dict[str, Any]],
    out: str | Path,
    *,
    sweep: str,
    wall: float,
    video_preset: str | None = None,
    videos: bool = True,
    notes: list[str] | None = None,
) -> dict[str, Any]:
    """Write results.{parquet,csv}, runs.csv, manifest.json, plots/, videos/, summary.md and
    report.html under ``out``; return a small summary."""
    from drive_il.seeds import EVAL_SEED_BASE

    out = Path(out)
    (out / "plots").mkdir(parents=True, exist_ok=True)
    ep = episodes_frame(rows)
    ref_expert = reference_expert(rows)
    refs = references(ep, ref_expert) if not ep.empty else {}
    if not ep.empty:
        ep = add_normalized(ep, refs)
        ep.to_parquet(out / "results.parquet", index=False)
        ep.to_csv(out / "results.csv", index=False)
    runs = runs_frame(rows)
    runs.to_csv(out / "runs.csv", index=False)
    (out / "manifest.json").write_text(
        json.dumps(manifest(rows, sweep, wall), indent=1, default=str)
    )

    mt = main_table(ep) if not ep.empty else pd.DataFrame()
    bt = budget_table(ep) if not ep.empty else pd.DataFrame()
    plots: list[tuple[str, Path]] = []
    for col, ylabel in (("normalized", "normalized score"), ("crash_rate", "crash rate")):
        p = plot_budget(bt, out / "plots" / f"{col}_vs_demos.png", col, ylabel)
        if p is not None:
            plots.append((f"{ylabel} vs demonstrations", p))
    curves: dict[str, list[dict[str, Any]]] = defaultdict(list)
    tables: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        if r.get("status") != "ok":
            continue
        for c in r.get("curves", []):
            spec = r["spec"]
            run = f"{label_of(r)} b{spec['budget']} s{spec['seed']}"
            curves[c["plot"]].append({**c, "label": f"{run} {c.get('label', '')}".strip()})
        for name, recs in (r.get("tables") or {}).items():
            spec = r["spec"]
            tables[name].extend(
                {"run": label_of(r), "budget": spec["budget"], "seed": spec["seed"], **x}
                for x in recs
            )
    for name, cs in curves.items():
        plots.append((name.replace("_", " "), plot_curves(cs, out / "plots" / f"{name}.png")))
    vids = {}
    if videos:
        vids = make_videos(
            rows, out, video_preset or rows[0]["spec"]["eval_preset"], EVAL_SEED_BASE
        )

    failed = runs[runs["status"] != "ok"] if not runs.empty else runs
    md = [f"# drive-il benchmark: `{sweep}`", ""]
    md += [
        f"- runs: {len(runs)} ({len(failed)} failed); wall time {wall:.0f} s",
        f"- git commit: `{git_commit()}`",
    ]
    for preset, (r0, r1) in refs.items():
        md.append(f"- references on `{preset}`: random {r0:.2f}, expert:{ref_expert} {r1:.2f}")
    md += [f"- {n}" for n in notes or []]
    md += ["", "## Main table", "", main_table_markdown(mt) if not mt.empty else "(no results)", ""]
    md += [
        "BC and DAgger policies decide from observations alone, without simulator access; "
        "apprenticeship and IRL policies are the planner (with simulator lookahead) driven by "
        "a learned reward, like the expert.",
        "",
    ]
    if not bt.empty:
        md += ["## Score vs demonstrations", "", bt.to_markdown(index=False, floatfmt=".3f"), ""]
    for name, recs in tables.items():
        md += [
            f"## {name.replace('_', ' ')}",
            "",
            pd.DataFrame(recs).to_markdown(index=False, floatfmt=".4g"),
            "",
        ]
    if len(failed):
        md += ["## Failed runs", "", failed[["run_id", "error"]].to_markdown(index=False), ""]
    md += ["## Plots", ""] + [f"![{t}]({p.relative_to(out)})" for t, p in plots]
    md += ["", "## Videos", ""] + [f"- [{k}]({v})" for k, v in vids.items()]
    (out / "summary.md").write_text("\n".join(md) + "\n")
    (out / "report.html").write_text(_html(sweep, md, mt, bt, tables, plots, vids, out, failed))
    return {
        "out": str(out),
        "runs": len(runs),
        "failed": int(len(failed)),
        "main_table": mt.to_dict(orient="records") if not mt.empty else [],
    }


def _html(sweep, md, mt, bt, tables, plots, vids, out: Path, failed) -> str:
    def table(df: pd.DataFrame) -> str:
        return df.to_html(index=False, float_format=lambda x: f"{x:.3f}", border=0, classes="t")

    intro = md[: next(i for i, x in enumerate(md) if x.startswith("## "))]
    head = "\n".join(f"<li>{html.escape(x[2:])}</li>" for x in intro if x.startswith("- "))
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>drive-il {html.escape(sweep)}</title><style>body{{font-family:sans-serif;"
        "max-width:1100px;margin:2em auto;padding:0 1em}} table.t{{border-collapse:collapse;"
        "font-size:13px}} .t td,.t th{{border-bottom:1px solid #ddd;padding:3px 8px}}"
        " img{{max-width:540px;margin:4px}} video{{width:540px;margin:4px}}</style></head><body>",
        f"<h1>drive-il benchmark: {html.escape(sweep)}</h1><ul>{head}</ul>",
        "<h2>Main table</h2>",
        table(mt) if not mt.empty else "<p>(no results)</p>",
        "<p>BC and DAgger decide from observations alone, without simulator access; "
        "apprenticeship and IRL policies are the planner driven by a learned reward.</p>",
    ]
    if not bt.empty:
        parts += ["<h2>Score vs demonstrations</h2>", table(bt)]
    for name, recs in tables.items():
        parts += [f"<h2>{html.escape(name.replace('_', ' '))}</h2>", table(pd.DataFrame(recs))]
    if len(failed):
        parts += ["<h2>Failed runs</h2>", table(failed[["run_id", "error"]])]
    parts += ["<h2>Plots</h2>"]
    for title, p in plots:
        data = base64.b64encode(p.read_bytes()).decode()
        parts.append(
            f"<figure><img src='data:image/png;base64,{data}' alt='{html.escape(title)}'>"
            f"<figcaption>{html.escape(title)}</figcaption></figure>"
        )
    parts += ["<h2>Videos</h2>"]
    for label, rel in vids.items():
        parts.append(
            f"<figure><video controls muted playsinline preload='metadata' "
            f"src='{html.escape(rel)}'></video><figcaption>{html.escape(label)}"
            "</figcaption></figure>"
        )
    parts.append("</body></html>")
    return "\n".join(parts)
