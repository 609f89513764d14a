"""Demonstrator tracks side by side: one page from several bench folders, one track each.

A bench folder holds one demonstrator (its normalized score is measured against it, so one
folder cannot mix two; :func:`drive_il.bench.report.reference_expert`). The question "does a
learner reach the demonstrator?" has two answers here: with a demonstrator whose choices the
policy observation shows (``cautious``) and with one whose lookahead reads simulator state the
learners never see (``fast``). :func:`write_tracks_report` scores each folder exactly as its own
report does (:func:`drive_il.bench.report.score`), then lays the tracks side by side: one
figure with every learner's IQM interval per track, a table with a column per track, a reading
of the differences, each track's own table and a link to its full report (videos, curves).
"""

from __future__ import annotations

import html
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from drive_il.bench.page import CSS, _bold, _img, _table, interval_text, main_table_display
from drive_il.bench.report import Scored, provenance, score, write_json
from drive_il.cli.common import write_text_atomic
from drive_il.errors import DriveILError

TRACKS_CSS = """
.tracks{display:flex;gap:24px;align-items:flex-start}
.tracks>div{flex:1;min-width:0} .tracks h3{font-size:15px;margin:4px 0}
.tracks video{width:100%;max-width:640px}
"""

DEMONSTRATOR = "the demonstrator"
"""The track table's row of each track's own demonstrator (1 by definition, up to its IQM)."""


def load_track(folder: Path) -> tuple[Scored, dict[str, Any]]:
    """A bench folder's rows scored, and its manifest (sweep, commit)."""
    import json

    from drive_il.bench.store import RowStore

    if not (folder / "runs").is_dir():
        raise DriveILError(f"{folder} holds no bench runs (no runs/ folder)")
    rows = RowStore(folder).all_rows()
    if not rows:
        raise DriveILError(f"{folder}/runs holds no readable run")
    try:
        meta = json.loads((folder / "manifest.json").read_text())
    except (OSError, ValueError):
        meta = {}
    sc = score(rows)
    if sc.main.empty:
        raise DriveILError(f"{folder}: no scored results (it needs the expert and random runs)")
    return sc, meta if isinstance(meta, dict) else {}


def _learners(sc: Scored) -> pd.DataFrame:
    """The main table's rows on the sweep's own evaluation preset, learners first."""
    mt = sc.main[sc.main["display"] == sc.main["algorithm"]]
    return pd.concat([mt[~mt["reference"]], mt[mt["reference"]]])


def _cell(r: pd.Series) -> str:
    runs = f"{r['seeds']} x {r['episodes'] // max(r['seeds'], 1)}"
    return f"{interval_text(r, 'normalized_iqm')}, crash {r['crashed']:.0%} ({runs})"


def track_table(tracks: dict[str, Scored]) -> pd.DataFrame:
    """One row per algorithm (learners by their best IQM over tracks, then the references), a
    column per track: normalized IQM [95 % CI], crash rate (training seeds x episodes). Each
    track's own demonstrator is the row :data:`DEMONSTRATOR`."""
    tables = {
        name: _learners(sc)
        .replace({"algorithm": {f"expert:{sc.expert}": DEMONSTRATOR}})
        .set_index("algorithm")
        for name, sc in tracks.items()
    }
    best: dict[str, float] = {}
    refs: list[str] = []
    for t in tables.values():
        for algo, r in t.iterrows():
            if r["reference"]:
                refs += [str(algo)] if algo not in refs else []
            else:
                best[str(algo)] = max(best.get(str(algo), -1e9), float(r["normalized_iqm"]))
    order = sorted(best, key=lambda a: -best[a]) + refs
    return pd.DataFrame(
        {
            "algorithm": order,
            **{
                f"demonstrator {name}": [_cell(t.loc[a]) if a in t.index else "-" for a in order]
                for name, t in tables.items()
            },
        }
    )


