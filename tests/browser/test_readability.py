"""Pages a first-day user can read: the spectrum opens where the markers' harmonics are,
no recording hides in a scroll box, serials do not wrap, "to screen" where the API says
"unknown", the verdict rule on the bearing page, and a refused upload leaves no bearing
while a bearing without recordings is listed as incomplete, "no recordings"."""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from playwright.sync_api import APIResponse, Page

from tests.browser.helpers import LiveServer, save_report

pytestmark = pytest.mark.browser


def _wait_figure(page: Page, sel: str) -> None:
    page.wait_for_function(
        "(sel) => { const d = document.querySelector(sel); return d && d._fullLayout; }",
        arg=sel,
        timeout=20_000,
    )


def _api(page: Page, live_server: LiveServer, method: str, path: str, **kw: Any) -> APIResponse:
    """A call of the REST API with the page's session (writes carry the CSRF header)."""
    csrf = page.request.get(f"{live_server.url}/api/v1/auth/me").json()["csrf_token"]
    return page.request.fetch(
        f"{live_server.url}/api/v1{path}", method=method, headers={"X-CSRF-Token": csrf}, **kw
    )


def test_spectrum_opens_on_the_markers_harmonics(
    page: Page, live_server: LiveServer, artifacts: Path
) -> None:
    serial = live_server.serials[0]
    page.goto(f"{live_server.url}/lots/{live_server.lot_code}/bearings/{serial}")
    _wait_figure(page, "#fig-spectrum")
    bpfi_text = re.search(r"BPFI ([\d.]+) Hz", page.inner_text("#spectra"))
    assert bpfi_text is not None, "the spectra name BPFI"
    bpfi = float(bpfi_text.group(1))
    x_range = page.evaluate("() => document.querySelector('#fig-spectrum')._fullLayout.xaxis.range")
    assert x_range[0] == pytest.approx(0.0, abs=1e-6)
    assert x_range[1] == pytest.approx(10 * bpfi, rel=0.02)
    # Harmonics of every marker are drawn inside the opening range (BPFI's up to 10x).
    marks = page.evaluate(
        "() => document.querySelector('#fig-spectrum').data.slice(1)"
        ".map(t => [t.name, t.x.filter(v => v !== null)])"
    )
    by_name = {name.split()[0]: xs for name, xs in marks}
    for line in ("FTF", "BPFO", "BPFI", "BSF"):
        assert len(set(by_name[line])) >= 2, (line, by_name[line])
        assert max(by_name[line]) <= x_range[1] + 1e-6
    assert len(set(by_name["BPFI"])) == 10
    page.locator("#fig-spectrum").screenshot(path=str(artifacts / "spectrum-zoomed.png"))
    # The full range is one click away.
    page.locator("#fig-spectrum .updatemenu-button", has_text="full range").click()
    page.wait_for_function(
        "(lim) => document.querySelector('#fig-spectrum')._fullLayout.xaxis.range[1] > lim",
        arg=20 * bpfi,
    )
    full = page.evaluate("() => document.querySelector('#fig-spectrum')._fullLayout.xaxis.range")
    last = page.evaluate("() => document.querySelector('#fig-spectrum').data[0].x.slice(-1)[0]")
    assert full[1] == pytest.approx(last, rel=0.01)


def test_no_recording_hides_and_roles_read_to_screen(page: Page, live_server: LiveServer) -> None:
    results = page.request.get(f"{live_server.url}/api/v1/lots/{live_server.lot_code}/results")
    unknown = next(b for b in results.json()["bearings"] if b["role"] == "unknown")
    page.goto(f"{live_server.url}/lots/{live_server.lot_code}/bearings/{unknown['serial']}")
    rows = page.locator("#recordings-table tbody tr")
    assert rows.count() == sum(unknown["repeats_by_speed_rpm"].values())
    clipped = page.evaluate(
        """() => { let e = document.querySelector('#recordings-table').parentElement;
          for (; e; e = e.parentElement) { const s = getComputedStyle(e);
            if (['auto', 'scroll', 'hidden'].includes(s.overflowY) && e.scrollHeight > e.clientHeight + 1)
              return e.className || e.tagName; }
          return null; }"""
    )
    assert clipped is None, f"the recordings table scrolls inside {clipped}"
    assert "bearing to screen" in page.inner_text(".page-head")
    assert "unknown" not in page.inner_text(".page-head")
    # The bearing page's tiles say the rule with u_R and k and link to the explanation.
    rule = page.locator("#bearing-rule")
    assert "u_R" in rule.inner_text() and "k = 2" in rule.inner_text()
    rule.locator("a").click()
    page.wait_for_url(re.compile(r"#verdict-rule$"))
    assert page.locator("#verdict-rule").is_visible()


