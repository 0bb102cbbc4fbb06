"""The reports as a reader sees them: a lab demo's report and a bench report opened in headless Chromium (Debian's
package: `bash scripts/install_system_deps.sh --browser`), driven over the DevTools protocol on 127.0.0.1. Every
<img> loads, no table is wider than the page, the plots are there, and the screenshot is the window's size and not
blank. Slow: a small demo and a one-trial bench run first (about a minute here)."""

from __future__ import annotations

import base64
import contextlib
import io
import json
import shutil
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from typing import Any

import pytest
from PIL import Image

pytestmark = pytest.mark.slow

WIDTH, HEIGHT = 1280, 2000
SMALL = ["--k", "2", "--k-max", "3"]

# Opens every <details>, waits for every image, and reports what a reader would see wrong.
CHECK = """
(async () => {
  document.querySelectorAll('details').forEach(d => { d.open = true; });
  await new Promise(r => setTimeout(r, 300));
  const imgs = Array.from(document.images);
  await Promise.all(imgs.map(i => i.decode().catch(() => null)));
  const vw = document.documentElement.clientWidth;
  const shown = Array.from(document.querySelectorAll('table')).filter(t => t.getBoundingClientRect().width > 0);
  return {
    images: imgs.length,
    broken: imgs.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.alt || i.src.slice(0, 40)),
    plots: document.querySelectorAll('img.plot').length,
    tables: shown.length,
    overflowing: shown.filter(t => t.scrollWidth > t.clientWidth + 1 || t.getBoundingClientRect().right > vw + 1)
      .map(t => (t.className || 'table') + ' of ' + t.rows.length + ' rows'),
    page_width: document.documentElement.scrollWidth,
    viewport_width: vw,
    flipbooks: document.querySelectorAll('.anim img').length,
  };
})()
"""


def _chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.skip("headless Chromium is not installed: bash scripts/install_system_deps.sh --browser")
    return exe


class Browser:
    """One headless Chromium and its first page, over the DevTools protocol (websockets, from the dev extra)."""

    def __init__(self, exe: str, profile: Path):
        from websockets.sync.client import connect

        self.proc = subprocess.Popen(
            [
                exe,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--no-first-run",
                f"--user-data-dir={profile}",
                "--remote-debugging-port=0",
                f"--window-size={WIDTH},{HEIGHT}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        port_file = profile / "DevToolsActivePort"
        deadline = time.monotonic() + 30
        while not (port_file.is_file() and port_file.read_text().strip()):
            if time.monotonic() > deadline or self.proc.poll() is not None:
                self.close()
                pytest.fail("Chromium did not open its DevTools port within 30 s")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
            page = next(t for t in json.load(r) if t["type"] == "page")
        self._stack = contextlib.ExitStack()
        self.ws = self._stack.enter_context(connect(page["webSocketDebuggerUrl"], max_size=None, open_timeout=10))
        self._id = 0
        self.call("Emulation.setDeviceMetricsOverride", width=WIDTH, height=HEIGHT, deviceScaleFactor=1, mobile=False)

    def call(self, method: str, **params: Any) -> dict:
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv(timeout=120))
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg["result"]

    def evaluate(self, expression: str) -> Any:
        r = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        return r["result"].get("value")

    def open(self, path: Path) -> None:
        self.call("Page.navigate", url=path.resolve().as_uri())
        deadline = time.monotonic() + 120
        while self.evaluate("document.readyState") != "complete":
            assert time.monotonic() < deadline, f"{path} did not finish loading in 120 s"
            time.sleep(0.2)

    def screenshot(self) -> bytes:
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def close(self) -> None:
        if getattr(self, "_stack", None) is not None:
            self._stack.close()
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    b = Browser(_chromium(), tmp_path_factory.mktemp("chromium-profile"))
    yield b
    b.close()


def _simpact(*args: str) -> None:
    r = subprocess.run([sys.executable, "-m", "simpact.cli.main", *args], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]


def _assert_reads_well(browser: Browser, page: Path, out: Path, min_plots: int) -> dict:
    browser.open(page)
    seen = browser.evaluate(CHECK)
    png = browser.screenshot()
    out.write_bytes(png)
    im = Image.open(io.BytesIO(png)).convert("L")
    assert im.size == (WIDTH, HEIGHT), im.size
    lo, hi = im.getextrema()
    assert hi - lo > 100 and len(png) > 30_000, "the screenshot is blank"
    assert seen["images"] > 0 and not seen["broken"], seen["broken"]
    assert not seen["overflowing"] and seen["page_width"] <= seen["viewport_width"], seen
    assert seen["plots"] >= min_plots, seen
    return seen


def test_a_lab_demo_report_loads_every_image_fits_the_page_and_shows_its_plots(browser, tmp_path):
    """A two-sample lab demo's default report: every image (inlined) decodes, the tables fit 1280 px, the object
    tracks, the score and the simulated-against-real plots are there, and the flip-books run."""
    run = tmp_path / "demo"
    _simpact("demo", "non_toppling_push", "--seed", "100", "--out", str(run), *SMALL, "--json")
    _simpact("report", str(run), "--json")
    seen = _assert_reads_well(browser, run / "report.html", tmp_path / "demo.png", min_plots=3)
    assert seen["flipbooks"] >= 3 and seen["tables"] >= 5


def test_a_bench_report_loads_every_plot_and_fits_the_page(browser, tmp_path):
    """A one-trial bench's report.html: its four plots (inlined PNG) decode and its tables fit 1280 px."""
    out = tmp_path / "bench"
    _simpact(
        "bench", "--tasks", "non_toppling_push", "--methods", "simpact:k=2,k_max=3", "--trials", "1",
        "--rollout-workers", "1", "--out", str(out), "--json",
    )  # fmt: skip
    seen = _assert_reads_well(browser, out / "report" / "report.html", tmp_path / "bench.png", min_plots=0)
    assert seen["images"] == 4
