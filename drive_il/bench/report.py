"""Report builder: rows of a sweep -> tables, plots, videos, ``summary.md`` and ``report.html``.

Rows may carry, besides ``episodes``:

* ``curves``: a list of ``{"plot", "label", "x", "y", "xlabel", "ylabel"}``; every curve with
  the same ``plot`` name is drawn in one PNG (DAgger rounds, compounding error, convergence);
* ``tables``: ``{name: [records]}``, rendered as extra tables (OPE estimates, confusion matrix).

Normalized scores use the random policy and the demonstrator (the sweep's ``expert``, by default
``fast``) evaluated on the same preset and seeds: ``(R - R_random) / (R_expert - R_random)``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from drive_il.bench import stats
from drive_il.bench.page import Page, interval_text, main_table_display
from drive_il.cli.common import write_text_atomic
from drive_il.data.io import git_commit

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


@dataclasses.dataclass(frozen=True)
class Scored:
    """A sweep's rows scored: one row per evaluation episode with its normalized score, the
    demonstrator and its references, the main table, P(improvement over bc) and their reading.
    The bench's report and the tracks report (:mod:`drive_il.bench.tracks`) both start here."""

    episodes: pd.DataFrame
    expert: str
    refs: dict[str, tuple[float, float]]
    main: pd.DataFrame
    improvement: pd.DataFrame
    reading: str


def score(rows: list[dict[str, Any]]) -> Scored:
    """Score a sweep's rows (see :class:`Scored`)."""
    ep = episodes_frame(rows)
    expert = reference_expert(rows)
    refs = references(ep, expert) if not ep.empty else {}
    if not ep.empty:
        ep = add_normalized(ep, refs)
    scored = not ep.empty and bool(ep["normalized"].notna().any())
    mt = main_table(ep) if scored else pd.DataFrame()
    poi = improvement_table(ep) if scored else pd.DataFrame()
    text = reading(mt, poi, expert) if not mt.empty else "No scored results."
    return Scored(ep, expert, refs, mt, poi, text)


REFERENCE_ALGOS = ("expert", "random")
"""Rows that normalize the scores rather than compete."""
TAUS = np.linspace(-0.25, 1.25, 61)
"""Normalized-score thresholds of the performance profiles."""


def main_preset(ep: pd.DataFrame) -> str:
    """The sweep's own evaluation preset: the one most episodes were evaluated on."""
    return str(ep["eval_preset"].value_counts().idxmax())


def _units(g: pd.DataFrame, col: str) -> tuple[np.ndarray, str]:
    """The values intervals are computed over: per-seed means with 3 or more training seeds,
    else the evaluation episodes."""
    by_seed = g.groupby("train_seed")[col]
    if by_seed.ngroups >= 3:
        return by_seed.mean().to_numpy(float), "seeds"
    return g[col].to_numpy(float), "episodes"


def _with_interval(rec: dict[str, Any], col: str, values: np.ndarray, statistic: str) -> None:
    key = col if statistic == "mean" else f"{col}_{statistic}"
    rec[key], rec[f"{key}_lo"], rec[f"{key}_hi"] = stats.interval([values], statistic)


def main_table(ep: pd.DataFrame) -> pd.DataFrame:
    """Per (label, eval preset) at each label's largest budget: the normalized score's IQM and
    mean, return, crash rate and speed, each with its 95 % stratified-bootstrap interval
    (:mod:`drive_il.bench.stats`) over training seeds when there are 3 or more, else over
    evaluation episodes. Best IQM first, references last."""
    main = main_preset(ep)
    recs = []
    for (label, preset), g in ep.groupby(["label", "eval_preset"], sort=False):
        g = g[g["budget"] == g["budget"].max()]
        norm, unit = _units(g, "normalized")
        rec: dict[str, Any] = {
            "algorithm": label,
            "display": label if preset == main else f"{label} ({preset})",
            "eval_preset": preset,
            "reference": str(g["algo"].iloc[0]) in REFERENCE_ALGOS,
            "budget": int(g["budget"].max()),
            "seeds": int(g["train_seed"].nunique()),
            "episodes": len(g),
            "ci_over": unit,
        }
        _with_interval(rec, "normalized", norm, "iqm")
        _with_interval(rec, "normalized", norm, "mean")
        for col in ("return", "crashed", "mean_speed"):
            _with_interval(rec, col, _units(g, col)[0], "mean")
        recs.append(rec)
    mt = pd.DataFrame(recs)
    if mt.empty:
        return mt
    return mt.sort_values(["reference", "normalized_iqm"], ascending=[True, False]).reset_index(
        drop=True
    )


