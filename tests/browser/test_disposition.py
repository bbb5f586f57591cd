"""The lot page's disposition in real headless Chromium: plan form, OC curve, decision.

On the demo lot: the disposition card shows the plan and the decision the verdicts give;
setting an ISO 2859-1 sampling plan through the page's form draws the OC curve with the
lot's observed fraction marked, and every number (n, Ac, Re, the counts, the curve's
points) equals ``GET /api/v1/lots/{code}/disposition``; recording the decision stores it
with who decided.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import Browser, Page

from tests.browser.helpers import LiveServer

pytestmark = pytest.mark.browser


def _api(page: Page, live_server: LiveServer) -> dict[str, Any]:
    r = page.request.get(f"{live_server.url}/api/v1/lots/{live_server.lot_code}/disposition")
    assert r.ok, r.text()
    view: dict[str, Any] = r.json()
    return view


def _trace(page: Page, name_start: str) -> dict[str, Any] | None:
    trace: dict[str, Any] | None = page.evaluate(
        "(start) => { const d = document.querySelector('#fig-oc');"
        " const t = d && d.data ? d.data.find(t => t.name.startsWith(start)) : null;"
        " return t ? {x: t.x, y: t.y} : null; }",
        name_start,
    )
    return trace


def test_lot_page_shows_the_disposition_and_the_oc_curve(
    page: Page, live_server: LiveServer, artifacts: Path
) -> None:
    url = f"{live_server.url}/lots/{live_server.lot_code}"
    page.goto(url)
    card = page.locator("#disposition")
    api = _api(page, live_server)
    assert page.locator("#disposition-decision").inner_text() == api["proposed"]
    assert "100 % screening" in card.inner_text() and api["plan"]["mode"] == "100%"
    assert "pending (retest)" in page.locator("#disposition-marginal").inner_text()

    # An ISO 2859-1 plan through the page's form: lot of 6 at level III is B (n 3); AQL 15: Ac 1.
    page.click("#plan-form summary")
    page.select_option("#plan-form select[name=mode]", "sampling")
    page.fill("#plan-form input[name=lot_size]", "6")
    page.select_option("#plan-form select[name=level]", "III")
    page.select_option("#plan-form select[name=aql]", "15.0")
    with page.expect_navigation():
        page.click("#plan-form button[type=submit]")
    page.wait_for_function(
        "() => { const d = document.querySelector('#fig-oc');"
        " return d && d.data && d.data.length > 0 && d.querySelector('.main-svg'); }"
    )
    api = _api(page, live_server)
    plan = api["plan"]
    assert (plan["mode"], plan["code_letter"], plan["sample_size"]) == ("sampling", "B", 3)
    assert (plan["accept"], plan["reject"]) == (1, 2) and plan["stored"]
    for key, value in (("n", plan["sample_size"]), ("ac", plan["accept"]), ("re", plan["reject"])):
        assert page.locator(f"[data-plan={key}]").inner_text() == str(value)
    for key, value in api["counts"].items():
        assert page.locator(f"[data-count={key}]").inner_text() == str(value)
    assert page.locator("#disposition-decision").inner_text() == api["proposed"]

    oc = api["oc_curve"]
    curve = _trace(page, "OC curve")
    assert curve is not None
    assert curve["x"] == pytest.approx([100 * p for p in oc["fraction_nonconforming"]])
    assert curve["y"] == pytest.approx(oc["probability_of_acceptance"])
    assert oc["observed_fraction"] is not None  # the demo lot is screened
    marked = _trace(page, "this lot")
    assert marked is not None
    assert marked["x"] == pytest.approx([100 * oc["observed_fraction"]])
    assert marked["y"] == pytest.approx([oc["observed_probability"]])
    page.screenshot(path=str(artifacts / "lot-disposition.png"), full_page=True)

    with page.expect_navigation():
        page.click("#decide-btn")
    page.wait_for_selector("#disposition-decision")
    api = _api(page, live_server)
    stored = api["disposition"]
    assert stored is not None and stored["plan_id"] == plan["id"]
    assert page.locator("#disposition-decision").inner_text() == stored["decision"]
    assert page.locator("#head-disposition").inner_text() == stored["decision"]  # in the head
    assert f"Decided by {stored['decided_by']}" in card.inner_text()
    assert f"plan #{plan['id']}" in card.inner_text()


def test_lot_report_opens_with_the_disposition_offline(
    page: Page, browser: Browser, live_server: LiveServer, artifacts: Path
) -> None:
    api = _api(page, live_server)
    r = page.request.get(f"{live_server.url}/api/v1/lots/{live_server.lot_code}/report")
    assert r.ok
    html = r.text()
    assert "<script src=" not in html and "size: A4" in html  # one file, printed on A4
    assert html.index('id="disposition"') < html.index('id="summary"')  # it opens the report
    path = artifacts / "lot-report.html"
    path.write_text(html, encoding="utf-8")

    context = browser.new_context(viewport={"width": 1000, "height": 900}, offline=True)
    offline = context.new_page()
    errors: list[str] = []
    offline.on("pageerror", lambda exc: errors.append(str(exc)))
    offline.goto(path.as_uri())
    decision = (api["disposition"] or {}).get("decision") or api["proposed"]
    assert offline.locator("#disposition-decision").inner_text() == decision
    plan = api["plan"]
    if plan["mode"] == "sampling":  # the first test set an ISO 2859-1 plan
        text = offline.locator("#disposition-plan").inner_text()
        assert f"{plan['code_letter']} · {plan['sample_size']} · {plan['accept']} · " in text
        offline.wait_for_function(
            "() => { const d = document.querySelector('#report-oc');"
            " return d && d.data && d.data.length > 0 && d.querySelector('.main-svg'); }"
        )
        y = offline.evaluate("() => document.querySelector('#report-oc').data[0].y")
        assert y == pytest.approx(api["oc_curve"]["probability_of_acceptance"])
    offline.screenshot(path=str(artifacts / "lot-report.png"), full_page=False)
    context.close()
    assert not errors, errors