def test_lot_table_serials_do_not_wrap_and_say_to_screen(
    page: Page, live_server: LiveServer, tmp_path: Path
) -> None:
    page.set_viewport_size({"width": 1024, "height": 800})
    page.goto(f"{live_server.url}/lots/{live_server.lot_code}")
    lines = page.evaluate(
        """() => [...document.querySelectorAll('#bearings-table tbody td.serial a')]
            .map(a => a.getClientRects().length)"""
    )
    assert lines and set(lines) == {1}, lines
    roles = page.locator("#bearings-table tbody tr td:nth-child(2)").all_inner_texts()
    assert any(r.startswith("to screen") for r in roles)
    assert not any("unknown" in r for r in roles)
    page.goto(save_report(page, live_server, tmp_path / "report.html").as_uri())
    report_roles = page.locator(".bearings-table tbody tr td:nth-child(2)").all_inner_texts()
    assert any(r.startswith("to screen") for r in report_roles)
    assert not any("unknown" in r for r in report_roles)


def _nan_csv(path: Path) -> Path:
    x = np.random.default_rng(3).normal(size=4096)
    x[100] = np.nan
    path.write_text("\n".join("nan" if np.isnan(v) else f"{v:.5f}" for v in x) + "\n")
    return path


def test_a_refused_upload_leaves_no_bearing(
    page: Page, live_server: LiveServer, tmp_path: Path
) -> None:
    code = live_server.lot_code
    before = page.request.get(f"{live_server.url}/api/v1/lots/{code}").json()["bearings"]
    bad = _nan_csv(tmp_path / "B0900_3800rpm.csv")
    page.goto(f"{live_server.url}/upload?lot={code}")
    page.set_input_files("#file-input", str(bad))
    page.fill("#serial", "B0900")
    page.fill("#speed", "3800")
    page.fill("#rate", "25600")
    page.click("#upload-btn")
    page.wait_for_function("() => document.querySelector('#upload-summary').textContent.length > 0")
    item = page.locator("#file-list li", has_text=bad.name)
    assert "refused" in item.locator(".file-state").inner_text()
    assert "0 of 1 recordings stored" in page.inner_text("#upload-summary")
    assert page.request.get(f"{live_server.url}/api/v1/lots/{code}/bearings/B0900").status == 404
    assert page.request.get(f"{live_server.url}/api/v1/lots/{code}").json()["bearings"] == before
    page.goto(f"{live_server.url}/lots/{code}")
    assert page.locator("#bearings-table tbody tr", has_text="B0900").count() == 0


def test_a_bearing_without_recordings_is_listed_incomplete(
    page: Page, live_server: LiveServer
) -> None:
    code = "NOREC-1"
    assert _api(page, live_server, "POST", "/lots", data={"code": code}).status == 201
    rng = np.random.default_rng(5)
    for speed in (3800, 4000):
        r = _api(
            page,
            live_server,
            "POST",
            f"/lots/{code}/bearings/A1/recordings?speed_rpm={speed}&sample_rate_hz=25600"
            "&bearing_role=unknown",
            data=rng.normal(size=8192).astype("<f4").tobytes(),
        )
        assert r.status == 201, r.text()
    body = {"reference_speed_rpm": 3800, "fault_speed_rpm": 4000}
    assert _api(page, live_server, "PUT", f"/lots/{code}/criterion", data=body).ok
    _screen(page, live_server, code)
    # E1 comes after the screening, with no recording: the lot table lists it all the same.
    assert _api(page, live_server, "POST", f"/lots/{code}/bearings", data={"serial": "E1"}).ok
    for where in (f"/lots/{code}", f"/lots/{code}/bearings/E1"):
        page.goto(f"{live_server.url}{where}")
        text = page.inner_text("main")
        assert "incomplete" in text and "no recordings" in text, where
    page.goto(f"{live_server.url}/lots/{code}")
    row = page.locator("#bearings-table tbody tr", has_text="E1").inner_text()
    assert "incomplete" in row and "no recordings" in row, row
    # Screened again, the screening itself lists and counts it.
    _screen(page, live_server, code)
    results = page.request.get(f"{live_server.url}/api/v1/lots/{code}/results").json()
    e1 = next(b for b in results["bearings"] if b["serial"] == "E1")
    assert (e1["verdict"], e1["note"]) == ("incomplete", "no recordings")
    lot = page.request.get(f"{live_server.url}/api/v1/lots/{code}").json()
    assert lot["bearings"] == lot["summary"]["to_screen"]["n"] == 2
    assert lot["summary"]["to_screen"]["counts"]["incomplete"] == 1


def _screen(page: Page, live_server: LiveServer, code: str) -> None:
    job = _api(page, live_server, "POST", f"/lots/{code}/screen").json()
    deadline = time.monotonic() + 60
    while True:
        status = page.request.get(f"{live_server.url}/api/v1/jobs/{job['id']}").json()["status"]
        if status in ("done", "failed"):
            break
        assert time.monotonic() < deadline, status
        time.sleep(0.2)
    assert status == "done"
