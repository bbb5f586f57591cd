"""The headline numbers every page shows are the API's per-role summary: the bearings to
screen on the lots list, the lot page's tiles and the report; the references on a line
of their own; the verdict rule with u_R and k where "marginal" shows."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import Page

from tests.browser.helpers import LiveServer, save_report

pytestmark = pytest.mark.browser

VERDICTS = ("pass", "fail", "marginal", "incomplete")


def _api_summary(page: Page, live_server: LiveServer) -> dict[str, Any]:
    r = page.request.get(f"{live_server.url}/api/v1/lots/{live_server.lot_code}")
    assert r.ok, r.text()
    summary: dict[str, Any] = r.json()["summary"]
    return summary


def _rate(rate: float | None) -> str:
    return "–" if rate is None else f"{100 * rate:.1f} %"


def test_the_api_summary_splits_the_roles(page: Page, live_server: LiveServer) -> None:
    summary = _api_summary(page, live_server)
    to_screen, refs = summary["to_screen"], summary["references"]
    results = page.request.get(f"{live_server.url}/api/v1/lots/{live_server.lot_code}/results")
    bearings = results.json()["bearings"]
    mine = [b for b in bearings if b["role"] == "unknown"]
    theirs = [b for b in bearings if b["role"] == "reference"]
    assert to_screen["n"] == len(mine) and refs["n"] == len(theirs) and theirs
    for v in VERDICTS:
        assert to_screen["counts"][v] == sum(b["verdict"] == v for b in mine)
    decided = [b for b in mine if b["verdict"] != "incomplete"]
    assert to_screen["pass_rate"] == pytest.approx(
        sum(b["verdict"] == "pass" for b in mine) / len(decided)
    )
    agree = [
        (b["verdict"] == "pass") == (b["grease_fraction"] >= 1)
        for b in theirs
        if b["verdict"] in ("pass", "fail")
    ]
    assert (refs["agree"], refs["decided"]) == (sum(agree), len(agree))
    # The old fields keep their meaning: every bearing, references included.
    assert summary["n_bearings"] == len(bearings)


def test_lots_page_shows_the_bearings_to_screen(
    page: Page, live_server: LiveServer, artifacts: Path
) -> None:
    summary = _api_summary(page, live_server)
    to_screen, refs = summary["to_screen"], summary["references"]
    page.goto(f"{live_server.url}/lots")
    row = page.locator("#lots-table tbody tr", has_text=live_server.lot_code)
    cells = row.locator("td").all_inner_texts()
    shown = [int(cells[i]) for i in range(3, 7)]
    assert shown == [to_screen["counts"][v] for v in VERDICTS]
    assert _rate(to_screen["pass_rate"]) in cells[7]
    assert f"of {to_screen['n']} to screen" in cells[7]
    assert f"{refs['agree']}/{refs['decided']} agree" in cells[8]
    page.screenshot(path=str(artifacts / "lots-headline.png"), full_page=True)


def test_lot_page_tiles_and_rule(page: Page, live_server: LiveServer, artifacts: Path) -> None:
    summary = _api_summary(page, live_server)
    to_screen, refs = summary["to_screen"], summary["references"]
    page.goto(f"{live_server.url}/lots/{live_server.lot_code}")

    def tile(key: str) -> str:
        return page.locator(f"#summary-cards [data-stat={key}] .n").inner_text()

    assert tile("pass_rate") == _rate(to_screen["pass_rate"])
    for v in VERDICTS:
        assert int(tile(v)) == to_screen["counts"][v]
    assert int(tile("n")) == to_screen["n"]
    line = page.locator("#references-line").inner_text()
    assert f"references agree with their grease: {refs['agree']}/{refs['decided']}" in line
    # The rule says the uncertainty and k, and links to the explanation.
    rule = page.locator("#lot-rule").inner_text()
    assert "u_R" in rule and "k = 2" in rule and "marginal" in rule
    page.locator("#lot-rule a[href='#verdict-rule']").click()
    assert "u_R = R sqrt(u_ref^2 + u_fault^2)" in page.locator("#verdict-rule").inner_text()
    page.locator("#summary-cards").screenshot(path=str(artifacts / "lot-tiles.png"))


def test_report_headline_is_the_bearings_to_screen(
    page: Page, live_server: LiveServer, tmp_path: Path
) -> None:
    summary = _api_summary(page, live_server)
    to_screen, refs = summary["to_screen"], summary["references"]
    page.goto(save_report(page, live_server, tmp_path / "report.html").as_uri())
    assert page.locator("#report-rate .rate-value").inner_text() == _rate(to_screen["pass_rate"])
    for v in VERDICTS:
        n = page.locator(f"#report-counts [data-stat={v}] .n").inner_text()
        assert int(n) == to_screen["counts"][v]
    assert int(page.locator("#report-counts [data-stat=n] .n").inner_text()) == to_screen["n"]
    text = page.locator("#report-references").inner_text()
    assert re.search(rf"agree with their grease: {refs['agree']}/{refs['decided']}\b", text)
    assert "k = 2" in page.locator("#summary").inner_text()
