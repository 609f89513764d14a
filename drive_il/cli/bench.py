"""``drive-il bench``: run a benchmark sweep and write its report."""

from __future__ import annotations

import argparse
import resource
import time
from pathlib import Path
from typing import Any

from drive_il.cli import common


def add_parser(sub: Any) -> None:
    p = sub.add_parser("bench", help="run a benchmark sweep and write its report")
    p.add_argument("--preset", default="smoke", help="smoke | quick | full")
    p.add_argument(
        "--backend", default="local", choices=("local", "ray"), help="process pool or Ray"
    )
    p.add_argument("--workers", type=common.workers, default=2, help="parallel runs")
    p.add_argument("--out", default=None, help="report folder (default reports/PRESET)")
    p.add_argument("--no-videos", action="store_true", help="skip the videos")
    common.add_output_options(p)
    g = p.add_argument_group("sweep overrides (default: the preset's)")
    g.add_argument(
        "--learners", type=common.comma_names, default=None, help="comma-separated learners"
    )
    g.add_argument(
        "--budgets", type=common.comma_ints, default=None, help="demonstration budgets, e.g. 1,5,50"
    )
    g.add_argument(
        "--seeds", type=common.comma_ints, default=None, help="training seeds, e.g. 0,1,2"
    )
    g.add_argument(
        "--styles",
        type=common.comma_names,
        default=None,
        help="reference expert styles (the demonstrator always runs: it normalizes scores)",
    )
    g.add_argument(
        "--expert",
        default=None,
        help="the demonstrator: demonstrations, DAgger labels, OPE behavior and the normalizing "
        "reference (default: fast)",
    )
    g.add_argument(
        "--eval-episodes",
        type=common.positive_int,
        default=None,
        help="evaluation episodes per run",
    )
    p.set_defaults(func=run)


def _show(v: Any) -> str:
    return ",".join(map(str, v)) if isinstance(v, tuple) else str(v)


def run(args: argparse.Namespace) -> dict[str, Any] | common.Outcome:
    # The output folder first: it needs no import of the benchmark's modules.
    out = args.out or f"reports/{args.preset}"
    out_path = Path(out)
    if out_path.exists() and not out_path.is_dir():
        from drive_il.errors import DriveILError

        raise DriveILError(f"--out {out} is a file; give a report folder")
    if not out_path.exists():
        common.check_output(out_path, overwrite=False, kind="dir")

    from drive_il.bench.sweeps import OVERRIDABLE, skipped_learners, sweep_preset, sweep_runs

    overrides = {k: getattr(args, k) for k in OVERRIDABLE if getattr(args, k) is not None}
    sw = sweep_preset(args.preset, overrides)
    specs = sweep_runs(sw)

    from drive_il.bench.report import write_report
    from drive_il.bench.runner import run_sweep
    from drive_il.bench.store import RowStore

    label = args.preset
    if overrides:
        label += " (" + "; ".join(f"{k}={_show(v)}" for k, v in overrides.items()) + ")"
    t0 = time.perf_counter()
    rows = run_sweep(specs, out, backend=args.backend, workers=args.workers, quiet=args.quiet)
    wall = time.perf_counter() - t0
    total = RowStore(Path(out)).add_invocation(wall)
    notes = [
        f"learners not in this version (left out): {', '.join(s)}"
        for s in [skipped_learners(sw)]
        if s
    ]
    from drive_il.bench.throughput import peak_rss_mb, plain_step_rate, throughput

    tp = throughput(
        rows,
        wall=total,
        workers=args.workers,
        plain_steps_per_s=plain_step_rate(sw.eval_presets[0]),
    )
    tp["parent_peak_rss_mb"] = peak_rss_mb()
    tp["children_peak_rss_mb"] = peak_rss_mb(resource.RUSAGE_CHILDREN) if args.workers > 1 else None
    summary = write_report(
        rows,
        out,
        sweep=label,
        wall=total,
        videos=not args.no_videos,
        video_preset=sw.eval_presets[0],
        notes=notes,
        throughput=tp,
    )
    summary["wall_time_s"] = wall
    summary["total_wall_time_s"] = total
    if not args.json:
        from drive_il.bench.report import headline_text

        print(headline_text(summary))
        summary = {k: v for k, v in summary.items() if k not in ("main_table", "throughput")}
        summary["summary"] = str(Path(out) / "summary.md")
    failed = [r for r in rows if r.get("status") != "ok"]
    if not failed:
        return summary
    lines = [f"run {r['run_id']} failed: {_first_line(r.get('error', ''))}" for r in failed]
    lines.append(f"{len(failed)} of {len(rows)} runs failed; rerun the same command to retry them")
    return common.Outcome(summary, code=1, messages=lines)


def _first_line(text: str) -> str:
    return (text.strip().splitlines() or ["(no message)"])[0]
