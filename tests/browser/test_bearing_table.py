"""The lot page's bearing table a page at a time, in Chromium: what it counts and the
verdicts it shows are the API's (``GET /api/v1/lots/{code}/results``), filtered by verdict,
searched by serial, sorted over the whole lot and paged."""

from __future__ import annotations

import re
from collections import Counter
from typing import Any

import pytest
from playwright.sync_api import Page

from tests.browser.helpers import LiveServer

pytestmark = pytest.mark.browser


def _bearings(page: Page, live_server: LiveServer) -> list[dict[str, Any]]:
    r = page.request.get(f"{live_server.url}/api/v1/lots/{live_server.lot_code}/results")
    assert r.ok, r.text()
    bearings: list[dict[str, Any]] = r.json()["bearings"]
    return bearings


def _shown(page: Page) -> dict[str, str]:
    """serial -> the verdict its row shows."""
    serials = page.locator("#bearings-table tbody td.serial").all_inner_texts()
    verdicts = page.locator("#bearings-table tbody td:nth-child(8) .verdict").all_inner_texts()
    return dict(zip((s.strip() for s in serials), (v.strip() for v in verdicts), strict=True))


def test_filtered_searched_and_paged_table_shows_the_apis_verdicts(
    page: Page, live_server: LiveServer
) -> None:
    page.goto(f"{live_server.url}/lots/{live_server.lot_code}")
    bearings = _bearings(page, live_server)  # after the page: the upload tests add bearings
    api = {b["serial"]: b["verdict"] for b in bearings}
    count = page.locator("#bearings-count")
    assert count.get_attribute("data-matched") == str(len(api))

    # Filter by the commonest verdict with the form's select (it submits on change).
    verdict, n = Counter(api.values()).most_common(1)[0]
    with page.expect_navigation():
        page.select_option("#bearings-query select[name=verdict]", verdict)
    assert f"verdict={verdict}" in page.url
    assert count.get_attribute("data-matched") == str(n)
    assert re.search(
        rf"of {n} matching .*with verdict {verdict} \(of {len(api)}\)", count.inner_text()
    )
    shown = _shown(page)
    assert len(shown) == n and all(api[s] == v == verdict for s, v in shown.items())

    # Search one serial (the filter cleared): one row, the API's verdict.
    serial = sorted(api)[len(api) // 2]
    page.goto(f"{live_server.url}/lots/{live_server.lot_code}")
    page.fill("#bearings-query input[name=q]", serial.lower())
    with page.expect_navigation():
        page.press("#bearings-query input[name=q]", "Enter")
    found = {s: v for s, v in _shown(page).items() if s == serial}
    assert found == {serial: api[serial]}

    # Ten a page (the smallest): the next page goes on, a header sorts the whole lot.
    page.goto(f"{live_server.url}/lots/{live_server.lot_code}?size=10")
    first = _shown(page)
    assert len(first) == min(10, len(api))
    if len(api) > 10:
        with page.expect_navigation():
            page.click("#bearings-pager a[rel=next]")
        second = _shown(page)
        assert len(second) == min(10, len(api) - 10) and not set(first) & set(second)
        assert all(api[s] == v for s, v in second.items())
        with page.expect_navigation():
            page.click("#bearings-table thead th[data-column=ratio] a")
        ratios = sorted(b["ratio"] for b in bearings if b["ratio"] is not None)
        values = page.locator("#bearings-table tbody td:nth-child(3)").evaluate_all(
            "cells => cells.map(c => c.dataset.value)"
        )
        assert [float(v) for v in values if v] == pytest.approx(ratios[:10])


def test_the_paged_results_api_answers_what_the_table_shows(
    page: Page, live_server: LiveServer
) -> None:
    url, code = live_server.url, live_server.lot_code
    page.goto(f"{url}/lots/{code}")
    verdict = Counter(b["verdict"] for b in _bearings(page, live_server)).most_common(1)[0][0]
    for query in (
        "size=10",
        f"verdict={verdict}&size=10",
        "sort=ratio&order=desc&size=10&page=2",
        "q=s&sort=serial&order=desc&size=10",
    ):
        api = page.request.get(f"{url}/api/v1/lots/{code}/results/bearings?{query}")
        if api.status == 422:  # a lot of 10 bearings or fewer has no page 2
            assert "ask for page 1 to 1" in api.json()["detail"]
            continue
        assert api.ok, api.text()
        answer = api.json()
        page.goto(f"{url}/lots/{code}?{query}")
        shown = list(_shown(page).items())
        assert shown == [(b["serial"], b["verdict"]) for b in answer["bearings"]], query
        matched = page.locator("#bearings-count").get_attribute("data-matched")
        assert matched == str(answer["matched"]), query