def budget_table(ep: pd.DataFrame) -> pd.DataFrame:
    """Per (label, eval preset, budget) of the learners: the mean normalized score and crash
    rate with their 95 % intervals (over seeds with 3 or more, else episodes)."""
    learners = ep[ep["budget"] > 0]
    if learners.empty:
        return pd.DataFrame()
    main = main_preset(ep)
    recs = []
    for (label, preset, budget), g in learners.groupby(["label", "eval_preset", "budget"]):
        rec: dict[str, Any] = {
            "algorithm": label,
            "display": label if preset == main else f"{label} ({preset})",
            "eval_preset": preset,
            "budget": int(budget),
            "seeds": int(g["train_seed"].nunique()),
            "episodes": len(g),
        }
        _with_interval(rec, "normalized", _units(g, "normalized")[0], "mean")
        _with_interval(rec, "crash_rate", _units(g, "crashed")[0], "mean")
        recs.append(rec)
    return pd.DataFrame(recs)


def _learner_groups(ep: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """Each learner's episodes at its largest budget on the main preset (references left out)."""
    main = ep[(ep["eval_preset"] == main_preset(ep)) & ~ep["algo"].isin(REFERENCE_ALGOS)]
    return {
        str(label): g[g["budget"] == g["budget"].max()]
        for label, g in main.groupby("label", sort=False)
    }


def improvement_table(ep: pd.DataFrame, baseline: str = "bc") -> pd.DataFrame:
    """``P(X > baseline)`` on the normalized score for every other learner, with its 95 %
    stratified-bootstrap interval: over per-seed means when both have 3 or more training seeds,
    else over both's evaluation episodes (one unit for both sides)."""
    groups = _learner_groups(ep)
    if baseline not in groups:
        return pd.DataFrame()
    base = groups[baseline]
    recs = []
    for label, g in groups.items():
        if label == baseline:
            continue
        x, unit = _units(g, "normalized")
        y, base_unit = _units(base, "normalized")
        if unit != base_unit:
            x, y, unit = (
                g["normalized"].to_numpy(float),
                base["normalized"].to_numpy(float),
                "episodes",
            )
        p, lo, hi = stats.probability_of_improvement([x], [y])
        recs.append({"algorithm": label, "p": p, "lo": lo, "hi": hi, "over": unit})
    return pd.DataFrame(recs)


def profile_curves(ep: pd.DataFrame) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Each learner's performance profile over its evaluation episodes; the band resamples the
    episodes within each training seed (stratified by seed)."""
    return {
        label: stats.performance_profile(
            [s["normalized"].to_numpy(float) for _, s in g.groupby("train_seed")], TAUS
        )
        for label, g in _learner_groups(ep).items()
    }


def reading(mt: pd.DataFrame, poi: pd.DataFrame, expert: str) -> str:
    """One paragraph read off the main table: the best learner by IQM, which of its differences
    the intervals resolve, the crash rates, and the probability of improvement over BC."""
    learners = mt[~mt["reference"] & (mt["display"] == mt["algorithm"])]
    if learners.empty:
        return "No learner in this sweep: the table holds the references only."
    best = learners.iloc[0]
    unit = "training seeds" if best["ci_over"] == "seeds" else "evaluation episodes"
    parts = [
        f"The best learner by interquartile mean is **{best['algorithm']}**: normalized IQM "
        f"{interval_text(best, 'normalized_iqm')} (1 is the demonstrator `{expert}`, 0 the random "
        f"policy; intervals are 95 % stratified-bootstrap over {unit}), crash rate "
        f"{best['crashed']:.0%}."
    ]
    above = [
        r["algorithm"]
        for _, r in learners.iloc[1:].iterrows()
        if r["normalized_iqm_hi"] < best["normalized_iqm_lo"]
    ]
    ties = [
        r["algorithm"]
        for _, r in learners.iloc[1:].iterrows()
        if r["normalized_iqm_hi"] >= best["normalized_iqm_lo"]
    ]
    if above:
        parts.append(f"Its interval lies above those of {', '.join(above)} (resolved).")
    if ties:
        parts.append(
            f"It overlaps {', '.join(ties)}: those differences are not resolved by this sweep."
        )
    if set(learners["ci_over"]) == {"seeds", "episodes"}:
        few = ", ".join(learners.loc[learners["ci_over"] == "episodes", "algorithm"])
        parts.append(
            f"{few} ran with fewer than 3 training seeds: their intervals are over evaluation "
            "episodes and leave out the spread between seeds."
        )
    ref = mt[mt["algorithm"] == f"expert:{expert}"]
    if len(ref):
        parts.append(f"The demonstrator crashes in {ref.iloc[0]['crashed']:.0%} of its episodes.")
    if not poi.empty:
        resolved = poi[(poi["lo"] > 0.5) | (poi["hi"] < 0.5)]
        sentence = "; ".join(
            f"{r['algorithm']} {r['p']:.2f} [{r['lo']:.2f}, {r['hi']:.2f}]"
            for _, r in poi.iterrows()
        )
        parts.append(
            f"Probability of improvement over bc: {sentence}"
            + (
                f" (resolved for {', '.join(resolved['algorithm'])})."
                if len(resolved)
                else " (none resolved)."
            )
        )
    return " ".join(parts)


# -- manifest, videos ----------------------------------------------------------------------------
def provenance() -> dict[str, Any]:
    """What every report's ``manifest.json`` starts with: the command line, when, the commit
    and the package versions."""
    import sys

    from drive_il.data.io import package_versions

    return {
        "argv": list(sys.argv),
        "created": datetime.datetime.now(datetime.UTC).isoformat(),
        "git_commit": git_commit(),
        "package_versions": package_versions(),
    }


def write_json(path: Path, data: Any) -> Path:
    """``data`` as indented JSON at ``path``, written atomically (numpy scalars, paths and
    other objects as strings)."""
    return write_text_atomic(Path(path), json.dumps(data, indent=1, default=_json_default) + "\n")


def _json_default(x: Any) -> Any:
    return x.item() if isinstance(x, np.generic) else str(x)


def write_summary(out: str | Path, summary: str, manifest: dict[str, Any]) -> None:
    """A report's ``summary.md`` (``summary``) and ``manifest.json`` (:func:`provenance`, then
    ``manifest``'s keys) under ``out``, each written atomically: the two files every
    benchmark script and the bench write the same way."""
    out = Path(out)
    write_json(out / "manifest.json", {**provenance(), **manifest})
    write_text_atomic(out / "summary.md", summary if summary.endswith("\n") else summary + "\n")


def manifest(
    rows: list[dict[str, Any]],
    sweep: str,
    wall: float,
    throughput: dict[str, Any] | None = None,
    computed_at: str | None = None,
) -> dict[str, Any]:
    return {
        **provenance(),
        "sweep": sweep,
        "git_commit": computed_at or git_commit(),
        "rendered_at_commit": git_commit(),
        "wall_time_s": wall,
        "throughput": throughput,
        "runs": [
            {
                "run_id": r["run_id"],
                "spec": r["spec"],
                "status": r.get("status"),
                "wall_time_s": r.get("wall_time_s"),
                "env_steps_taken": r.get("env_steps_taken"),
                "peak_rss_mb": r.get("peak_rss_mb"),
                "error": r.get("error"),
            }
            for r in rows
        ],
    }


def model_path(row: dict[str, Any], out: Path) -> Path | None:
    """A row's saved model: where the run wrote it, else under ``out/models/`` (a report folder
    moved or copied); None when neither exists (reports are committed without their models)."""
    if not row.get("model"):
        return None
    path = Path(row["model"])
    for cand in (path, out / "models" / path.name):
        if cand.is_file():
            return cand
    return None


def policy_for_row(row: dict[str, Any], out: Path) -> Any:
    """The policy a row evaluated (None: a row without one, or whose model is not stored)."""
    from drive_il.policies import load_policy

    spec = row["spec"]
    opts = dict(spec.get("options") or [])
    if spec["algo"] == "expert":
        return load_policy(f"expert:{opts.get('expert', 'fast')}")
    if spec["algo"] == "random":
        return load_policy("random")
    path = model_path(row, out)
    return load_policy(str(path)) if path is not None else None


def stored_episode(
    runs: list[dict[str, Any]], out: Path, label: str, seed: int
) -> tuple[list[Any], dict[str, Any]] | None:
    """Episode ``seed`` of one of a label's ``runs`` from the video an earlier report stored
    for the label (``videos/<label>.mp4``, recorded on that seed), when the video can be tied to
    one run: the only run whose episode on that seed has the video's length (frames - 1). The
    caption's return and crash are that run's; None when no run or several runs fit."""
    from drive_il.video import read_frames

    path = out / "videos" / f"{label.replace(':', '_')}.mp4"
    if not path.is_file():
        return None
    frames = read_frames(path)
    fits = [
        (r, e)
        for r in runs
        for e in r.get("episodes", [])
        if e.get("seed") == seed and int(e.get("length", -1)) == len(frames) - 1
    ]
    if len(fits) != 1:
        return None
    ((run, ep),) = fits
    summary = {
        "policy": label,
        "seed": seed,
        "return": float(ep["return"]),
        "crashed": bool(ep["crashed"]),
        "run_id": run["run_id"],
        "from_video": path.name,
    }
    return frames, summary


def make_grid_video(
    rows: list[dict[str, Any]], out: Path, preset: str, seed: int
) -> tuple[str, list[dict[str, Any]]] | None:
    """One video of every algorithm (its first run that has a policy) driving the same
    evaluation episode ``seed``, tiled side by side (:func:`drive_il.video.grid_frames`), at
    ``videos/grid.mp4``; reused when ``videos/grid.json`` says it shows the same runs and seed.
    Returns the path relative to ``out`` and the episodes' summaries."""
    from drive_il.video import grid_frames, record_episode, write_video

    by_label: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        if r.get("status") == "ok" and r.get("episodes"):  # a run that evaluated a policy
            by_label[label_of(r)].append(r)
    # Each label's run at its largest budget, first seed: the runs of the main table.
    chosen = {
        label: min(rs, key=lambda r: (-r["spec"]["budget"], r["spec"]["seed"]))
        for label, rs in by_label.items()
    }
    key = {"seed": seed, "preset": preset, "runs": [r["run_id"] for r in chosen.values()]}
    folder = out / "videos"
    folder.mkdir(parents=True, exist_ok=True)
    meta, path = folder / "grid.json", folder / "grid.mp4"
    if path.exists() and meta.exists():
        old = json.loads(meta.read_text())
        if old.get("key") == key:
            return str(path.relative_to(out)), old["episodes"]
    episodes: list[tuple[list[Any], dict[str, Any]]] = []
    missing: list[str] = []
    for label, r in chosen.items():
        policy = policy_for_row(r, out)
        if policy is None:
            stored = stored_episode(by_label[label], out, label, seed)
            if stored is None:
                missing.append(label)
            else:
                episodes.append(stored)
            continue
        with contextlib.suppress(AttributeError):
            policy.name = label  # the frames' banner names the algorithm, not the model file
        frames, summary = record_episode(
            policy, preset, seed=seed, obs_type=getattr(policy, "obs_type", "features")
        )
        summary["policy"] = label
        episodes.append((frames, summary))
    if not episodes:
        return None
    write_video(grid_frames(episodes, columns=2, scale=1.0), path)
    summaries = [s for _, s in episodes] + [
        {"policy": label, "missing_model": True} for label in missing
    ]
    meta.write_text(json.dumps({"key": key, "episodes": summaries}, indent=1))
    return str(path.relative_to(out)), summaries


