"""Browser tests: Debian's chromium driven by Playwright against a live uvicorn of the app.

The server runs in a subprocess on a free 127.0.0.1 port with a demo-like lot in a
temporary data directory (built by ``app.simulation.demo.set_up_demo``, the code of
``bearing-screen demo``). Screenshots go to ``$BEARING_SCREEN_ARTIFACTS``
(default ``./test-artifacts``).

Without chromium these tests fail in CI (``CI=true``) and are skipped elsewhere,
with the reason in pytest's summary.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from playwright.sync_api import Browser, Page, sync_playwright

from app.simulation.demo import DemoSetup, prepare_data_dir, set_up_demo
from tests.browser.helpers import LiveServer

ROOT = Path(__file__).resolve().parents[2]
PASSWORD = "browser-test-pw"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]


def chromium_path() -> str | None:
    """Debian's chromium, if installed."""
    found = shutil.which("chromium")
    if found:
        return found
    return "/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None


@pytest.fixture(scope="session")
def chromium_executable() -> str:
    path = chromium_path()
    if path is None:
        reason = (
            "Debian's chromium is not installed (apt-get install chromium); "
            "the browser tests need it"
        )
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI: {reason}")
        print(f"\nskipping browser tests: {reason}", file=sys.stderr)
        pytest.skip(reason)
    return path


@pytest.fixture(scope="session")
def artifacts() -> Path:
    path = Path(os.environ.get("BEARING_SCREEN_ARTIFACTS", "test-artifacts")).resolve()
    path.mkdir(parents=True, exist_ok=True)
    return path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="session")
def live_server(
    tmp_path_factory: pytest.TempPathFactory, chromium_executable: str
) -> Iterator[LiveServer]:
    data_dir = prepare_data_dir(tmp_path_factory.mktemp("browser") / "data")
    setup = set_up_demo(
        data_dir,
        n_unknown=6,
        n_references=3,
        repeats=2,
        speeds_rpm=(3700.0, 3800.0, 3900.0, 4000.0, 4100.0),
        seed=7,
        workers=2,
        queue_background_jobs=False,
        password=PASSWORD,
        verbose=False,
    )
    port = _free_port()
    log = data_dir / "server.log"
    env = {
        **os.environ,
        "BEARING_SCREEN_DATA_DIR": str(data_dir),
        "BEARING_SCREEN_WORKERS": "1",
        "BEARING_SCREEN_DATABASE_URL": "",
    }
    with log.open("wb") as out:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "app.cli",
                "serve",
                "--host",
                "127.0.0.1",
                "--port",
                str(port),
                "--log-level",
                "warning",
            ],
            cwd=ROOT,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(f"{url}/healthz", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the server did not start:\n{log.read_text()}")
            time.sleep(0.2)
        serials = [b["serial"] for b in _results(url, setup)["bearings"]]
        yield LiveServer(
            url=url,
            data_dir=data_dir,
            lot_code=setup.lot_code,
            n_bearings=len(serials),
            serials=serials,
            username=setup.username,
            password=PASSWORD,
            log=log,
        )
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()


def _results(url: str, setup: DemoSetup) -> dict:
    with httpx.Client(base_url=url, timeout=10) as client:
        form = client.get("/login").text  # the form's CSRF token and its cookie
        found = re.search(r'name="csrf_token" value="([^"]+)"', form)
        assert found, f"no CSRF token in the login form: {form[:300]}"
        token = found.group(1)
        r = client.post(
            "/login",
            data={"username": setup.username, "password": PASSWORD, "csrf_token": token},
        )
        assert r.status_code in (200, 303), r.text
        r = client.get(f"/api/v1/lots/{setup.lot_code}/results")
        r.raise_for_status()
        return r.json()


@pytest.fixture(scope="session")
def browser(chromium_executable: str) -> Iterator[Browser]:
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=chromium_executable, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture()
def page(browser: Browser, live_server: LiveServer) -> Iterator[Page]:
    """A logged-in page (a fresh context per test)."""
    context = browser.new_context(viewport={"width": 1366, "height": 900}, accept_downloads=True)
    pg = context.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    # A script, style or frame the Content-Security-Policy blocked (app.core.headers).
    pg.on(
        "console",
        lambda msg: errors.append(msg.text) if "Content Security Policy" in msg.text else None,
    )
    pg.goto(f"{live_server.url}/login?next=/lots")
    pg.fill("#username", live_server.username)
    pg.fill("#password", live_server.password)
    pg.click("button[type=submit]")
    pg.wait_for_url(f"{live_server.url}/lots")
    yield pg
    context.close()
    assert not errors, f"JavaScript errors on the page: {errors}"