def tracks_reading(tracks: dict[str, Scored]) -> str:
    """The best learner of each track, and for every learner of the first two tracks its IQM
    in both, with whether the intervals resolve the difference."""
    parts = []
    for name, sc in tracks.items():
        learners = _learners(sc)
        learners = learners[~learners["reference"]]
        if learners.empty:
            continue
        b = learners.iloc[0]
        parts.append(
            f"With the `{name}` demonstrator the best learner is **{b['algorithm']}** "
            f"({interval_text(b, 'normalized_iqm')}, crash {b['crashed']:.0%})."
        )
    first, second = list(tracks)[:2]
    a_rows = _learners(tracks[first])
    in_second = set(_learners(tracks[second])["algorithm"])
    for algo in [a for a in a_rows.loc[~a_rows["reference"], "algorithm"] if a in in_second]:
        a = _learners(tracks[first]).set_index("algorithm").loc[algo]
        b = _learners(tracks[second]).set_index("algorithm").loc[algo]
        apart = a["normalized_iqm_lo"] > b["normalized_iqm_hi"] or (
            b["normalized_iqm_lo"] > a["normalized_iqm_hi"]
        )
        parts.append(
            f"{algo}: {a['normalized_iqm']:.2f} of `{first}` against {b['normalized_iqm']:.2f} "
            f"of `{second}` ({'resolved' if apart else 'intervals overlap'})."
        )
    parts.append(
        "Each score is against its own track's demonstrator (1) and the random policy (0), on "
        "the same evaluation seeds within a track."
    )
    return " ".join(parts)


def tracks_figure(tracks: dict[str, Scored], table: pd.DataFrame, path: Path) -> Path:
    """Every learner's normalized IQM with its 95 % interval, one colour per track, in the
    order of ``table`` (:func:`track_table`)."""
    from drive_il.bench.figures import pyplot, save_figure

    plt = pyplot()
    learners = {a for sc in tracks.values() for a in _learners(sc).query("~reference")["algorithm"]}
    algos = [a for a in table["algorithm"] if a in learners][::-1]
    fig, ax = plt.subplots(figsize=(7.5, 0.5 * len(algos) + 1.4))
    colors = ("#1f5fa8", "#d9822b", "#3a923a", "#8e44ad")
    offsets = [0.15 * (i - (len(tracks) - 1) / 2) for i in range(len(tracks))]
    for (name, sc), color, dy in zip(tracks.items(), colors, offsets):
        t = _learners(sc).set_index("algorithm")
        for i, algo in enumerate(algos):
            if algo in t.index:
                r = t.loc[algo]
                ax.plot([r["normalized_iqm_lo"], r["normalized_iqm_hi"]], [i + dy] * 2, color=color)
                ax.plot(r["normalized_iqm"], i + dy, "o", color=color, ms=6)
        ax.plot([], [], "o-", color=color, label=f"demonstrator {name}")
    ax.set_yticks(range(len(algos)), algos)
    for x in (0.0, 1.0):
        ax.axvline(x, color="#cccccc", lw=1, zorder=0)
    ax.set_xlabel("normalized IQM, 95% CI (0: random, 1: the track's demonstrator)")
    ax.set_ylim(-0.6, len(algos) - 0.4)
    ax.legend(loc="lower left", bbox_to_anchor=(0, 1), ncol=len(tracks), fontsize=8, frameon=False)
    ax.grid(axis="x", alpha=0.3)
    return save_figure(fig, path)


def track_videos(folder: Path) -> list[Path]:
    """A track's videos: its report's grid of every algorithm on one episode, else its
    per-algorithm videos (reports of earlier versions)."""
    grid = folder / "videos" / "grid.mp4"
    return [grid] if grid.is_file() else sorted((folder / "videos").glob("*.mp4"))


def _finding_title(folder: Path) -> str:
    """A report folder's first heading (its summary.md), else its name."""
    try:
        for line in (folder / "summary.md").read_text().splitlines():
            if line.startswith("#"):
                return line.lstrip("# ").strip()
    except OSError:
        pass
    return folder.name


