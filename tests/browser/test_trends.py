"""The trends page and the period report in real headless Chromium.

The live server's data is the demo's (``set_up_demo``): the demo lot and the 12 lots
across time the simulator made from its curves (3 suppliers over 3 months, one drifting
out of control). The page must draw its charts with those lots, show the API's numbers,
and the period report must open from a file with no network at all.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import Browser, Page

from tests.browser.helpers import LiveServer

pytestmark = pytest.mark.browser

CHARTS = ("#trend-fraction_failed", "#trend-reference_ratio")


def _wait_drawn(page: Page, selector: str) -> None:
    page.wait_for_function(
        "(sel) => { const d = document.querySelector(sel);"
        " return d && d.data && d.data.length > 0 && d.querySelector('.main-svg'); }",
        arg=selector,
    )


def _trace(page: Page, selector: str, name: str) -> dict[str, Any] | None:
    trace: dict[str, Any] | None = page.evaluate(
        "([sel, name]) => { const t = document.querySelector(sel).data.find(t => t.name === name);"
        " return t ? {x: t.x, y: t.y} : null; }",
        [selector, name],
    )
    return trace


def _api(page: Page, live_server: LiveServer, path: str) -> Any:
    """The JSON of ``GET path`` with the page's session."""
    r = page.request.get(f"{live_server.url}{path}")
    assert r.ok, r.text()
    return r.json()


def test_trends_page_draws_the_charts_with_the_apis_numbers(
    page: Page, live_server: LiveServer, artifacts: Path
) -> None:
    page.goto(f"{live_server.url}/lots")
    page.click("nav a[href='/trends']")
    page.wait_for_url(f"{live_server.url}/trends")
    for sel in CHARTS:
        _wait_drawn(page, sel)
    design_id = page.locator("#trend-design").input_value()
    api = _api(page, live_server, f"/api/v1/trends?design_id={design_id}")
    p_api = api["series"]["fraction_failed"]["points"]
    assert len(p_api) >= 10 and api["lots"] >= 10  # the simulator's lots, screened
    out = [p["lot"] for p in p_api if 1 in p["flags"]]
    assert out, "one lot's fraction failed is beyond the limits"

    drawn = _trace(page, CHARTS[0], "fraction failed")
    assert drawn is not None
    assert drawn["x"] == [p["lot"] for p in p_api]
    assert drawn["y"] == pytest.approx([p["value"] for p in p_api])
    ucl = _trace(page, CHARTS[0], "UCL")
    assert ucl is not None and ucl["y"] == pytest.approx([p["ucl"] for p in p_api])
    beyond = _trace(page, CHARTS[0], "beyond 3σ")
    assert beyond is not None and beyond["x"] == out

    r_api = api["series"]["reference_ratio"]["points"]
    r_drawn = _trace(page, CHARTS[1], "median R of nominal refs")
    assert r_drawn is not None and r_drawn["y"] == pytest.approx([p["value"] for p in r_api])
    assert page.locator("#card-stiffness_factor").count() == (
        1 if "stiffness_factor" in api["series"] else 0
    )

    rows = page.locator("#signals-table tbody tr")
    listed = [(r.get_attribute("data-series"), r.get_attribute("data-lot"),
               r.get_attribute("data-rule")) for r in rows.all()]  # fmt: skip
    expected = [(s["series"], s["lot"], str(s["rule"]) if s["rule"] is not None else "MR")
                for s in api["signals"]]  # fmt: skip
    assert listed == expected and ("fraction_failed", out[0], "1") in listed
    page.screenshot(path=str(artifacts / "trends.png"), full_page=True)


def test_trends_page_per_supplier(page: Page, live_server: LiveServer) -> None:
    page.goto(f"{live_server.url}/trends")
    options = page.locator("#trend-supplier option").all_inner_texts()
    assert len(options) == 4 and options[0] == "all suppliers"  # the demo's 3 suppliers
    supplier = options[3]
    page.select_option("#trend-supplier", label=supplier)
    page.wait_for_url("**supplier=*")
    _wait_drawn(page, CHARTS[0])
    design_id = page.locator("#trend-design").input_value()
    api = page.request.get(
        f"{live_server.url}/api/v1/trends", params={"design_id": design_id, "supplier": supplier}
    ).json()
    drawn = _trace(page, CHARTS[0], "fraction failed")
    assert drawn is not None and len(drawn["x"]) == 4
    assert drawn["x"] == [p["lot"] for p in api["series"]["fraction_failed"]["points"]]


