"""The committed reports are complete: every video and image a report.html links is in the
checkout (a .gitignore rule once kept the sample report's videos out of git)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
REPORTS = sorted((ROOT / "reports").glob("*/report.html"))
LINK = re.compile(r"""(?:src|href)=['"]([^'"#]+)['"]""")


def test_the_sample_report_is_committed() -> None:
    assert ROOT / "reports/sample-quick/report.html" in REPORTS


@pytest.mark.parametrize("report", REPORTS, ids=lambda p: p.parent.name)
def test_every_linked_file_exists(report: Path) -> None:
    links = [u for u in LINK.findall(report.read_text()) if not u.startswith(("data:", "http"))]
    missing = [u for u in links if not (report.parent / u).is_file()]
    assert not missing, f"{report}: missing {missing}"
    videos = [u for u in links if u.endswith((".mp4", ".webm"))]
    assert all((report.parent / u).stat().st_size > 1000 for u in videos)
    assert videos, "a report shows one video per algorithm"
