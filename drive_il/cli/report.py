"""``drive-il report DIR``: re-render a benchmark report from its stored runs, running nothing."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from drive_il.cli import common


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "report",
        help="re-render a bench report from its stored runs (rewrites the report's own files)",
    )
    p.add_argument("dir", help="a bench output folder (holds runs/)")
    p.add_argument("--no-videos", action="store_true", help="skip the video grid")
    common.add_output_options(p)
    p.set_defaults(func=run)


def _json(path: Path) -> Any:
    try:
        return json.loads(path.read_text()) if path.is_file() else None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return None


def run(args: argparse.Namespace) -> dict[str, Any]:
    from drive_il.errors import DriveILError

    out = Path(args.dir)
    if not out.is_dir():
        raise DriveILError(f"{out} is not a folder")
    if not (out / "runs").is_dir():
        raise DriveILError(f"{out} holds no bench runs (no runs/ folder)")
    common.check_output(out / "report.html", overwrite=True)

    from drive_il.bench.report import headline_text, write_report
    from drive_il.bench.store import RowStore

    rows = RowStore(out).all_rows()
    if not rows:
        raise DriveILError(f"{out}/runs holds no readable run")
    meta = _json(out / "manifest.json") or {}
    # The bench's order (its manifest lists the runs as it wrote them); new runs last.
    order = {r.get("run_id"): i for i, r in enumerate(meta.get("runs") or [])}
    rows.sort(key=lambda r: order.get(r.get("run_id"), len(order)))
    stamp = _json(out / "bench.json") or {}
    walls = _json(out / "invocations.json")
    wall = float(sum(walls)) if isinstance(walls, list) else float(meta.get("wall_time_s") or 0)
    presets = [r["spec"]["eval_preset"] for r in rows if "spec" in r]
    summary = write_report(
        rows,
        out,
        sweep=str(meta.get("sweep") or out.name),
        wall=wall,
        videos=not args.no_videos,
        video_preset=max(set(presets), key=presets.count) if presets else None,
        throughput=meta.get("throughput"),
        computed_at=stamp.get("git_commit") or meta.get("git_commit"),
    )
    if not args.json:
        print(headline_text(summary))
        summary = {k: v for k, v in summary.items() if k not in ("main_table", "throughput")}
    return summary
