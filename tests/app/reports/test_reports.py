"""Lot report, results CSV, calibration route and the dashboard pages over HTTP (no browser)."""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event, select

from app.auth.service import create_token
from app.core.db import make_engine, make_sessionmaker, session_scope
from app.core.models import Bearing, Blob, Recording, Screening, utcnow
from app.core.resources import plotly_js_path
from app.core.settings import Settings
from app.lots import reads
from app.lots import service as lots
from app.main import create_app
from app.pages import service as pages
from app.reports import html as report_html
from app.reports.aggregates import group_labels, lot_box_stats
from app.reports.table import build_report_csv, lot_view_data
from app.reports.templating import script_safe, style_safe
from app.reports.wording import VERDICT_ORDER
from app.simulation.demo import DemoSetup, prepare_data_dir, set_up_demo

PASSWORD = "report-test-pw"

Demo = tuple[TestClient, DemoSetup, dict[str, dict[str, str]]]
"""The demo fixture: a client of the app on the demo's data, the demo, a bearer header per role."""


def _result(
    serials_by_verdict: dict[str, int], speeds: tuple[float, ...] = (3700.0, 3800.0, 3900.0)
) -> dict[str, Any]:
    rng = np.random.default_rng(3)
    bearings = []
    for verdict, n in serials_by_verdict.items():
        for i in range(n):
            rms = {f"{s:.0f}": float(rng.uniform(1e-3, 1e-2)) for s in speeds}
            bearings.append(
                {
                    "serial": f"{verdict[:1].upper()}{i}",
                    "role": "unknown",
                    "grease_fraction": None,
                    "ratio": 1.2 if verdict == "pass" else 0.8,
                    "ratio_uncertainty": 0.05,
                    "verdict": verdict,
                    "rms_by_speed_rpm": rms,
                    "repeats_by_speed_rpm": {k: 2 for k in rms},
                    "note": None,
                }
            )
    bearings.append(
        {
            "serial": "REF1",
            "role": "reference",
            "grease_fraction": 1.0,
            "ratio": 3.0,
            "ratio_uncertainty": 0.1,
            "verdict": "pass",
            "rms_by_speed_rpm": {f"{s:.0f}": 1e-3 for s in speeds},
            "repeats_by_speed_rpm": {f"{s:.0f}": 3 for s in speeds},
            "note": None,
        }
    )
    counts = {v: sum(1 for b in bearings if b["verdict"] == v) for v in VERDICT_ORDER}
    return {
        "criterion": {
            "reference_speed_rpm": 3800.0,
            "fault_speed_rpm": 3900.0,
            "threshold": 1.0,
            "source": "manual",
            "description": "s_ref 3800 rpm, s_fault 3900 rpm",
        },
        "bearings": bearings,
        "summary": {"n_bearings": len(bearings), "counts": counts, "pass_rate": 0.5},
    }


def test_box_statistics_are_the_bearings_percentiles() -> None:
    result = _result({"pass": 9, "fail": 4})
    boxes = {(b["group"], b["speed_rpm"]): b for b in lot_box_stats(result)}
    values = [
        b["rms_by_speed_rpm"]["3800"]
        for b in result["bearings"]
        if b["verdict"] == "pass" and b["role"] == "unknown"
    ]
    box = boxes[("to screen: pass", 3800.0)]
    q1, med, q3 = np.percentile(values, [25, 50, 75])
    assert (box["q1"], box["median"], box["q3"], box["n"]) == pytest.approx((q1, med, q3, 9))
    assert min(values) <= box["lowerfence"] <= q1 and q3 <= box["upperfence"] <= max(values)
    # references first (by grease), then bearings to screen by verdict
    assert group_labels(result) == [
        "reference, grease 1 (nominal)",
        "to screen: pass",
        "to screen: fail",
    ]


def test_inlined_css_and_js_cannot_end_their_element() -> None:
    # An end tag in any case ends the element to an HTML parser; each escaping guards its own.
    css = "a::after { content: '</style><script>alert(1)</script>'; } /* </STYLE */"
    assert (
        style_safe(css)
        == "a::after { content: '<\\/style><script>alert(1)</script>'; } /* <\\/STYLE */"
    )
    js = 'const s = "</script>" + "</SCRIPT" + "</Script>";'
    assert script_safe(js) == 'const s = "<\\/script>" + "<\\/SCRIPT" + "<\\/Script>";'
    assert style_safe("p { color: red; }") == "p { color: red; }"


