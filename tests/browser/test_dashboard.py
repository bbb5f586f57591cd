"""The dashboard in real headless Chromium: login, lots, lot figures and table, bearing,
uploads with progress and errors, and the report opened offline."""

from __future__ import annotations

import dataclasses
import re
import zipfile
from pathlib import Path

import pytest
from playwright.sync_api import Browser, Page, Route

import app.simulation as lotsim
from engine.design import design_from_json
from engine.dynamics import params_from_json
from tests.browser.helpers import LiveServer

pytestmark = pytest.mark.browser

LOT_FIGURES = ("#fig-box", "#fig-shift", "#fig-feature")


def _figure_traces(page: Page, selector: str) -> int:
    n: int = page.evaluate(
        "(sel) => { const d = document.querySelector(sel); return d && d.data ? d.data.length : 0; }",
        selector,
    )
    return n


def test_login_required_and_lots_page_lists_the_lot(
    page: Page, live_server: LiveServer, artifacts: Path
) -> None:
    # Logged out, a page sends the browser to the login form.
    browser = page.context.browser
    assert browser is not None
    fresh = browser.new_page()
    fresh.goto(f"{live_server.url}/lots/{live_server.lot_code}")
    assert "/login" in fresh.url
    fresh.close()

    page.goto(f"{live_server.url}/lots")
    row = page.locator("#lots-table tbody tr", has_text=live_server.lot_code)
    assert row.count() == 1
    assert re.search(r"\d+\.\d %", row.inner_text())  # a pass rate
    page.fill("input[data-filter-table=lots-table]", "no-such-lot")
    assert page.locator("#lots-table tbody tr:visible").count() == 0
    page.fill("input[data-filter-table=lots-table]", "")
    page.screenshot(path=str(artifacts / "lots.png"), full_page=True)


def test_lot_page_draws_three_figures_and_a_sortable_table(
    page: Page, live_server: LiveServer, artifacts: Path
) -> None:
    page.goto(f"{live_server.url}/lots/{live_server.lot_code}")
    for sel in LOT_FIGURES:
        page.wait_for_function(
            "(sel) => { const d = document.querySelector(sel); return d && d.data && d.data.length > 0; }",
            arg=sel,
        )
        assert _figure_traces(page, sel) > 0
        assert page.locator(f"{sel} .main-svg").count() > 0  # drawn, not only data
    rows = page.locator("#bearings-table tbody tr")
    assert rows.count() == live_server.n_bearings
    serials = [
        s.strip() for s in page.locator("#bearings-table tbody tr td:first-child").all_inner_texts()
    ]
    assert sorted(serials) == sorted(live_server.serials)

    # Sort by R: ascending, blanks (incomplete) last; then descending.
    header = page.locator("#bearings-table thead th:nth-child(3)")
    assert header.inner_text().strip() == "R"
    header.first.click()
    values = page.locator("#bearings-table tbody tr td:nth-child(3)").evaluate_all(
        "cells => cells.map(c => c.dataset.value)"
    )
    numbers = [float(v) for v in values if v]
    assert numbers == sorted(numbers) and len(numbers) >= live_server.n_bearings - 1
    header.first.click()
    values = page.locator("#bearings-table tbody tr td:nth-child(3)").evaluate_all(
        "cells => cells.map(c => c.dataset.value)"
    )
    numbers = [float(v) for v in values if v]
    assert numbers == sorted(numbers, reverse=True)
    page.screenshot(path=str(artifacts / "lot.png"), full_page=True)


def test_bearing_page_shows_recordings_and_spectra(
    page: Page, live_server: LiveServer, artifacts: Path
) -> None:
    page.goto(f"{live_server.url}/lots/{live_server.lot_code}")
    page.locator("#bearings-table tbody tr td:first-child a").first.click()
    page.wait_for_url(re.compile(r"/bearings/"))
    assert page.locator("#recordings-table tbody tr").count() >= 4
    # Every column in view at a laptop's 1366 px: the table does not scroll sideways.
    scroll_w, client_w = page.evaluate(
        "(() => { const s = document.querySelector('#recordings-table').closest('.card');"
        " return [s.scrollWidth, s.clientWidth]; })()"
    )
    assert scroll_w <= client_w, (scroll_w, client_w)
    for sel in ("#fig-rms", "#fig-spectrum", "#fig-envelope"):
        page.wait_for_function(
            "(sel) => { const d = document.querySelector(sel); return d && d.data && d.data.length > 0; }",
            arg=sel,
        )
    # The characteristic frequencies are drawn as traces of the spectra.
    names = page.evaluate(
        "() => document.querySelector('#fig-envelope').data.map(t => t.name || '')"
    )
    for line in ("FTF", "BPFO", "BPFI", "BSF"):
        assert any(n.startswith(line) for n in names), names
    # Choosing another recording shows its spectra.
    page.locator("#recordings-table tbody tr td:first-child a").last.click()
    page.wait_for_url(re.compile(r"recording=\d+"))
    assert page.locator("#recordings-table tr.selected").count() == 1
    page.screenshot(path=str(artifacts / "bearing.png"), full_page=True)


