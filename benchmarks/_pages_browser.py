"""bench_pages.py's browser part: the lot page opened by Debian's chromium (Playwright,
``executable_path``; never a downloaded browser) from ``bearing-screen serve`` on the
benchmark's database, timed from the navigation to the figures drawn and to the load event.
"""

from __future__ import annotations

import os
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import TypedDict

import httpx

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
"""As tests/browser/conftest.py launches it."""


def log(msg: str) -> None:
    """Print ``msg`` to stderr, marked as the pages benchmark's."""
    print(f"[bench_pages {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class BrowserTiming(TypedDict):
    """The lot page in chromium: seconds from the navigation, best and median of runs."""

    drawn_best: float
    drawn_median: float
    load_median: float
    rows: int
    runs: int


def browser_render(
    data_dir: Path, code: str, runs: int, user: str, password: str
) -> BrowserTiming | None:
    """The lot page opened by chromium from ``bearing-screen serve`` on this database (None
    without chromium or Playwright): navigation to every figure drawn, and to the load event."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        log("no Playwright: the browser render is not measured")
        return None
    if not Path(CHROMIUM).exists():
        log(f"no {CHROMIUM}: the browser render is not measured")
        return None
    port = _free_port()
    env = {
        **os.environ,
        "BEARING_SCREEN_DATA_DIR": str(data_dir),
        "BEARING_SCREEN_WORKERS": "1",
        "BEARING_SCREEN_DATABASE_URL": "",
        "PYTHONPATH": str(ROOT),
    }
    out = (data_dir / "serve.log").open("wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--host", "127.0.0.1", "--port", str(port),
         "--log-level", "warning"],
        cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT,
    )  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 90
        while True:
            try:
                if httpx.get(f"{url}/healthz", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("the server did not start: see serve.log")
            time.sleep(0.3)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1366, "height": 900})
            page.set_default_timeout(180_000)  # a shared machine can be very slow
            page.set_default_navigation_timeout(180_000)
            page.goto(f"{url}/login?next=/lots")
            page.fill("#username", user)
            page.fill("#password", password)
            page.click("button[type=submit]")
            page.wait_for_url(f"{url}/lots")
            page.goto(f"{url}/lots/{code}")  # the server's first view: not timed here
            drawn, loaded = [], []
            for _ in range(runs):
                t0 = time.perf_counter()
                page.goto(f"{url}/lots/{code}", wait_until="domcontentloaded")
                for fig in ("#fig-box", "#fig-shift", "#fig-feature"):
                    page.locator(f"{fig} .main-svg").first.wait_for(state="attached")
                drawn.append(time.perf_counter() - t0)
                page.wait_for_load_state("load")
                loaded.append(time.perf_counter() - t0)
            rows = page.locator("#bearings-table tbody tr").count()
            browser.close()
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
        out.close()
    return {
        "drawn_best": min(drawn),
        "drawn_median": statistics.median(drawn),
        "load_median": statistics.median(loaded),
        "rows": rows,
        "runs": runs,
    }
