"""``drive-il report DIR``: re-render a benchmark report from its stored runs, running nothing;
``drive-il report DIR DIR ... --out OUT``: the demonstrator tracks of several bench folders side
by side (:mod:`drive_il.bench.tracks`)."""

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
    p.add_argument(
        "dir", nargs="+", help="a bench output folder (holds runs/); several: one track each"
    )
    p.add_argument(
        "--out", default=None, help="with several folders: the tracks report's folder (required)"
    )
    p.add_argument(
        "--finding",
        action="append",
        default=[],
        metavar="DIR",
        help="with several folders: a report folder the tracks page links as background",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")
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

    if len(args.dir) > 1 or args.out is not None or args.finding:
        return _tracks(args)
    out = Path(args.dir[0])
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


def _tracks(args: argparse.Namespace) -> dict[str, Any]:
    from drive_il.errors import DriveILError

    if len(args.dir) < 2 or args.out is None:
        raise DriveILError("a tracks report needs two bench folders or more and --out OUT")
    folders = [Path(d) for d in args.dir]
    for f in [*folders, *map(Path, args.finding)]:
        if not f.is_dir():
            raise DriveILError(f"{f} is not a folder")
    if len(set(map(Path.resolve, folders))) < len(folders):
        raise DriveILError("the same folder is given twice")
    out = common.check_output(args.out, overwrite=args.overwrite, kind="dir")
    if out.resolve() in {f.resolve() for f in folders}:
        raise DriveILError(f"--out {out} is one of the tracks; give a new folder")
    if (out / "runs").is_dir():
        raise DriveILError(f"--out {out} is a bench folder; give a new folder")
    for f in folders:
        if not (f / "runs").is_dir():
            raise DriveILError(f"{f} holds no bench runs (no runs/ folder)")
    from drive_il.bench.tracks import write_tracks_report

    summary = write_tracks_report(folders, out, findings=[Path(f) for f in args.finding])
    if not args.json and not args.quiet:
        import pandas as pd

        print(pd.DataFrame(summary["table"]).to_string(index=False))
    return {"out": summary["out"], "tracks": summary["tracks"]}
