"""Open a benchmark report in headless Chromium and check that every plot and video loads.

    python scripts/check_report.py reports/sample-quick/report.html [--chromium PATH] [--json]

A copy of the page with a small probe script is written next to the report (so relative video
paths resolve) and removed afterwards. The probe waits for every ``<video>`` to load its
metadata (or fail), then records, per image, whether it decoded (``naturalWidth > 0``) and, per
video, its ``readyState``, size, duration and media error code. Chromium prints the final DOM
(``--dump-dom``); the result is read back from it. Exit code 0 when everything loaded, 1 when
something did not, 2 when the check could not run (no Chromium, no such file).

Chromium is not a project dependency: on Debian, ``apt-get install chromium``.
"""

from __future__ import annotations

import argparse
import html
import json
import re
import shutil
import subprocess
import sys
import uuid
from pathlib import Path
from typing import Any

PROBE = """
<script>
(function () {
  let reported = false;
  function report() {
    if (reported) return;
    reported = true;
    const imgs = Array.from(document.images).map(i => ({
      src: i.src.slice(0, 48), ok: i.complete && i.naturalWidth > 0, width: i.naturalWidth}));
    const videos = Array.from(document.querySelectorAll('video')).map(v => ({
      src: v.currentSrc || v.src, ok: v.readyState >= 1 && !v.error, ready: v.readyState,
      width: v.videoWidth, height: v.videoHeight, duration: v.duration,
      error: v.error ? v.error.code : null}));
    const pre = document.createElement('pre');
    pre.id = 'drive-il-check';
    pre.textContent = JSON.stringify({images: imgs, videos: videos});
    document.body.appendChild(pre);
  }
  window.addEventListener('load', function () {
    const waits = Array.from(document.querySelectorAll('video')).map(v =>
      v.readyState >= 1 || v.error ? Promise.resolve() : new Promise(r => {
        v.addEventListener('loadedmetadata', r); v.addEventListener('error', r, true);
        const s = v.querySelector('source'); if (s) s.addEventListener('error', r);
      }));
    Promise.all(waits).then(report);
    setTimeout(report, %(timeout_ms)d);
  });
})();
</script>
"""

RESULT = re.compile(r'<pre id="drive-il-check">(.*?)</pre>', re.S)


class CheckError(Exception):
    """The check could not run."""


def find_chromium(explicit: str | None) -> str:
    for cand in ([explicit] if explicit else []) + [
        "chromium",
        "chromium-browser",
        "google-chrome",
        "google-chrome-stable",
    ]:
        path = shutil.which(cand) if cand else None
        if path:
            return path
    raise CheckError("no Chromium found (install it, e.g. apt-get install chromium, or --chromium)")


def check_report(report: Path, chromium: str, timeout_s: float = 20.0) -> dict[str, Any]:
    """Load ``report`` in headless Chromium; the per-image and per-video results."""
    if not report.is_file():
        raise CheckError(f"no such report: {report}")
    text = report.read_text(encoding="utf-8")
    probe = PROBE % {"timeout_ms": int(timeout_s * 1000 * 0.8)}
    page = text.replace("</body>", probe + "</body>") if "</body>" in text else text + probe
    copy = report.with_name(f".check-{uuid.uuid4().hex[:8]}-{report.name}")
    copy.write_text(page, encoding="utf-8")
    try:
        proc = subprocess.run(
            [
                chromium,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--allow-file-access-from-files",
                "--autoplay-policy=no-user-gesture-required",
                f"--virtual-time-budget={int(timeout_s * 1000)}",
                "--dump-dom",
                copy.resolve().as_uri(),
            ],
            capture_output=True,
            text=True,
            timeout=timeout_s + 60,
        )
    except subprocess.TimeoutExpired:
        raise CheckError(f"Chromium did not finish within {timeout_s + 60:.0f} s") from None
    finally:
        copy.unlink(missing_ok=True)
    m = RESULT.search(proc.stdout)
    if not m:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise CheckError(f"the probe did not report (Chromium exit {proc.returncode}: {tail})")
    res = json.loads(html.unescape(m.group(1)))
    version = subprocess.run([chromium, "--version"], capture_output=True, text=True).stdout
    res["chromium"] = version.strip()
    res["report"] = str(report)
    res["ok"] = all(x["ok"] for x in res["images"] + res["videos"])
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("report", type=Path, help="report.html to open")
    ap.add_argument("--chromium", default=None, help="Chromium executable")
    ap.add_argument("--timeout", type=float, default=20.0, help="seconds to wait for media")
    ap.add_argument("--json", action="store_true", help="print the full result as JSON")
    args = ap.parse_args(argv)
    try:
        res = check_report(args.report, find_chromium(args.chromium), args.timeout)
    except CheckError as e:
        print(f"check_report: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(res, indent=1))
    imgs, vids = res["images"], res["videos"]
    n_img, n_vid = sum(x["ok"] for x in imgs), sum(x["ok"] for x in vids)
    print(
        f"{res['report']}: {n_img}/{len(imgs)} images and {n_vid}/{len(vids)} videos loaded "
        f"({res['chromium']})"
    )
    for v in vids:
        if not v["ok"]:
            print(f"  video failed: {v['src']} (readyState {v['ready']}, error {v['error']})")
    for i in imgs:
        if not i["ok"]:
            print(f"  image failed: {i['src']}...")
    return 0 if res["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
