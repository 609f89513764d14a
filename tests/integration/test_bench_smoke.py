"""The README's main command, end to end: `drive-il bench --preset smoke` writes a report, and a
rerun reuses every finished run and rebuilds the same results."""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from scipy.stats import trim_mean

CHROMIUM = next(
    (p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None
)
REQUIRE_BROWSER = os.environ.get("DRIVE_IL_REQUIRE_BROWSER") == "1"
"""Set by .ci/run, which installs Chromium: the browser checks then fail instead of skipping."""


def _command(out) -> list[str]:
    return [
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


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """One run of the README's main command: its folder and its --json summary."""
    out = tmp_path_factory.mktemp("bench") / "smoke"
    p = subprocess.run(_command(out), capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    return out, json.loads(p.stdout)


def test_smoke_bench_report_and_resume(smoke):
    out, res = smoke
    cmd = _command(out)
    assert res["failed"] == 0
    algos = {r["algorithm"] for r in res["main_table"]}
    assert {"expert:fast", "random", "bc", "dagger", "imitation-bc"} <= algos
    for f in ("results.parquet", "results.csv", "summary.md", "report.html", "manifest.json"):
        assert (out / f).is_file(), f
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "<video" in html
    assert (out / "videos" / "grid.mp4").stat().st_size > 1000
    first = pd.read_parquet(out / "results.parquet")
    _numbers_match_the_stored_results(out, res, first, html)
    _throughput_counts_every_run(out, res, first)
    stamps = {f.name: f.stat().st_mtime_ns for f in (out / "runs").glob("*.json")}

    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert {f.name: f.stat().st_mtime_ns for f in (out / "runs").glob("*.json")} == stamps
    pd.testing.assert_frame_equal(pd.read_parquet(out / "results.parquet"), first)
    # drive-il report re-renders from the stored runs alone: the same results and main table.
    again = [sys.executable, "-m", "drive_il", "report", str(out), "--json"]  # grid reused
    p = subprocess.run(again, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    pd.testing.assert_frame_equal(pd.read_parquet(out / "results.parquet"), first)
    assert json.loads(p.stdout)["main_table"] == json.loads(json.dumps(res["main_table"]))


def _numbers_match_the_stored_results(out, res, ep: pd.DataFrame, html: str) -> None:
    """Every number of the headline table, recomputed from results.parquet, is the one shown."""
    from drive_il.bench.page import main_table_display
    from drive_il.bench.report import main_table

    again = main_table(ep)
    shown = pd.DataFrame(res["main_table"])
    cols = [c for c in again.select_dtypes("number").columns if c != "reference"]
    assert list(again["algorithm"]) == list(shown["algorithm"])
    np.testing.assert_allclose(again[cols].to_numpy(float), shown[cols].to_numpy(float))
    for cell in main_table_display(again).to_numpy().ravel():
        assert str(cell) in html
    # The IQM itself, independently: the trimmed mean of each row's episodes (one seed here).
    for _, r in again.iterrows():
        g = ep[(ep["label"] == r["algorithm"]) & (ep["eval_preset"] == r["eval_preset"])]
        g = g[g["budget"] == g["budget"].max()]
        assert r["normalized_iqm"] == pytest.approx(trim_mean(g["normalized"], 0.25))
        assert r["normalized_iqm_lo"] <= r["normalized_iqm"] <= r["normalized_iqm_hi"]


def _throughput_counts_every_run(out, res, ep: pd.DataFrame) -> None:
    rows = [json.loads(f.read_text()) for f in (out / "runs").glob("*.json")]
    tp = res["throughput"]
    assert tp["runs_counted"] == len(rows)
    assert tp["env_steps"] == sum(r["env_steps_taken"] for r in rows)
    assert tp["env_steps"] >= ep["length"].sum() > 0  # evaluation steps, plus demos and training
    assert tp["simulator_bound_s"] > 0 and tp["wall_over_bound"] > 0
    assert 0 < tp["run_peak_rss_mb_max"] < 2048


@pytest.mark.skipif(CHROMIUM is None and not REQUIRE_BROWSER, reason="Chromium is not installed")
def test_smoke_report_in_a_real_browser(smoke, tmp_path, load_script):
    """The report a person opens: in headless Chromium every image decodes, the video grid plays,
    no page error, the headline figure and the 8-column table fit in the first 1000 px of a
    1400 px window, and the first screen's screenshot is not blank."""
    assert CHROMIUM is not None, "DRIVE_IL_REQUIRE_BROWSER=1 but no Chromium on PATH"
    out, _ = smoke
    check = load_script("check_report")
    res = check.check_report(out / "report.html", CHROMIUM, screenshot=tmp_path / "first.png")
    assert res["ok"], (res["errors"], res["videos"], [i for i in res["images"] if not i["ok"]])
    assert len(res["videos"]) == 1 and res["videos"][0]["advanced"]
    layout = res["layout"]
    assert layout["viewport"] == [1400, 1000]
    assert layout["headline"] is not None and layout["headline"]["bottom"] <= 1000
    assert layout["table"]["bottom"] <= 1000 and layout["table_columns"] <= 8
    assert res["screenshot_std"] > check.BLANK_STD
