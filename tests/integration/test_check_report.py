"""scripts/check_report.py against a tiny synthetic page (needs Chromium; skipped without it)."""

from __future__ import annotations

import base64
import io
import os
import shutil

import numpy as np
import pytest

CHROMIUM = next(
    (p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None
)


@pytest.fixture(scope="module")
def check_report(load_script):
    return load_script("check_report")


def _png() -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    plt.imsave(buf, np.full((4, 4, 3), 0.5), format="png")
    return base64.b64encode(buf.getvalue()).decode()


def test_missing_report_is_a_check_error(tmp_path, check_report) -> None:
    with pytest.raises(check_report.CheckError, match="no such report"):
        check_report.check_report(tmp_path / "nope.html", "chromium")
    assert check_report.main([str(tmp_path / "nope.html"), "--chromium", "/bin/true"]) == 2


REQUIRE_BROWSER = os.environ.get("DRIVE_IL_REQUIRE_BROWSER") == "1"
"""Set by .ci/run, which installs Chromium: then these checks fail instead of skipping."""


@pytest.mark.skipif(CHROMIUM is None and not REQUIRE_BROWSER, reason="Chromium is not installed")
def test_image_loads_and_missing_video_fails(tmp_path, check_report) -> None:
    page = tmp_path / "report.html"
    page.write_text(
        f"<html><body><img src='data:image/png;base64,{_png()}'>"
        "<video preload='metadata' src='videos/missing.mp4'></video></body></html>"
    )
    res = check_report.check_report(page, CHROMIUM, timeout_s=5)
    assert [i["ok"] for i in res["images"]] == [True]
    assert [v["ok"] for v in res["videos"]] == [False]
    assert res["videos"][0]["error"] == 4  # MEDIA_ERR_SRC_NOT_SUPPORTED: no such file
    assert not res["ok"]
    assert not list(tmp_path.glob(".check-*"))  # the probe copy is removed