def write_tracks_report(
    folders: Sequence[Path], out: Path, *, findings: Sequence[Path] = ()
) -> dict[str, Any]:
    """``out``/report.html, summary.md, manifest.json and plots/tracks.png from the bench
    ``folders`` (two or more, one demonstrator each); ``findings``: report folders linked as
    the reading's background (e.g. what the observation carries, the learners' crashes)."""
    loaded = [(Path(f), *load_track(Path(f))) for f in folders]
    tracks: dict[str, Scored] = {}
    for folder, sc, _ in loaded:
        if sc.expert in tracks:
            raise DriveILError(
                f"{folder} has the demonstrator `{sc.expert}` of another folder: one track each"
            )
        tracks[sc.expert] = sc
    (out / "plots").mkdir(parents=True, exist_ok=True)
    table = track_table(tracks)
    figure = tracks_figure(tracks, table, out / "plots" / "tracks.png")
    text = tracks_reading(tracks)

    def rel(p: Path, name: str) -> str:
        return os.path.relpath(p / name, out)

    sections = [
        (name, folder, meta, main_table_display(_learners(sc)), _learners(sc))
        for (folder, sc, meta), name in zip(loaded, tracks)
    ]
    links = [(rel(f, "summary.md"), _finding_title(f)) for f in findings]
    md = [
        "# drive-il: demonstrator tracks side by side",
        "",
        f"![tracks]({rel(figure.parent, figure.name)})",
        "",
    ]
    md += [text, "", table.to_markdown(index=False), ""]
    if links:
        md += ["Background: " + "; ".join(f"[{t}]({h})" for h, t in links) + ".", ""]
    for name, folder, meta, disp, _ in sections:
        videos = ", ".join(f"[{v.stem}]({rel(v.parent, v.name)})" for v in track_videos(folder))
        md += [f"## The `{name}` track: [{folder.name}]({rel(folder, 'summary.md')})", ""]
        md += [f"Sweep `{meta.get('sweep', folder.name)}`, commit `{meta.get('git_commit')}`.", ""]
        md += [f"Videos: {videos or '-'}.", ""]
        md += [disp.to_markdown(index=False), ""]
    write_text_atomic(out / "summary.md", "\n".join(md))
    write_text_atomic(out / "report.html", _html(text, table, figure, sections, links, rel))
    write_json(
        out / "manifest.json",
        {
            **provenance(),
            "tracks": {
                name: {
                    "folder": str(folder),
                    "sweep": meta.get("sweep"),
                    "git_commit": meta.get("git_commit"),
                }
                for name, folder, meta, _, _ in sections
            },
            "findings": [str(f) for f in findings],
        },
    )
    return {"out": str(out), "tracks": list(tracks), "table": table.to_dict(orient="records")}


def _html(
    text: str,
    table: pd.DataFrame,
    figure: Path,
    sections: list[tuple[str, Path, dict[str, Any], pd.DataFrame, pd.DataFrame]],
    links: list[tuple[str, str]],
    rel: Any,
) -> str:
    parts = [
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>",
        "<meta name='viewport' content='width=device-width, initial-scale=1'>",
        f"<title>drive-il demonstrator tracks</title><style>{CSS}{TRACKS_CSS}</style></head>",
        "<body><main>",
        "<h1>drive-il: demonstrator tracks side by side</h1>",
        "<p class='context'>normalized score (R - R_random) / (R_demonstrator - R_random), "
        "each track against its own demonstrator on the same evaluation seeds</p>",
        f"<div class='hero'>{_img(figure, 'tracks')}",
        f"<p class='reading' id='reading'>{_bold(text)}</p></div>",
        _table(table),
    ]
    if links:
        items = "".join(
            f"<li><a href='{html.escape(h)}'>{html.escape(t)}</a></li>" for h, t in links
        )
        parts.append(f"<h2>Background</h2><ul class='meta'>{items}</ul>")
    columns = [
        f"<div><h3>demonstrator <code>{html.escape(name)}</code></h3>"
        + "".join(
            f"<figure><video controls muted playsinline preload='metadata' "
            f"src='{html.escape(rel(v.parent, v.name))}'></video>"
            f"<figcaption>{html.escape(v.stem)}</figcaption></figure>"
            for v in track_videos(folder)
        )
        + "</div>"
        for name, folder, _, _, _ in sections
    ]
    parts += ["<h2>Videos, track by track</h2>", f"<div class='tracks'>{''.join(columns)}</div>"]
    for name, folder, meta, disp, mt in sections:
        href = html.escape(rel(folder, "report.html"))
        parts += [
            f"<h2>The <code>{html.escape(name)}</code> track</h2>",
            f"<p class='context'><a href='{href}'>{html.escape(folder.name)}: its full report "
            f"(videos, curves)</a>; sweep <code>{html.escape(str(meta.get('sweep', '')))}</code>, "
            f"commit <code>{html.escape(str(meta.get('git_commit')))}</code></p>",
            _table(disp, list(mt["reference"].astype(bool))),
        ]
    parts.append("</main></body></html>")
    return "\n".join(parts)
