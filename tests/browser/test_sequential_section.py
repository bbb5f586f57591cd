"""The lot page's sequential section in real headless Chromium, its numbers against the API.

A live ``bearing-screen serve`` of its own (the session's demo server has no sequential lot):
a lot opted in to sequential testing, a simulated rig (``app.simulation.rig``) driving its
bearings to their verdicts over REST, the lot screened (the calls stored), then one more
bearing measured once (its call made for the view). Every row's recordings, verdict and
error probability, the totals and the figure's bars equal ``GET .../results`` (the stored
calls) and ``GET .../bearings/{serial}/next``.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from playwright.sync_api import Browser, Page

from app.core.db import make_engine, make_sessionmaker
from app.simulation import SimulatedLot, make_test_lot
from app.simulation.rig import RestClient, RigRun, play_rig, rig_bearings
from tests.app.lots.helpers import sequential_lot, wait_job
from tests.pg import database_url_for
from tests.servers import LiveServer, start_server, stop_server, tokens_for

pytestmark = pytest.mark.browser

CODE = "SEQ-PAGE"
LATE = "LATE1"
"""The bearing measured after the screening: still being measured, its call made for the view."""


@pytest.fixture(scope="module")
def screened(
    tmp_path_factory: pytest.TempPathFactory, chromium_executable: str
) -> Iterator[tuple[LiveServer, dict[str, str], list[RigRun]]]:
    """The live server, qa's header and the rig's runs of lot SEQ-PAGE (module docstring)."""
    data_dir = tmp_path_factory.mktemp("seq-page") / "data"
    server = start_server(data_dir)
    try:
        engine = make_engine(database_url_for(data_dir))
        headers = tokens_for(make_sessionmaker(engine))  # and alice, who logs in
        engine.dispose()
        lot = make_test_lot(4, 4, 4, 3, repeats=2, seed=5)
        qa, rig = headers["qa"], headers["rig"]
        with httpx.Client(base_url=server.url, timeout=60) as client:
            sequential_lot(client, qa, CODE, lot)
        token = rig["Authorization"].removeprefix("Bearer ")
        runs = play_rig(RestClient(server.url, token), CODE, lot)
        with httpx.Client(base_url=server.url, timeout=60) as client:
            wait_job(client, qa, client.post(f"/api/v1/lots/{CODE}/screen", headers=qa).json())
            _measure_once(client, rig, lot)
        yield server, qa, runs
    finally:
        stop_server(server)


def _measure_once(client: httpx.Client, rig: dict[str, str], lot: SimulatedLot) -> None:
    """Bearing LATE1's first recording (another bearing's, as the rule asks for it)."""
    assert client.post(f"/api/v1/lots/{CODE}/bearings", json={"serial": LATE}, headers=rig)
    step = client.get(f"/api/v1/lots/{CODE}/bearings/{LATE}/next", headers=rig).json()
    source = rig_bearings(lot)[0]
    (rec,) = [
        r
        for r in lot.recordings
        if r.serial == source and r.speed_rpm == step["speed_rpm"] and r.repeat == step["repeat"]
    ]
    r = client.post(
        f"/api/v1/lots/{CODE}/bearings/{LATE}/recordings",
        params={"speed_rpm": rec.speed_rpm, "sample_rate_hz": rec.sample_rate_hz,
                "repeat": rec.repeat},
        content=rec.samples_m_s2.astype("<f4").tobytes(),
        headers=rig | {"Content-Type": "application/octet-stream"},
    )  # fmt: skip
    assert r.status_code == 201, r.text


@pytest.fixture()
def seq_page(browser: Browser, screened: tuple[LiveServer, dict[str, str], list[RigRun]]) -> Iterator[Page]:  # fmt: skip
    """alice logged in on the sequential lot's server (a fresh context)."""
    server = screened[0]
    context = browser.new_context(viewport={"width": 1366, "height": 900})
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(f"{server.url}/login?next=/lots")
    page.fill("#username", "alice")
    page.fill("#password", "correct horse")
    page.click("button[type=submit]")
    page.wait_for_url(f"{server.url}/lots")
    yield page
    context.close()
    assert not errors, f"JavaScript errors on the page: {errors}"


def _api(page: Page, server: LiveServer, path: str) -> Any:
    r = page.request.get(f"{server.url}/api/v1/lots/{CODE}{path}")
    assert r.ok, r.text()
    return r.json()


def test_the_sequential_section_shows_what_the_api_says(
    seq_page: Page, screened: tuple[LiveServer, dict[str, str], list[RigRun]], artifacts: Path
) -> None:
    server, _, runs = screened
    page = seq_page
    page.goto(f"{server.url}/lots/{CODE}")
    section = page.locator("#sequential")
    section.scroll_into_view_if_needed()
    results = _api(page, server, "/results")
    by = {b["serial"]: b for b in results["bearings"]}
    totals = results["summary"]["sequential"]
    rows = page.eval_on_selector_all(
        "#sequential-paths tbody tr",
        """rows => rows.map(r => ({
            serial: r.dataset.serial, source: r.dataset.source,
            recordings: r.cells[2].dataset.value, verdict: r.cells[3].innerText.trim(),
            error: r.cells[4].dataset.value, steps: r.cells[1].innerText}))""",
    )
    assert [r["serial"] for r in rows] == [*(run.serial for run in runs), LATE]
    for row in rows[:-1]:  # the rig's bearings: their stored calls
        b = by[row["serial"]]
        assert row["source"] == "screening"
        assert row["verdict"] == b["verdict"] != "incomplete"
        assert float(row["error"]) == b["error_probability"]
        assert int(row["recordings"]) == b["sequential"]["recordings"]
        nxt = _api(page, server, f"/bearings/{row['serial']}/next")
        assert (nxt["verdict"], nxt["error_probability"]) == (b["verdict"], float(row["error"]))
        assert nxt["recordings_taken"] == int(row["recordings"])
    late = rows[-1]  # recorded after the screening: its call made for this view
    nxt = _api(page, server, f"/bearings/{LATE}/next")
    assert late["source"] == "now" and late["verdict"] == "measuring" and late["error"] == ""
    assert nxt["action"] == "measure" and int(late["recordings"]) == nxt["recordings_taken"] == 1
    assert f"next {nxt['speed_rpm']:g}" in late["steps"]
    # The totals: the rig's bearings done, as the stored screening counts them.
    total = {
        k: page.locator(f"#sequential-saved [data-total={k}]").inner_text()
        for k in ("done", "recordings", "fixed_recordings", "saved")
    }
    assert int(total["done"]) == totals["done"] == len(runs)
    assert int(total["recordings"]) == totals["recordings"] == sum(len(r.steps) for r in runs)
    assert int(total["fixed_recordings"]) == totals["fixed_recordings"]
    assert total["saved"] == f"{round(100 * totals['saved'])} % saved"
    # The figure: a bar per bearing, its height the recordings the row says.
    page.wait_for_function("() => document.querySelector('#fig-sequential')?.data?.length > 0")
    bars = page.evaluate(
        "() => Object.fromEntries(document.querySelector('#fig-sequential').data"
        ".filter(t => t.type === 'bar').flatMap(t => t.x.map((x, i) => [x, t.y[i]])))"
    )
    assert bars == {r["serial"]: int(r["recordings"]) for r in rows}
    section.screenshot(path=str(artifacts / "sequential-section.png"))
