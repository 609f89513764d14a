"""Open a benchmark report in headless Chromium and check it as a reader would see it.

    python scripts/check_report.py reports/sample-quick/report.html [--chromium PATH] [--json] \\
        [--screenshot first-screen.png]

Chromium is driven through its DevTools protocol over a pipe (``--remote-debugging-pipe``: no
network port, no extra package) in real time, in a 1400 x 1000 window. After the page's load
event a probe (:data:`PROBE`) waits for every ``<video>`` to load its metadata (or fail), starts
it (muted ``play()``), lets it play for a second and reads the decoded frame there; it records,
per image, whether it decoded (``naturalWidth > 0``), per video its ``readyState``, size,
duration, media error, the time it played to and the frame's pixel spread, and where the
headline figure and the main table sit on the page (and the table's column count). Console
errors, uncaught exceptions and failed loads are collected from the protocol's events.
``--screenshot PNG`` saves the first screen, which must not be blank.

Exit code 0 when everything loaded and played and nothing errored, 1 when something did not, 2
when the check could not run (no Chromium, no such file). Chromium is not a project
dependency: on Debian, ``apt-get install chromium``.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

WINDOW = (1400, 1000)
BLANK_STD = 2.0
"""A screenshot or video frame whose pixel standard deviation is below this is blank."""

PROBE = """
(async () => {
  const sleep = ms => new Promise(r => setTimeout(r, ms));
  function rect(el) { if (!el) return null; const r = el.getBoundingClientRect();
    return {top: r.top + window.scrollY, bottom: r.bottom + window.scrollY, width: r.width}; }
  function frameStd(v) {
    const c = document.createElement('canvas'); c.width = 64; c.height = 64;
    const g = c.getContext('2d'); g.drawImage(v, 0, 0, 64, 64);
    const d = g.getImageData(0, 0, 64, 64).data; let s = 0, s2 = 0, n = 0;
    for (let i = 0; i < d.length; i += 4) {
      const y = (d[i] + d[i + 1] + d[i + 2]) / 3; s += y; s2 += y * y; n++; }
    return Math.sqrt(Math.max(s2 / n - (s / n) * (s / n), 0));
  }
  async function probeVideo(v) {
    const out = {src: v.currentSrc || v.src, played_to: 0, frame_std: -1, play_error: null};
    const deadline = Date.now() + %(timeout_ms)d;
    while (v.readyState < 1 && !v.error && Date.now() < deadline) await sleep(50);
    if (!v.error && v.readyState >= 1) {
      v.muted = true;
      try { await v.play(); await sleep(1000); v.pause(); }
      catch (e) { out.play_error = String(e); }
      out.played_to = v.currentTime;
      try { out.frame_std = frameStd(v); } catch (e) { out.play_error = String(e); }
    }
    Object.assign(out, {ok: v.readyState >= 1 && !v.error, ready: v.readyState,
      width: v.videoWidth, height: v.videoHeight, duration: v.duration,
      error: v.error ? v.error.code : null});
    out.advanced = out.ok && out.played_to > 0 && out.frame_std > %(blank)s;
    return out;
  }
  const images = Array.from(document.images).map(i => ({
    src: i.src.slice(0, 48), ok: i.complete && i.naturalWidth > 0, width: i.naturalWidth}));
  const videos = [];
  for (const v of document.querySelectorAll('video')) videos.push(await probeVideo(v));
  const table = document.querySelector('table.t');
  const layout = {viewport: [window.innerWidth, window.innerHeight],
    headline: rect(document.querySelector('.hero img')),
    reading: rect(document.getElementById('reading')), table: rect(table),
    table_columns: table ? table.querySelectorAll('thead th').length : null};
  return JSON.stringify({images, videos, layout});
})()
"""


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


class Browser:
    """Headless Chromium on ``--remote-debugging-pipe``: commands go to its fd 3 and answers
    and events come from its fd 4, as NUL-terminated JSON messages."""

    def __init__(self, chromium: str, timeout_s: float) -> None:
        to_child, self._send = os.pipe()
        self._recv, from_child = os.pipe()

        def wire() -> None:  # in the child: its fd 3 reads our commands, fd 4 writes to us
            a, b = os.dup(to_child), os.dup(from_child)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.proc = subprocess.Popen(
            [
                chromium,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--hide-scrollbars",
                "--remote-debugging-pipe",
                "--allow-file-access-from-files",
                "--autoplay-policy=no-user-gesture-required",
                f"--window-size={WINDOW[0]},{WINDOW[1]}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            preexec_fn=wire,
            pass_fds=(3, 4),
        )
        os.close(to_child)
        os.close(from_child)
        self.timeout_s = timeout_s
        self._buf = b""
        self._id = 0
        self.events: list[dict[str, Any]] = []
        self.session: str | None = None

    def _read(self, deadline: float) -> dict[str, Any]:
        while b"\0" not in self._buf:
            if time.monotonic() > deadline:
                raise CheckError(f"Chromium did not answer within {self.timeout_s:.0f} s")
            chunk = os.read(self._recv, 1 << 16)
            if not chunk:
                raise CheckError("Chromium closed the DevTools pipe")
            self._buf += chunk
        msg, self._buf = self._buf.split(b"\0", 1)
        return json.loads(msg)

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        self._id += 1
        msg: dict[str, Any] = {"id": self._id, "method": method, "params": params}
        if self.session and not method.startswith(("Target.", "Browser.")):
            msg["sessionId"] = self.session
        os.write(self._send, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + self.timeout_s
        while True:
            m = self._read(deadline)
            if m.get("id") == self._id:
                if "error" in m:
                    raise CheckError(f"{method}: {m['error'].get('message')}")
                return m.get("result", {})
            self.events.append(m)

    def wait_event(self, method: str) -> None:
        if any(e.get("method") == method for e in self.events):
            return
        deadline = time.monotonic() + self.timeout_s
        while True:
            m = self._read(deadline)
            self.events.append(m)
            if m.get("method") == method:
                return

    def close(self) -> None:
        try:
            self.call("Browser.close")
        except CheckError:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        for fd in (self._send, self._recv):
            try:
                os.close(fd)
            except OSError:
                pass


def _errors(events: list[dict[str, Any]]) -> list[str]:
    out = []
    for e in events:
        p = e.get("params", {})
        if e.get("method") == "Runtime.consoleAPICalled" and p.get("type") == "error":
            out.append(" ".join(str(a.get("value", a.get("description", ""))) for a in p["args"]))
        elif e.get("method") == "Runtime.exceptionThrown":
            out.append(p.get("exceptionDetails", {}).get("text", "exception"))
        elif e.get("method") == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            entry = p["entry"]
            out.append(f"{entry.get('text', '')} {entry.get('url', '')}".strip())
    return out


def _png_std(data: bytes) -> float:
    import cv2
    import numpy as np

    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise CheckError("the screenshot does not decode")
    return float(img.std())


def check_report(
    report: Path, chromium: str, timeout_s: float = 20.0, screenshot: Path | None = None
) -> dict[str, Any]:
    """Load ``report`` in headless Chromium; the per-image and per-video results, the page's
    errors, its layout and (with ``screenshot``) the first screen's pixel spread."""
    if not report.is_file():
        raise CheckError(f"no such report: {report}")
    try:
        browser = Browser(chromium, timeout_s + 30)
    except OSError as e:
        raise CheckError(f"cannot start {chromium}: {e.strerror or e}") from None
    try:
        target = browser.call("Target.createTarget", url="about:blank")["targetId"]
        browser.session = browser.call("Target.attachToTarget", targetId=target, flatten=True)[
            "sessionId"
        ]
        for domain in ("Page", "Runtime", "Log"):
            browser.call(f"{domain}.enable")
        browser.call(
            "Emulation.setDeviceMetricsOverride",
            width=WINDOW[0],
            height=WINDOW[1],
            deviceScaleFactor=1,
            mobile=False,
        )
        browser.call("Page.navigate", url=report.resolve().as_uri())
        browser.wait_event("Page.loadEventFired")
        probe = PROBE % {"timeout_ms": int(timeout_s * 1000), "blank": BLANK_STD}
        value = browser.call(
            "Runtime.evaluate", expression=probe, awaitPromise=True, returnByValue=True
        )
        if "exceptionDetails" in value:
            raise CheckError(f"the probe failed: {value['exceptionDetails'].get('text')}")
        res = json.loads(value["result"]["value"])
        if screenshot is not None:
            browser.call("Runtime.evaluate", expression="window.scrollTo(0, 0)")
            shot = base64.b64decode(browser.call("Page.captureScreenshot", format="png")["data"])
            screenshot.write_bytes(shot)
            res["screenshot"] = str(screenshot)
            res["screenshot_std"] = _png_std(shot)
        version = browser.call("Browser.getVersion")
        res["errors"] = _errors(browser.events)
    finally:
        browser.close()
    res["chromium"] = version.get("product", "")
    res["report"] = str(report)
    res["ok"] = (
        all(x["ok"] for x in res["images"])
        and all(v["advanced"] for v in res["videos"])
        and not res["errors"]
        and res.get("screenshot_std", BLANK_STD + 1) > BLANK_STD
    )
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("report", type=Path, help="report.html to open")
    ap.add_argument("--chromium", default=None, help="Chromium executable")
    ap.add_argument("--timeout", type=float, default=20.0, help="seconds to wait for media")
    ap.add_argument("--json", action="store_true", help="print the full result as JSON")
    ap.add_argument("--screenshot", type=Path, default=None, help="save the first screen here")
    args = ap.parse_args(argv)
    try:
        res = check_report(
            args.report, find_chromium(args.chromium), args.timeout, screenshot=args.screenshot
        )
    except CheckError as e:
        print(f"check_report: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(res, indent=1))
    imgs, vids = res["images"], res["videos"]
    n_img, n_vid = sum(x["ok"] for x in imgs), sum(x["advanced"] for x in vids)
    print(
        f"{res['report']}: {n_img}/{len(imgs)} images decoded, {n_vid}/{len(vids)} videos "
        f"played, {len(res['errors'])} page errors ({res['chromium']})"
    )
    for v in vids:
        if not v["advanced"]:
            print(
                f"  video failed: {v['src']} (readyState {v['ready']}, error {v['error']}, "
                f"played to {v['played_to']:.2f} s, frame std {v['frame_std']:.1f})"
            )
    for i in imgs:
        if not i["ok"]:
            print(f"  image failed: {i['src']}...")
    for e in res["errors"]:
        print(f"  page error: {e}")
    if "screenshot" in res:
        print(f"  first screen: {res['screenshot']} (pixel std {res['screenshot_std']:.1f})")
    return 0 if res["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
