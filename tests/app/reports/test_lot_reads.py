"""What the first view of a screened lot reads, on the run's database (SQLite, or PostgreSQL
with ``--postgres``): the counts of its recordings and the compact view stored with the
screening, counted again once a recording is added; the paged results API against the
lot's whole results, a bearing added since the screening included."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from sqlalchemy import event

from app.core.db import session_scope
from app.lots import reads
from app.lots import service as lots
from app.pages import service as pages
from app.reports.table import lot_view_data
from app.simulation import write_test_lot
from tests.app.lots.helpers import upload_lot
from tests.servers import Service

CODE = "READS-1"


@pytest.fixture(scope="module")
def screened(service: Service, tmp_path_factory: pytest.TempPathFactory) -> Service:
    """Lot READS-1 (2 + 2 references, 4 bearings to screen, 4 speeds x 2 repeats), screened."""
    lot = write_test_lot(
        tmp_path_factory.mktemp("reads") / "lot.zip",
        2, 2, 2, 2, (3700.0, 3800.0, 3900.0, 4000.0), repeats=2, seed=5,
    )  # fmt: skip
    assert upload_lot(service, lot, CODE)["status"] == "done"
    c, qa = service.client, service.headers["qa"]
    r = c.put(f"/api/v1/lots/{CODE}/criterion", json={"source": "references"}, headers=qa)
    assert r.status_code == 202 and service.wait_job(r.json())["status"] == "done"
    r = c.post(f"/api/v1/lots/{CODE}/screen", headers=qa)
    assert r.status_code == 202 and service.wait_job(r.json())["status"] == "done"
    return service


@pytest.fixture
def statements(screened: Service) -> Iterator[list[str]]:
    """The SQL the app's database is sent while the test runs."""
    engine = screened.app.state.engine
    seen: list[str] = []

    def keep(*args: Any) -> None:
        seen.append(args[2])

    event.listen(engine, "before_cursor_execute", keep)
    yield seen
    event.remove(engine, "before_cursor_execute", keep)


def lots_page(service: Service) -> str:
    """The lot page as the qa user sees it."""
    c = service.client
    r = c.post(
        "/login", data={"username": "alice", "password": "correct horse"}, follow_redirects=False
    )
    assert r.status_code == 303, r.text
    page = c.get(f"/lots/{CODE}")
    assert page.status_code == 200, page.text[:300]
    return page.text


def test_the_first_view_reads_what_the_screening_stored(
    screened: Service, statements: list[str]
) -> None:
    with session_scope(screened.factory) as session:
        lot = lots.get_lot(session, CODE)
        head = reads.latest_screening_head(session, lot)
        assert head is not None
        assert head.recordings_json == reads.counted_recordings(session, lot)
        assert head.view_json == lot_view_data(lots.results(session, CODE))
        pages.forget_kept()
        statements.clear()
        stats = reads.recording_stats(session, lot)
        assert not [s for s in statements if "GROUP BY" in s or "DISTINCT" in s]
        assert stats.recordings == 4 * 2 * 8 and stats.speeds_rpm == (3700, 3800, 3900, 4000)
        assert [(g[3], g[4]) for g in stats.groups] == [(64, 8)]
    pages.forget_kept()
    statements.clear()
    page = lots_page(screened)
    assert 'data-matched="8"' in page
    assert not [s for s in statements if "screenings.result_json" in s]  # the view, not the JSON


def test_the_paged_results_are_the_lots_results_and_follow_what_is_added(
    screened: Service,
) -> None:
    c, viewer, qa = screened.client, screened.headers["viewer"], screened.headers["qa"]
    url = f"/api/v1/lots/{CODE}/results/bearings"
    results = c.get(f"/api/v1/lots/{CODE}/results", headers=viewer).json()["bearings"]
    body = c.get(url, params={"size": 10}, headers=viewer).json()
    assert (body["total"], body["matched"], body["pages"]) == (8, 8, 1)
    assert [(b["serial"], b["verdict"], b["ratio"]) for b in body["bearings"]] == [
        (b["serial"], b["verdict"], b["ratio"]) for b in results
    ]
    fails = c.get(url, params={"verdict": "fail", "sort": "ratio"}, headers=viewer).json()
    assert [b["ratio"] for b in fails["bearings"]] == sorted(
        b["ratio"] for b in results if b["verdict"] == "fail"
    )
    # A bearing added since the screening, without recordings: listed, incomplete.
    r = c.post(f"/api/v1/lots/{CODE}/bearings", json={"serial": "NEW-1"}, headers=qa)
    assert r.status_code == 201, r.text
    added = c.get(url, params={"q": "new-1"}, headers=viewer).json()
    assert added["total"] == 9 and [b["verdict"] for b in added["bearings"]] == ["incomplete"]
    assert added["bearings"][0]["note"] == "no recordings"
    # Its first recording: the lot's counts are taken again, with it.
    samples = np.sin(np.linspace(0, 200, 10_000)).astype("<f4").tobytes()
    r = c.post(
        f"/api/v1/lots/{CODE}/bearings/NEW-1/recordings?speed_rpm=3700&sample_rate_hz=10000",
        content=samples,
        headers=screened.headers["rig"] | {"Content-Type": "application/octet-stream"},
    )
    assert r.status_code == 201, r.text
    with session_scope(screened.factory) as session:
        stats = reads.recording_stats(session, lots.get_lot(session, CODE))
        assert stats.recordings == 65 and sum(g[3] for g in stats.groups) == 65
        assert (1, 1) in [(g[3], g[4]) for g in stats.groups]  # the rig's: its own group
    assert "Recordings arrived after the last screening" in lots_page(screened)