def test_period_report_opens_offline(
    page: Page, live_server: LiveServer, browser: Browser, artifacts: Path
) -> None:
    page.goto(f"{live_server.url}/trends")
    seen: list[str] = []
    page.on("request", lambda req: seen.append(req.url))
    with page.expect_navigation():
        page.click("#period-report")
    assert "/api/v1/reports/period?" in page.url
    page.wait_for_function("document.querySelectorAll('.js-plotly-plot .main-svg').length >= 2")
    away = [u for u in seen if not u.startswith(("http://127.0.0.1:", "data:", "blob:"))]
    assert not away, f"requests left 127.0.0.1: {away}"
    assert page.locator("#count-lots .n").inner_text().strip() != "0"
    html = page.content()
    api_html = page.request.get(page.url).text()
    assert "<script src=" not in api_html and "Plotly.newPlot" in api_html

    # The file alone, in a browser with no network: nothing may be fetched, the charts draw.
    path = artifacts / "period-report.html"
    path.write_text(api_html, encoding="utf-8")
    context = browser.new_context(viewport={"width": 1000, "height": 900}, offline=True)
    requests: list[str] = []
    context.on("request", lambda req: requests.append(req.url))
    offline = context.new_page()
    errors: list[str] = []
    offline.on("pageerror", lambda exc: errors.append(str(exc)))
    offline.goto(path.as_uri())
    offline.wait_for_function("document.querySelectorAll('.js-plotly-plot .main-svg').length >= 2")
    offline.screenshot(path=str(artifacts / "period-report.png"), full_page=True)
    context.close()
    assert requests == [path.as_uri()], f"the report asked for more than itself: {requests}"
    assert not errors, errors
    assert "lots screened" in html

    pdf = page.request.get(page.url + "&format=pdf")
    assert pdf.status == 200 and pdf.headers["content-type"] == "application/pdf"
    assert pdf.body().startswith(b"%PDF")
    (artifacts / "period-report.pdf").write_bytes(pdf.body())


def test_trends_page_shows_each_suppliers_inspection_and_rejected_lots(
    page: Page, live_server: LiveServer, artifacts: Path
) -> None:
    """The demo's lots are decided on sampling plans: the drifting supplier's are rejected
    and its inspection tightened, at the top of /trends, and the lot page says so too."""
    page.goto(f"{live_server.url}/trends")
    rows = page.locator("#inspection-table tbody tr")
    shown = {
        r.get_attribute("data-supplier"): (
            r.get_attribute("data-severity"),
            [a.get_attribute("data-rejected") for a in r.locator("a[data-rejected]").all()],
        )
        for r in rows.all()
    }
    shown.pop("", None)  # lots without a supplier (the disposition tests decide one)
    lots = [x for x in _api(page, live_server, "/api/v1/lots") if x.get("supplier")]
    assert set(shown) == {x["supplier"] for x in lots} and len(shown) == 3
    for supplier, (severity, rejected) in shown.items():
        mine = sorted((x for x in lots if x["supplier"] == supplier), key=lambda x: x["code"][4:])
        views = [_api(page, live_server, f"/api/v1/lots/{x['code']}/disposition") for x in mine]
        decisions = [v["disposition"]["decision"] for v in views]
        assert set(decisions) <= {"accept", "reject"} and len(decisions) == 4
        assert rejected == [
            x["code"] for x, d in zip(mine, decisions, strict=True) if d == "reject"
        ]
        assert views[-1]["switching"]["severity"] == severity
    assert shown["Brightway Ltd"][0] == "tightened" and shown["Brightway Ltd"][1]
    assert rows.first.get_attribute("data-supplier") == "Brightway Ltd"  # the one to look at
    assert {s for s, _r in shown.values()} == {"normal", "tightened"}
    page.locator("#inspection-table a[data-rejected]").last.click()
    page.wait_for_url("**/lots/BRW-*")
    assert page.locator("#head-disposition").inner_text().strip() == "reject"
    assert page.locator("#switching-state").inner_text().startswith("tightened")
    page.screenshot(path=str(artifacts / "trends-rejected-lot.png"), full_page=True)
