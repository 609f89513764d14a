"""The demonstrator tracks report: two committed bench folders side by side."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from drive_il.bench.report import score
from drive_il.bench.store import RowStore
from drive_il.bench.tracks import DEMONSTRATOR, track_table, tracks_reading

ROOT = Path(__file__).resolve().parents[2]
CAUTIOUS = ROOT / "reports" / "dagger-selective-20"
FAST = ROOT / "reports" / "dagger-selective-20-fast"


def _drive_il(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "drive_il", *args], capture_output=True, text=True, timeout=300
    )


def test_each_track_shows_its_own_report_numbers(tmp_path):
    out = tmp_path / "tracks"
    p = _drive_il("report", str(CAUTIOUS), str(FAST), "--out", str(out), "--json",
                  "--finding", str(ROOT / "reports" / "realizability"))  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["tracks"] == ["cautious", "fast"]
    html = (out / "report.html").read_text()
    md = (out / "summary.md").read_text()
    for folder, track in ((CAUTIOUS, "cautious"), (FAST, "fast")):
        mt = score(RowStore(folder).all_rows()).main.set_index("algorithm")
        dagger = mt.loc["dagger"]
        cell = f"{dagger['normalized_iqm']:.3f} [{dagger['normalized_iqm_lo']:.3f}, "
        assert cell in html and cell in md, track
        assert f"crash {dagger['crashed']:.0%}" in html
    assert html.count("data:image/png;base64,") == 1
    for rel in (f.split("'")[0] for f in html.split("href='")[1:]):
        assert (out / rel).resolve().is_file(), rel
    manifest = json.loads((out / "manifest.json").read_text())
    assert set(manifest["tracks"]) == {"cautious", "fast"}


def test_track_table_and_reading():
    tracks = {
        name: score(RowStore(folder).all_rows())
        for name, folder in (("cautious", CAUTIOUS), ("fast", FAST))
    }
    table = track_table(tracks)
    assert list(table["algorithm"]) == ["dagger", DEMONSTRATOR, "random"]
    assert list(table.columns) == ["algorithm", "demonstrator cautious", "demonstrator fast"]
    text = tracks_reading(tracks)
    fast = tracks["fast"].main.set_index("algorithm").loc["dagger"]
    assert f"{fast['normalized_iqm']:.2f} of `fast`" in text
    assert "resolved" in text  # 0.96 [0.94, 0.98] against 0.76 [0.70, 0.83]


@pytest.mark.parametrize(
    "extra, message",
    [
        ((str(ROOT / "reports" / "dagger-selective-50"),), "another folder"),
        ((), "two bench folders"),
    ],
)
def test_tracks_refused(tmp_path, extra, message):
    args = ("report", str(CAUTIOUS), *extra, "--out", str(tmp_path / "t"))
    p = _drive_il(*args)
    assert p.returncode == 2 and message in p.stderr and len(p.stderr.splitlines()) == 1
    assert not (tmp_path / "t").exists()


def test_tracks_report_never_writes_into_a_bench_folder(tmp_path):
    p = _drive_il("report", str(CAUTIOUS), str(FAST), "--out", str(CAUTIOUS.parent / "bc-dagger"),
                  "--overwrite")  # fmt: skip
    assert p.returncode == 2 and "is a bench folder" in p.stderr