@pytest.fixture(scope="module")
def upload_zip(
    live_server: LiveServer, tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, list[str]]:
    """A small lot zip with two new bearings (simulated by the model)."""
    design = design_from_json(None)
    lot = lotsim.simulate_lot(
        design,
        params_from_json(None, design),
        speeds_rpm=(3800.0, 4000.0),
        n_nominal_refs=0,
        n_under_refs=0,
        n_unknown=2,
        under_share_unknown=0.5,
        repeats=1,
        seed=99,
    )
    renamed = {b.serial: f"UP-{b.serial}" for b in lot.bearings}
    lot = dataclasses.replace(
        lot,
        bearings=[dataclasses.replace(b, serial=renamed[b.serial]) for b in lot.bearings],
        recordings=[dataclasses.replace(r, serial=renamed[r.serial]) for r in lot.recordings],
    )
    path = tmp_path_factory.mktemp("upload") / "new-bearings.zip"
    lotsim.write_lot_zip(lot, path, fmt="csv")
    # One recording that cannot be read: the ingest job refuses it and stores the others.
    with zipfile.ZipFile(path) as zf:
        members = {name: zf.read(name) for name in zf.namelist()}
    manifest = members["manifest.csv"].decode()
    manifest += "UP-BAD,3800,recordings/UP-BAD_3800rpm.csv,25600,m/s^2,1,unknown,\n"
    members["manifest.csv"] = manifest.encode()
    members["recordings/UP-BAD_3800rpm.csv"] = b"acceleration\nhello\nworld\n"
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return path, sorted(renamed.values())


def test_upload_zip_shows_progress_and_lists_new_recordings(
    page: Page, live_server: LiveServer, upload_zip: tuple[Path, list[str]], artifacts: Path
) -> None:
    path, serials = upload_zip
    page.goto(f"{live_server.url}/upload?lot={live_server.lot_code}")
    page.set_input_files("#file-input", str(path))
    assert page.locator("#file-list li", has_text=path.name).count() == 1
    page.click("#upload-btn")
    table = page.locator("#new-recordings-table tbody tr")
    table.first.wait_for(timeout=60_000)
    assert table.count() == 4  # 2 bearings x 2 speeds
    listed = sorted(
        set(page.locator("#new-recordings-table tbody tr td:first-child").all_inner_texts())
    )
    assert listed == serials
    assert page.eval_on_selector("#transfer-bar", "e => e.value") == 1
    assert page.eval_on_selector("#ingest-bar", "e => e.value") == 1
    assert page.locator("#ingest").get_attribute("data-status") == "done"
    assert "4 recordings stored" in page.inner_text("#upload-summary")
    assert "1 refused" in page.inner_text("#upload-summary")
    refused = page.locator("#file-list li", has_text="UP-BAD_3800rpm.csv")
    assert refused.count() == 1
    assert re.search(r"number|numeric", refused.locator(".file-error").inner_text(), re.I)
    page.screenshot(path=str(artifacts / "upload.png"), full_page=True)
    # The new bearing's page lists its recordings.
    page.locator("#new-recordings-table tbody tr td:first-child a").first.click()
    page.wait_for_url(re.compile(r"/bearings/UP-"))
    page.locator("#recordings-table tbody tr").first.wait_for()
    assert page.locator("#recordings-table tbody tr").count() == 2


def test_bad_file_shows_its_error_next_to_it(
    page: Page, live_server: LiveServer, tmp_path: Path, artifacts: Path
) -> None:
    good = tmp_path / "UP-X_3800rpm.csv"
    good.write_text("\n".join(f"{0.01 * ((i * 7919) % 13 - 6):.4f}" for i in range(4096)) + "\n")
    bad = tmp_path / "UP-X_4000rpm.csv"
    bad.write_text("time,acceleration\n0.0,hello\n0.001,world\n")
    page.goto(f"{live_server.url}/upload?lot={live_server.lot_code}")
    page.set_input_files("#file-input", [str(good), str(bad)])
    page.fill("#serial", "UP-X")
    page.fill("#rate", "25600")
    page.click("#upload-btn")
    bad_item = page.locator("#file-list li", has_text=bad.name)
    bad_item.locator(".file-error").wait_for(timeout=30_000)
    page.wait_for_function("() => document.querySelector('#upload-summary').textContent.length > 0")
    message = bad_item.locator(".file-error").inner_text()
    assert message.strip(), "the bad file has no error next to it"
    assert re.search(r"line|number|numeric|column", message, re.I), message
    good_item = page.locator("#file-list li", has_text=good.name)
    assert good_item.locator(".file-error").inner_text().strip() == ""
    assert "stored" in good_item.locator(".file-state").inner_text()
    assert "1 of 2 recordings stored" in page.inner_text("#upload-summary")
    page.screenshot(path=str(artifacts / "upload-error.png"), full_page=True)