# -- writing -------------------------------------------------------------------------------------
def main_table_markdown(mt: pd.DataFrame) -> str:
    return main_table_display(mt).to_markdown(index=False)


def _collect_extras(
    rows: list[dict[str, Any]],
) -> tuple[dict[str, list[dict[str, Any]]], dict[str, list[dict[str, Any]]]]:
    """The rows' per-run curves (grouped by plot; ``group`` names the learner and budget, so
    seeds average) and extra tables (grouped by name)."""
    curves: dict[str, list[dict[str, Any]]] = defaultdict(list)
    tables: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        if r.get("status") != "ok":
            continue
        spec = r["spec"]
        run = f"{label_of(r)} b{spec['budget']}"
        for c in r.get("curves", []):
            curves[c["plot"]].append({**c, "group": f"{run} {c.get('label', '')}".strip()})
        for name, recs in (r.get("tables") or {}).items():
            tables[name].extend(
                {"run": label_of(r), "budget": spec["budget"], "seed": spec["seed"], **x}
                for x in recs
            )
    return curves, tables


OPE_TABLE = "ope_estimates"


def write_report(
    rows: list[dict[str, Any]],
    out: str | Path,
    *,
    sweep: str,
    wall: float,
    video_preset: str | None = None,
    videos: bool = True,
    notes: list[str] | None = None,
    throughput: dict[str, Any] | None = None,
    computed_at: str | None = None,
) -> dict[str, Any]:
    """Write results.{parquet,csv}, runs.csv, manifest.json, plots/, videos/, summary.md and
    report.html under ``out``; return a small summary with the main table. ``throughput``: the
    sweep's figures from :func:`drive_il.bench.throughput.throughput`, shown in the header;
    ``computed_at``: the commit that computed the runs, when it is not this one (a report
    re-rendered by ``drive-il report``)."""
    from drive_il.bench import figures
    from drive_il.bench.throughput import throughput_lines
    from drive_il.seeds import EVAL_SEED_BASE

    out = Path(out)
    (out / "plots").mkdir(parents=True, exist_ok=True)
    sc = score(rows)
    ep, ref_expert, refs, mt, poi = sc.episodes, sc.expert, sc.refs, sc.main, sc.improvement
    if not ep.empty:
        ep.to_parquet(out / "results.parquet", index=False)
        ep.to_csv(out / "results.csv", index=False)
    runs = runs_frame(rows)
    runs.to_csv(out / "runs.csv", index=False)
    write_json(out / "manifest.json", manifest(rows, sweep, wall, throughput, computed_at))
    scored = not mt.empty
    bt = budget_table(ep) if scored else pd.DataFrame()
    text = sc.reading
    plots: dict[str, list[tuple[str, Path]]] = defaultdict(list)

    def add(section: str, title: str, path: Path | None) -> None:
        if path is not None:
            plots[section].append((title, path))

    plot_dir = out / "plots"
    if not mt.empty:
        add("headline", "normalized score", figures.headline(mt, plot_dir / "headline.png"))
    if not bt.empty and bt["budget"].nunique() > 1:
        for col, ylabel in (("normalized", "normalized score"), ("crash_rate", "crash rate")):
            path = plot_dir / f"{col}_vs_demos.png"
            add(
                "curves", f"{ylabel} vs demonstrations", figures.budget_bands(bt, path, col, ylabel)
            )
    if scored:
        profiles = figures.profiles(profile_curves(ep), TAUS, plot_dir / "profiles.png")
        add("curves", "performance profiles", profiles)
        better = figures.improvement(poi, "bc", plot_dir / "improvement.png")
        add("curves", "probability of improvement over bc", better)
    curves, tables = _collect_extras(rows)
    curves.pop("ope_estimate_vs_truth", None)  # runs of earlier versions; the scatter replaces it
    for name, cs in curves.items():
        add("runs", name.replace("_", " "), figures.averaged_curves(cs, plot_dir / f"{name}.png"))
    if OPE_TABLE in tables:
        scatter = figures.ope_scatter(pd.DataFrame(tables[OPE_TABLE]), plot_dir / "ope.png")
        add("ope", "off-policy estimate against truth", scatter)
    grid = None
    if videos and rows:
        grid = make_grid_video(
            rows, out, video_preset or rows[0]["spec"]["eval_preset"], EVAL_SEED_BASE
        )
    failed = runs[runs["status"] != "ok"] if not runs.empty else runs
    header = [
        f"runs: {len(runs)} ({len(failed)} failed); wall time {wall:.0f} s",
        f"git commit: `{computed_at or git_commit()}`"
        + (f" (runs); report rendered at `{git_commit()}`" if computed_at else ""),
        *(
            f"references on `{preset}`: random {r0:.2f}, expert:{ref_expert} {r1:.2f}"
            for preset, (r0, r1) in refs.items()
        ),
        *(throughput_lines(throughput) if throughput else []),
        *(notes or []),
    ]
    page = Page(sweep, ref_expert, header, text, mt, bt, poi, tables, plots, grid, failed, out)
    write_text_atomic(out / "summary.md", page.markdown())
    write_text_atomic(out / "report.html", page.html())
    return {
        "out": str(out),
        "runs": len(runs),
        "failed": int(len(failed)),
        "main_table": mt.to_dict(orient="records") if not mt.empty else [],
        "reading": text,
        "throughput": throughput,
    }


def headline_text(summary: dict[str, Any]) -> str:
    """The main table of a :func:`write_report` summary as plain text, for the terminal."""
    mt = pd.DataFrame(summary.get("main_table") or [])
    if mt.empty:
        return "(no scored results)"
    return main_table_display(mt).to_string(index=False)