def test_report_is_self_contained_and_escapes_text() -> None:
    result = _result({"pass": 3, "fail": 2})
    result["bearings"][0]["serial"] = "<script>alert(1)</script>"
    data = report_html.LotReportData(code="L<1>", notes="<b>bold</b>")
    html = report_html.build_lot_report_html(result, data)
    assert "<script src=" not in html and "Plotly.newPlot" in html
    assert "<script>alert(1)</script>" not in html and "&lt;script&gt;alert(1)" in html
    assert "&lt;b&gt;bold&lt;/b&gt;" in html
    for name in ("box", "shift", "feature"):
        assert f'id="report-{name}"' in html
    assert "@media print" in html and "size: A4" in html
    rows = list(csv.DictReader(io.StringIO(build_report_csv(result))))
    assert len(rows) == len(result["bearings"])
    assert rows[0]["verdict"] == "pass" and rows[0]["rms_m_s2_at_3800_rpm"]


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Demo]:
    data_dir = prepare_data_dir(tmp_path_factory.mktemp("reports") / "data")
    setup = set_up_demo(
        data_dir,
        n_unknown=3,
        n_references=2,
        repeats=2,
        speeds_rpm=(3700.0, 3800.0, 3900.0, 4000.0, 4100.0),
        workers=1,
        queue_background_jobs=False,
        password=PASSWORD,
        verbose=False,
    )
    settings = Settings(data_dir=data_dir, database_url="", workers=1, secret_key="k")
    factory = make_sessionmaker(make_engine(settings.resolved_database_url))
    tokens = {}
    with session_scope(factory) as session:
        for role in ("viewer", "rig", "qa"):
            tokens[role] = create_token(session, role=role, name=f"t-{role}", actor="cli:test")[1]
    app = create_app(settings, migrate=False, start_workers=False)
    with TestClient(app) as client:
        yield client, setup, {r: {"Authorization": f"Bearer {t}"} for r, t in tokens.items()}


def test_report_route_roles_and_content(demo: Demo) -> None:
    client, setup, headers = demo
    url = f"/api/v1/lots/{setup.lot_code}/report"
    assert client.get(url).status_code == 401
    r = client.get(url, headers=headers["viewer"])
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert "attachment" in r.headers["content-disposition"]
    assert setup.lot_code in r.text and "REF-N01" in r.text and "<script src=" not in r.text
    assert client.get("/api/v1/lots/NOPE/report", headers=headers["viewer"]).status_code == 404
    r = client.get(f"/api/v1/lots/{setup.lot_code}/report.csv", headers=headers["viewer"])
    rows = list(csv.DictReader(io.StringIO(r.text)))
    assert {row["serial"] for row in rows} >= {"REF-N01", "REF-U01", "B0001"}


def test_calibrate_route_needs_qa_and_a_known_lot(demo: Demo) -> None:
    client, setup, headers = demo
    url = f"/api/v1/designs/{setup.design_id}/calibrate"
    for role in ("viewer", "rig"):
        assert (
            client.post(url, json={"lot": setup.lot_code}, headers=headers[role]).status_code == 403
        )
    assert client.post(url, json={"lot": "NOPE"}, headers=headers["qa"]).status_code == 404
    r = client.post(url, json={"lot": setup.lot_code}, headers=headers["qa"])
    assert r.status_code == 202 and r.json()["kind"] == "calibrate"


