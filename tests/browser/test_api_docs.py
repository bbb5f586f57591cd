"""/docs in real Chromium: Swagger UI 5 renders FastAPI's OpenAPI 3.1 document offline."""

from __future__ import annotations

from pathlib import Path

import httpx
import pytest
from playwright.sync_api import Page

from tests.browser.helpers import LiveServer

pytestmark = pytest.mark.browser


def test_docs_lists_the_operations_of_openapi_json(
    page: Page, live_server: LiveServer, artifacts: Path
) -> None:
    spec = httpx.get(f"{live_server.url}/openapi.json", timeout=10).json()
    assert spec["openapi"].startswith("3.1")
    operations = {
        (method.upper(), path)
        for path, item in spec["paths"].items()
        for method in item
        if method in ("get", "post", "put", "patch", "delete")
    }
    outside: list[str] = []
    page.on(
        "request",
        lambda r: outside.append(r.url) if not r.url.startswith(live_server.url) else None,
    )
    page.goto(f"{live_server.url}/docs")
    page.wait_for_selector(".opblock-summary", timeout=20_000)
    assert page.locator("text=Unable to render this definition").count() == 0
    shown = page.evaluate(
        """() => [...document.querySelectorAll('.opblock-summary')].map(s => [
            s.querySelector('.opblock-summary-method').textContent.trim(),
            s.querySelector('.opblock-summary-path').getAttribute('data-path')])"""
    )
    assert {tuple(x) for x in shown} == operations
    assert len(operations) > 20
    assert not [u for u in outside if not u.startswith("data:")], outside  # no CDN
    page.screenshot(path=str(artifacts / "api-docs.png"))
