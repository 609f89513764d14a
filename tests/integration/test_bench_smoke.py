"""The README's main command, end to end: `drive-il bench --preset smoke` writes a report, and a
rerun reuses every finished run and rebuilds the same results."""

import json
import subprocess
import sys

import pandas as pd


def test_smoke_bench_report_and_resume(tmp_path):
    out = tmp_path / "smoke"
    cmd = [
        sys.executable,
        "-m",
        "drive_il",
        "bench",
        "--preset",
        "smoke",
        "--out",
        str(out),
        "--quiet",
        "--json",
    ]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads(p.stdout)
    assert res["failed"] == 0
    algos = {r["algorithm"] for r in res["main_table"]}
    assert {"expert:fast", "random", "bc", "dagger", "imitation-bc"} <= algos
    for f in ("results.parquet", "results.csv", "summary.md", "report.html", "manifest.json"):
        assert (out / f).is_file(), f
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "<video" in html
    for v in (out / "videos").glob("*.mp4"):
        assert v.stat().st_size > 1000
    first = pd.read_parquet(out / "results.parquet")
    stamps = {f.name: f.stat().st_mtime_ns for f in (out / "runs").glob("*.json")}

    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert {f.name: f.stat().st_mtime_ns for f in (out / "runs").glob("*.json")} == stamps
    pd.testing.assert_frame_equal(pd.read_parquet(out / "results.parquet"), first)