def test_pages_redirect_to_login_then_render(demo: Demo) -> None:
    client, setup, _headers = demo
    client.cookies.clear()
    r = client.get(f"/lots/{setup.lot_code}", follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"].startswith("/login?next=")
    form = client.get(r.headers["location"]).text
    csrf = re.search(r'name="csrf_token" value="([^"]+)"', form)
    assert csrf is not None, "the login form carries its CSRF token"
    token = csrf.group(1)
    r = client.post(
        "/login",
        data={"username": setup.username, "password": PASSWORD, "csrf_token": token},
        follow_redirects=False,
    )
    assert r.status_code == 303
    page = client.get(f"/lots/{setup.lot_code}")
    assert page.status_code == 200
    for div in ("fig-box", "fig-shift", "fig-feature"):
        assert f'id="{div}"' in page.text
    assert page.text.count('href="/lots/DEMO-2026-01/bearings/') == setup.summary["n_bearings"]
    assert client.get("/lots/NOPE").status_code == 404
    bearing = client.get(f"/lots/{setup.lot_code}/bearings/REF-N01")
    assert bearing.status_code == 200 and 'id="fig-envelope"' in bearing.text
    design = client.get(f"/designs/{setup.design_id}")
    assert design.status_code == 200 and "Natural frequency" in design.text  # the demo's tap test
    assert client.get("/upload").status_code == 200
    # Ids past SQLite's INTEGER range are refused (422), not a 500.
    huge = 2**63
    for path in (
        f"/designs/{huge}",
        f"/lots/{setup.lot_code}/bearings/REF-N01?recording={huge}",
        f"/lots/{setup.lot_code}/jobs/{huge}/recordings",
    ):
        assert client.get(path).status_code == 422, path
    # Every page, logged out, answers the same 303 to the login with the page to come back to.
    logged_out = TestClient(client.app)
    for path in (
        "/lots?q=a%20b",
        f"/lots/{setup.lot_code}",
        f"/lots/{setup.lot_code}/results.csv",
        f"/lots/{setup.lot_code}/bearings/REF-N01?recording=1",
        "/upload",
        f"/designs/{setup.design_id}",
        "/trends?supplier=a%2Fb",
    ):
        r = logged_out.get(path, follow_redirects=False)
        assert r.status_code == 303 and r.content == b"", path
        assert r.headers["location"] == f"/login?next={quote(path, safe='')}", path
    assert logged_out.get(f"/lots/{setup.lot_code}/jobs/1/recordings").status_code == 401
    js = client.get("/vendor/plotly.min.js")
    assert js.status_code == 200 and len(js.content) > 1_000_000
    assert Path(plotly_js_path()).read_bytes()[:100] == js.content[:100]


def _log_in(client: TestClient, setup: DemoSetup) -> None:
    form = client.get("/login").text
    csrf = re.search(r'name="csrf_token" value="([^"]+)"', form)
    assert csrf is not None
    r = client.post(
        "/login",
        data={"username": setup.username, "password": PASSWORD, "csrf_token": csrf.group(1)},
        follow_redirects=False,
    )
    assert r.status_code == 303


def test_lot_table_pages_filters_and_refuses_a_wrong_page(demo: Demo) -> None:
    client, setup, headers = demo
    _log_in(client, setup)
    code = setup.lot_code
    results = client.get(f"/api/v1/lots/{code}/results", headers=headers["viewer"]).json()
    bearings = results["bearings"]
    page = client.get(f"/lots/{code}?size=10")
    assert page.status_code == 200
    assert f'data-matched="{len(bearings)}"' in page.text
    assert page.text.count(f'href="/lots/{code}/bearings/') == min(10, len(bearings))
    for verdict in {b["verdict"] for b in bearings}:
        n = sum(b["verdict"] == verdict for b in bearings)
        shown = client.get(f"/lots/{code}?verdict={verdict}")
        assert f'data-matched="{n}"' in shown.text, verdict
        assert shown.text.count(f'href="/lots/{code}/bearings/') == n
    one = client.get(f"/lots/{code}?q={bearings[0]['serial'].lower()}")
    assert f'href="/lots/{code}/bearings/{bearings[0]["serial"]}"' in one.text
    for query, says in (
        ("size=5000", "a page holds 10 to 500 bearings"),
        ("size=abc", "size"),
        ("page=0", "pages are numbered from 1"),
        ("page=99", "ask for page 1 to 1"),
        ("verdict=good", "is not one of pass"),
        ("sort=colour", "is not a column"),
    ):
        r = client.get(f"/lots/{code}?{query}")
        assert r.status_code == 422 and says in r.text, (query, r.text[:300])


def test_the_screening_keeps_its_lots_counts_and_a_new_recording_recounts(demo: Demo) -> None:
    _client, setup, _headers = demo
    settings = Settings(data_dir=setup.data_dir, database_url="", workers=1, secret_key="k")
    engine = make_engine(settings.resolved_database_url)
    statements: list[str] = []
    event.listen(engine, "before_cursor_execute", lambda *a: statements.append(a[2]))
    factory = make_sessionmaker(engine)
    try:
        with session_scope(factory) as session:
            lot = lots.get_lot(session, setup.lot_code)
            stored = reads.latest_screening_head(session, lot).recordings_json
            counted = reads.counted_recordings(session, lot)
            assert stored == counted and counted["recordings"] > 0
            statements.clear()
            # The first count in a process: the stored counts, no scan of the recordings.
            stats = reads.recording_stats(session, lot)
            assert not [s for s in statements if "GROUP BY" in s or "DISTINCT" in s]
            assert stats.recordings == counted["recordings"]
            assert [g[:5] for g in stats.groups] == [tuple(g[:5]) for g in counted["groups"]]
            assert stats.newest is not None and stats.newest.isoformat() == counted["newest"]
            # A recording added since the screening: counted again, with it.
            bearing = session.scalars(select(Bearing).where(Bearing.lot_id == lot.id)).first()
            assert bearing is not None
            session.add(Blob(sha256="f" * 64, size_bytes=4, path="raw/x", created_at=utcnow()))
            session.add(
                Recording(
                    bearing_id=bearing.id,
                    speed_rpm=9999.0,
                    repeat=1,
                    sample_rate_hz=1e4,
                    units="m/s^2",
                    sha256="f" * 64,
                    source_format="f32",
                    n_samples=1,
                    rms_m_s2=1e-3,
                    features_json={},
                    rig="rig-new",
                    created_by="token:new",
                )  # fmt: skip
            )
            session.flush()
            statements.clear()
            again = reads.recording_stats(session, lot)
            assert [s for s in statements if "GROUP BY" in s]
            assert again.recordings == counted["recordings"] + 1
            assert 9999.0 in again.speeds_rpm and "rig-new" in [g[1] for g in again.groups]
            session.rollback()
    finally:
        reads.forget_kept()  # the recording rolled back: its id may come again
        engine.dispose()


def test_the_lot_page_draws_the_same_from_the_stored_view_as_from_the_whole_screening(
    demo: Demo,
) -> None:
    client, setup, _headers = demo
    _log_in(client, setup)
    settings = Settings(data_dir=setup.data_dir, database_url="", workers=1, secret_key="k")
    engine = make_engine(settings.resolved_database_url)
    factory = make_sessionmaker(engine)

    def latest(session: Any) -> Screening:
        lot = lots.get_lot(session, setup.lot_code)
        return session.scalars(
            select(Screening).where(Screening.lot_id == lot.id).order_by(Screening.id.desc())
        ).first()

    def page() -> str:
        pages.forget_kept()  # the first view in this process, each time
        r = client.get(f"/lots/{setup.lot_code}?size=10")
        assert r.status_code == 200
        return re.sub(r'nonce="[^"]*"', 'nonce=""', r.text)

    try:
        with session_scope(factory) as session:
            stored = latest(session).view_json
            assert stored == lot_view_data(latest(session).result_json)
        from_stored = page()
        with session_scope(factory) as session:
            latest(session).view_json = None  # as a screening stored before the compact form
        assert page() == from_stored
    finally:
        with session_scope(factory) as session:
            latest(session).view_json = stored
        pages.forget_kept()
        engine.dispose()


def test_the_paged_results_api_is_the_lots_table(demo: Demo) -> None:
    client, setup, headers = demo
    _log_in(client, setup)
    code, viewer = setup.lot_code, headers["viewer"]
    url = f"/api/v1/lots/{code}/results/bearings"
    results = client.get(f"/api/v1/lots/{code}/results", headers=viewer).json()["bearings"]
    whole = client.get(url, params={"size": 500}, headers=viewer)
    assert whole.status_code == 200, whole.text
    body = whole.json()
    assert (body["total"], body["matched"], body["page"], body["pages"]) == (
        len(results), len(results), 1, 1
    )  # fmt: skip
    assert [b["serial"] for b in body["bearings"]] == [b["serial"] for b in results]
    for mine, theirs in zip(body["bearings"], results, strict=True):
        assert (mine["verdict"], mine["ratio"]) == (theirs["verdict"], theirs["ratio"])
        assert mine["stiffness_factor"] == theirs.get("stiffness_factor")
    # As the page's table: filtered, sorted over the lot, page for page.
    for query in ({"verdict": results[0]["verdict"]}, {"sort": "ratio", "order": "desc"}):
        answer = client.get(url, params={**query, "size": 10}, headers=viewer).json()
        shown = client.get(f"/lots/{code}", params={**query, "size": 10}).text
        serials = re.findall(rf'href="/lots/{re.escape(code)}/bearings/([^"#?]+)"', shown)
        assert serials == [b["serial"] for b in answer["bearings"]], query
        assert f'data-matched="{answer["matched"]}"' in shown
    for params, says in (
        ({"page": 2}, "ask for page 1 to 1"),
        ({"size": 5}, "greater than or equal to 10"),
        ({"verdict": "good"}, "pattern"),
        ({"sort": "colour"}, "pattern"),
    ):
        r = client.get(url, params=params, headers=viewer)
        assert r.status_code == 422 and says in r.text, (params, r.text[:300])
    missing = client.get("/api/v1/lots/NO-SUCH-LOT/results/bearings", headers=viewer)
    assert missing.status_code == 404
