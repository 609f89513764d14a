"""The report's page: ``report.html`` (self-contained but for the video file) and
``summary.md``, laid out so the first screen answers the question: the headline figure and its
reading side by side, the main table under them; then videos, curves, per-run curves,
off-policy evaluation, and the run's details (throughput, failed runs, extra tables folded).
"""

from __future__ import annotations

import base64
import dataclasses
import html
import re
from pathlib import Path
from typing import Any

import pandas as pd

CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:0;color:#1d1d1f;
 background:#fafafa}
main{max-width:1360px;margin:0 auto;padding:12px 20px}
h1{font-size:20px;margin:6px 0 2px} h2{font-size:17px;margin:26px 0 8px;
 border-bottom:1px solid #ddd;padding-bottom:4px}
.context{color:#555;font-size:13px;margin:0 0 8px}
.hero{display:flex;gap:20px;align-items:flex-start}
.hero img{width:720px;max-width:60%;border:1px solid #e3e3e3;background:#fff}
.reading{font-size:14px;line-height:1.45;max-width:600px;background:#fff;
 border-left:4px solid #1f5fa8;padding:8px 12px;margin:0}
table.t{border-collapse:collapse;font-size:13px;background:#fff;margin:8px 0}
.t th{background:#eef2f7;text-align:left;padding:4px 9px;border-bottom:2px solid #c9d3e0}
.t td{padding:3px 9px;border-bottom:1px solid #eee;font-variant-numeric:tabular-nums;
 white-space:nowrap}
.t tr:nth-child(even) td{background:#f7f9fb}
.t tr.ref td{color:#777}
figure{display:inline-block;margin:4px 10px 10px 0;vertical-align:top}
figure img{max-width:600px;border:1px solid #e3e3e3;background:#fff}
figcaption{font-size:12px;color:#555}
video{max-width:100%;border:1px solid #ccc}
details{margin:6px 0} summary{cursor:pointer;font-size:14px}
ul.meta{font-size:13px;color:#444}
"""


def _img(path: Path, title: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    return f"<img src='data:image/png;base64,{data}' alt='{html.escape(title)}'>"


def _bold(text: str) -> str:
    """``**x**`` and `` `x` `` of the generated reading as HTML."""
    text = html.escape(text)
    text = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", text)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", text)


def _table(df: pd.DataFrame, ref_rows: list[bool] | None = None) -> str:
    out = df.to_html(index=False, float_format=lambda x: f"{x:.3g}", border=0, classes="t")
    if ref_rows:
        body = out.split("<tbody>", 1)
        parts = body[1].split("<tr>")
        parts = [parts[0]] + [
            ("<tr class='ref'>" if is_ref else "<tr>") + p for p, is_ref in zip(parts[1:], ref_rows)
        ]
        out = body[0] + "<tbody>" + "".join(parts)
    return out


def interval_text(r: pd.Series, key: str, fmt: str = ".3f") -> str:
    return f"{r[key]:{fmt}} [{r[key + '_lo']:{fmt}}, {r[key + '_hi']:{fmt}}]"


def main_table_display(mt: pd.DataFrame) -> pd.DataFrame:
    """The main table as shown: eight columns, one interval column per metric."""
    recs = [r for _, r in mt.iterrows()]
    return pd.DataFrame(
        {
            "algorithm": mt["display"],
            "demos": mt["budget"],
            "runs": [
                f"{r['seeds']} seeds x {r['episodes'] // max(r['seeds'], 1)} ep"
                if r["ci_over"] == "seeds"
                else f"{r['episodes']} ep"
                for r in recs
            ],
            "normalized IQM [95% CI]": [interval_text(r, "normalized_iqm") for r in recs],
            "normalized mean [95% CI]": [interval_text(r, "normalized") for r in recs],
            "return": [interval_text(r, "return", ".2f") for r in recs],
            "crash rate": [interval_text(r, "crashed", ".2f") for r in recs],
            "speed m/s": mt["mean_speed"].map(lambda x: f"{x:.1f}"),
        }
    )


@dataclasses.dataclass
class Page:
    sweep: str
    expert: str
    header: list[str]
    reading: str
    mt: pd.DataFrame
    bt: pd.DataFrame
    poi: pd.DataFrame
    tables: dict[str, list[dict[str, Any]]]
    plots: dict[str, list[tuple[str, Path]]]
    grid: tuple[str, list[dict[str, Any]]] | None
    failed: pd.DataFrame
    out: Path

    def _context(self) -> str:
        if self.mt.empty:
            return f"demonstrator `{self.expert}`"
        learners = self.mt[~self.mt["reference"]]
        demos = sorted(set(learners["budget"])) if len(learners) else []
        return (
            f"demonstrator `{self.expert}`; {len(learners)} learner rows at "
            f"{', '.join(map(str, demos)) or '-'} demonstration episodes; normalized score "
            "(R - R_random) / (R_expert - R_random) on the same evaluation seeds"
        )

    def _display(self) -> pd.DataFrame:
        return main_table_display(self.mt)

    # -- markdown ---------------------------------------------------------------------------
    def markdown(self) -> str:
        out = self.out
        md = [f"# drive-il benchmark: `{self.sweep}`", "", self._context(), ""]
        for title, p in self.plots.get("headline", []):
            md += [f"![{title}]({p.relative_to(out)})", ""]
        md += [self.reading, ""]
        if not self.mt.empty:
            md += [self._display().to_markdown(index=False), ""]
        if self.grid:
            md += [
                "## Videos",
                "",
                f"[every algorithm on one evaluation episode]({self.grid[0]})",
                "",
            ]
        for section, title in (
            ("curves", "Curves"),
            ("runs", "Per-run curves"),
            ("ope", "Off-policy evaluation"),
        ):
            if self.plots.get(section):
                md += [f"## {title}", ""]
                md += [f"![{t}]({p.relative_to(out)})" for t, p in self.plots[section]]
                md += [""]
        if not self.poi.empty:
            md += [
                "## Probability of improvement over bc",
                "",
                self.poi.to_markdown(index=False, floatfmt=".3f"),
                "",
            ]
        if not self.bt.empty:
            cols = [c for c in self.bt.columns if c != "display"]
            md += [
                "## Score vs demonstrations",
                "",
                self.bt[cols].to_markdown(index=False, floatfmt=".3f"),
                "",
            ]
        for name, recs in self.tables.items():
            md += [
                f"## {name.replace('_', ' ')}",
                "",
                pd.DataFrame(recs).to_markdown(index=False, floatfmt=".4g"),
                "",
            ]
        md += ["## About this run", ""] + [f"- {x}" for x in self.header] + [""]
        if len(self.failed):
            md += [
                "## Failed runs",
                "",
                self.failed[["run_id", "error"]].to_markdown(index=False),
                "",
            ]
        return "\n".join(md) + "\n"

    # -- html -------------------------------------------------------------------------------
    def html(self) -> str:
        parts = [
            "<!doctype html><html lang='en'><head><meta charset='utf-8'>",
            "<meta name='viewport' content='width=device-width, initial-scale=1'>",
            f"<title>drive-il {html.escape(self.sweep)}</title><style>{CSS}</style></head>",
            "<body><main>",
            f"<h1>drive-il benchmark: {html.escape(self.sweep)}</h1>",
            f"<p class='context'>{_bold(self._context())}</p>",
            "<div class='hero'>",
            *(_img(p, t) for t, p in self.plots.get("headline", [])),
            f"<p class='reading' id='reading'>{_bold(self.reading)}</p></div>",
        ]
        if not self.mt.empty:
            parts.append(_table(self._display(), list(self.mt["reference"].astype(bool))))
        if self.grid:
            rel, eps = self.grid
            seed = next((e["seed"] for e in eps if "seed" in e), "")
            missing = [e["policy"] for e in eps if e.get("missing_model")]
            note = (
                f"; not shown (their models are not stored with the report): {', '.join(missing)}"
                if missing
                else ""
            )
            parts += [
                "<h2>Every algorithm on the same evaluation episode</h2>",
                f"<p class='context'>seed {seed}; a red frame marks a crash; 4 steps a second"
                f"{html.escape(note)}</p>",
                f"<video controls muted playsinline preload='metadata' src='{html.escape(rel)}'>"
                "</video>",
            ]
        for section, title in (
            ("curves", "Score, crashes and profiles"),
            ("runs", "Per-run curves (mean over seeds, band from lowest to highest)"),
            ("ope", "Off-policy evaluation"),
        ):
            figs = self.plots.get(section, [])
            if figs:
                parts.append(f"<h2>{html.escape(title)}</h2>")
                parts += [
                    f"<figure>{_img(p, t)}<figcaption>{html.escape(t)}</figcaption></figure>"
                    for t, p in figs
                ]
        folded = []
        if not self.poi.empty:
            folded.append(("probability of improvement over bc", self.poi))
        if not self.bt.empty:
            folded.append(("score vs demonstrations", self.bt.drop(columns=["display"])))
        folded += [(n.replace("_", " "), pd.DataFrame(r)) for n, r in self.tables.items()]
        if folded:
            parts.append("<h2>Tables</h2>")
            parts += [
                f"<details><summary>{html.escape(n)} ({len(df)} rows)</summary>{_table(df)}"
                "</details>"
                for n, df in folded
            ]
        parts.append("<h2>About this run</h2><ul class='meta'>")
        parts += [f"<li>{_bold(x)}</li>" for x in self.header]
        parts.append("</ul>")
        if len(self.failed):
            parts += ["<h2>Failed runs</h2>", _table(self.failed[["run_id", "error"]])]
        parts.append("</main></body></html>")
        return "\n".join(parts)
