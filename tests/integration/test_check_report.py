"""scripts/check_report.py against a tiny synthetic page (needs Chromium; skipped without it)."""

from __future__ import annotations

import base64
import importlib.util
import io
import shutil
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = next(
    (p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None
)


def _module():
    spec = importlib.util.spec_from_file_location("check_report", ROOT / "scripts/check_report.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _png() -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    plt.imsave(buf, np.full((4, 4, 3), 0.5), format="png")
    return base64.b64encode(buf.getvalue()).decode()


def test_missing_report_is_a_check_error(tmp_path) -> None:
    mod = _module()
    with pytest.raises(mod.CheckError, match="no such report"):
        mod.check_report(tmp_path / "nope.html", "chromium")
    assert mod.main([str(tmp_path / "nope.html"), "--chromium", "/bin/true"]) == 2


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed")
def test_image_loads_and_missing_video_fails(tmp_path) -> None:
    page = tmp_path / "report.html"
    page.write_text(
        f"<html><body><img src='data:image/png;base64,{_png()}'>"
        "<video preload='metadata' src='videos/missing.mp4'></video></body></html>"
    )
    res = _module().check_report(page, CHROMIUM, timeout_s=5)
    assert [i["ok"] for i in res["images"]] == [True]
    assert [v["ok"] for v in res["videos"]] == [False]
    assert res["videos"][0]["error"] == 4  # MEDIA_ERR_SRC_NOT_SUPPORTED: no such file
    assert not res["ok"]
    assert not list(tmp_path.glob(".check-*"))  # the probe copy is removed