def test_report_downloads_and_renders_offline(
    page: Page, browser: Browser, live_server: LiveServer, tmp_path: Path, artifacts: Path
) -> None:
    page.goto(f"{live_server.url}/lots/{live_server.lot_code}")
    with page.expect_download() as info:
        page.click("#report-link")
    report = tmp_path / "report.html"
    info.value.save_as(str(report))
    assert report.stat().st_size > 1_000_000  # plotly.js is inside

    context = browser.new_context()
    requests: list[str] = []

    def refuse(route: Route) -> None:
        requests.append(route.request.url)
        route.abort()

    context.route(re.compile(r"^https?://"), refuse)
    context.set_offline(True)
    offline = context.new_page()
    offline.goto(report.as_uri())
    for name in ("box", "shift", "feature"):
        sel = f"#report-{name}"
        offline.wait_for_function(
            "(sel) => { const d = document.querySelector(sel); return d && d.data && d.data.length > 0; }",
            arg=sel,
            timeout=20_000,
        )
        assert offline.locator(f"{sel} .main-svg").count() > 0
    assert offline.locator(".bearings-table tbody tr").count() == live_server.n_bearings
    assert requests == [], f"the report fetched from the network: {requests}"
    offline.screenshot(path=str(artifacts / "report.png"), full_page=True)
    offline.pdf(path=str(artifacts / "report.pdf"), format="A4", print_background=True)
    context.close()

    with page.expect_download() as info:
        page.click("#csv-link")
    csv_path = tmp_path / "results.csv"
    info.value.save_as(str(csv_path))
    lines = csv_path.read_text().splitlines()
    assert lines[0].startswith("serial,role,") and len(lines) == 1 + live_server.n_bearings


def test_screen_again_follows_the_job(page: Page, live_server: LiveServer) -> None:
    page.goto(f"{live_server.url}/lots/{live_server.lot_code}")
    before = page.inner_text(".crumbs")
    with page.expect_navigation(timeout=60_000):
        page.click("#screen-btn")
    assert before in page.inner_text(".crumbs")
    assert "Last screened" in page.inner_text(".facts")
    # The upload tests added bearings: after screening again the table holds them too.
    assert page.locator("#bearings-table tbody tr").count() >= live_server.n_bearings


def test_new_lot_form_and_empty_lot_page(page: Page, live_server: LiveServer) -> None:
    page.goto(f"{live_server.url}/lots")
    page.fill("#new-lot input[name=code]", "EMPTY-1")
    page.fill("#new-lot input[name=notes]", "made by the browser test")
    with page.expect_navigation():
        page.click("#new-lot button[type=submit]")
    assert page.url.endswith("/lots/EMPTY-1")
    assert "No criterion yet" in page.inner_text("main")
    assert page.locator("#screen-btn").is_disabled()
    # A second lot with the same code: the API's message is shown by the form.
    page.goto(f"{live_server.url}/lots")
    page.fill("#new-lot input[name=code]", "EMPTY-1")
    page.click("#new-lot button[type=submit]")
    error = page.locator("#new-lot .form-error")
    error.wait_for()
    page.wait_for_function(
        "() => document.querySelector('#new-lot .form-error').textContent.length > 0"
    )
    assert "already exists" in error.inner_text()


def test_design_page_runs_a_simulation(
    page: Page, live_server: LiveServer, artifacts: Path
) -> None:
    page.goto(f"{live_server.url}/lots/{live_server.lot_code}")
    page.locator("a[href^='/designs/']").first.click()
    page.wait_for_url(re.compile(r"/designs/\d+"))
    assert "Natural frequency" in page.inner_text("main")  # the demo's impact test
    page.fill("input[name=speeds]", "3700:3900:100")
    with page.expect_navigation(timeout=90_000):
        page.click("form[data-api-form$='/simulate'] button[type=submit]")
    page.wait_for_function(
        "() => { const d = document.querySelector('#fig-sweep'); return d && d.data && d.data.length >= 2; }"
    )
    assert "k_b × 1.5 at" in page.inner_text("#sweep-figure + .caption")
    page.screenshot(path=str(artifacts / "design.png"), full_page=True)
