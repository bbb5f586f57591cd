"""What the browser tests share: the live demo server's description and the lot report
saved through the logged-in page.

A helper module, not a test module: the tests (and tests/browser/conftest.py, whose
``live_server`` fixture makes the server) import it, never each other.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from playwright.sync_api import Page


@dataclass
class LiveServer:
    """The live demo server of the browser tests: where it is, its lot and its login."""

    url: str
    data_dir: Path
    lot_code: str
    n_bearings: int
    serials: list[str]
    username: str
    password: str
    log: Path


def save_report(page: Page, server: LiveServer, path: Path) -> Path:
    """The lot's report (``GET /api/v1/lots/{code}/report``, a download) saved at ``path``,
    fetched with the logged-in page's session; open it with ``page.goto(path.as_uri())``."""
    r = page.request.get(f"{server.url}/api/v1/lots/{server.lot_code}/report")
    assert r.ok, r.text()
    path.write_bytes(r.body())
    return path
