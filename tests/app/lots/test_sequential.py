"""Sequential testing in the service: the lot's opt-in, its bounds, the rig's ``next`` step
and the lot page's section (in process; the rig over real HTTP: test_sequential_rig.py)."""

from __future__ import annotations

import csv
import io
import re

import pytest
from sqlalchemy import select

from app.core.db import session_scope
from app.core.models import AuditEntry, Lot, Screening
from app.pages import sequential as pages_sequential
from app.simulation import SimulatedLot, make_test_lot
from app.simulation.rig import rig_bearings
from tests.app.lots.helpers import sequential_lot, wait_job
from tests.servers import Service

CODE = "SEQ-1"
RATES = {"false_accept_rate": 0.01, "false_reject_rate": 0.05}


@pytest.fixture(scope="module")
def lot() -> SimulatedLot:
    """4 + 4 references, 3 nominal and 2 under-lubricated bearings to screen (FAST_PARAMS)."""
    return make_test_lot(4, 4, 3, 2, repeats=2, seed=3)


@pytest.fixture(scope="module")
def ready(service: Service, lot: SimulatedLot) -> dict:
    """Lot SEQ-1 opted in, its plan ready."""
    return sequential_lot(service.client, service.headers["qa"], CODE, lot)


def _measure(service: Service, lot: SimulatedLot, serial: str) -> list[dict]:
    """The ``next`` loop for one bearing, in process: every answer until done."""
    c, rig = service.client, service.headers["rig"]
    answers = []
    for _ in range(40):
        r = c.get(f"/api/v1/lots/{CODE}/bearings/{serial}/next", headers=rig)
        assert r.status_code == 200, r.text
        answers.append(r.json())
        if r.json()["action"] == "done":
            return answers
        speed, repeat = r.json()["speed_rpm"], r.json()["repeat"]
        (rec,) = [
            x
            for x in lot.recordings
            if x.serial == serial and x.speed_rpm == speed and x.repeat == repeat
        ]
        r = c.post(
            f"/api/v1/lots/{CODE}/bearings/{serial}/recordings",
            params={"speed_rpm": speed, "sample_rate_hz": rec.sample_rate_hz, "repeat": repeat},
            content=rec.samples_m_s2.astype("<f4").tobytes(),
            headers=rig | {"Content-Type": "application/octet-stream"},
        )
        assert r.status_code == 201, r.text
    raise AssertionError(f"{serial}: no verdict after 40 recordings: {answers[-3:]}")


def test_the_plan_is_stored_and_read_back(ready: dict) -> None:
    assert ready["lot"] == CODE and ready["status"] == "ready"
    assert (ready["false_accept_rate"], ready["false_reject_rate"]) == (0.01, 0.05)
    # By default the set points and repeats the lot's recordings (the references') have.
    assert ready["speeds_rpm"] == [3480.0, 3650.0, 3815.0, 3960.0, 4100.0, 4300.0]
    assert ready["max_repeats"] == 2 and ready["remount_allowed"] is True
    assert ready["fixed_plan_recordings"] == 12
    assert ready["noise_source"] == f"lot {CODE}"  # fitted to the references' repeats


def test_a_rig_loop_ends_with_the_truth(service: Service, lot: SimulatedLot, ready: dict) -> None:
    c, rig = service.client, service.headers["rig"]
    serials = rig_bearings(lot)
    for serial in serials:
        assert c.post(f"/api/v1/lots/{CODE}/bearings", json={"serial": serial}, headers=rig)
    first = c.get(f"/api/v1/lots/{CODE}/bearings/{serials[0]}/next", headers=rig).json()
    assert first["action"] == "measure" and first["repeat"] == 1 and first["remount"] is False
    assert first["speed_rpm"] in ready["speeds_rpm"] and first["verdict"] is None
    truth = {"nominal": "pass", "under-lubricated": "fail"}
    for serial in serials:
        answers = _measure(service, lot, serial)
        done = answers[-1]
        assert done["verdict"] == truth[lot.bearing(serial).truth], (serial, answers)
        assert done["error_probability"] is not None and done["error_probability"] < 0.05
        assert done["speed_rpm"] is None and done["repeat"] is None
        assert done["recordings_taken"] == len(answers) - 1
        assert done["recordings_taken"] < ready["fixed_plan_recordings"]
    # Asking again changes nothing: a GET writes nothing.
    again = c.get(f"/api/v1/lots/{CODE}/bearings/{serials[0]}/next", headers=rig).json()
    assert again["action"] == "done"


def _post_step(service: Service, lot: SimulatedLot, serial: str, source: str, step: dict) -> None:
    """Post ``source``'s recording at the step's set point and repeat as ``serial``'s."""
    (rec,) = [
        x
        for x in lot.recordings
        if x.serial == source and x.speed_rpm == step["speed_rpm"] and x.repeat == step["repeat"]
    ]
    r = service.client.post(
        f"/api/v1/lots/{CODE}/bearings/{serial}/recordings",
        params={"speed_rpm": rec.speed_rpm, "sample_rate_hz": rec.sample_rate_hz,
                "repeat": rec.repeat},
        content=rec.samples_m_s2.astype("<f4").tobytes(),
        headers=service.headers["rig"] | {"Content-Type": "application/octet-stream"},
    )  # fmt: skip
    assert r.status_code == 201, r.text


def test_the_screening_stores_the_rules_calls(
    service: Service, lot: SimulatedLot, ready: dict
) -> None:
    c, qa, rig = service.client, service.headers["qa"], service.headers["rig"]
    serials = rig_bearings(lot)
    # One more bearing, measured once: still being measured, so not screened yet.
    assert c.post(f"/api/v1/lots/{CODE}/bearings", json={"serial": "HALF1"}, headers=rig)
    first = c.get(f"/api/v1/lots/{CODE}/bearings/HALF1/next", headers=rig).json()
    _post_step(service, lot, "HALF1", serials[0], first)
    # Two screenings at once: each its own, with the same calls.
    jobs = [c.post(f"/api/v1/lots/{CODE}/screen", headers=qa) for _ in range(2)]
    assert [r.status_code for r in jobs] == [202, 202], [r.text for r in jobs]
    for r in jobs:
        wait_job(c, qa, r.json())
    with session_scope(service.factory, read_only=True) as s:
        stored = s.scalars(
            select(Screening.result_json).join(Lot).where(Lot.code == CODE).order_by(Screening.id)
        ).all()
    assert len(stored) == 2 and stored[0]["bearings"] == stored[1]["bearings"]
    with session_scope(service.factory, read_only=True) as s:
        columns = s.scalars(
            select(Screening.sequential_json).join(Lot).where(Lot.code == CODE)
        ).all()[-1]
    # The lot page's columns: the same calls as the JSON's members.
    assert columns["serial"] == [*serials, "HALF1"]
    assert columns["verdict"] == [
        b["sequential"]["verdict"]
        for serial in columns["serial"]
        for b in stored[-1]["bearings"]
        if b["serial"] == serial
    ]
    results = c.get(f"/api/v1/lots/{CODE}/results", headers=qa).json()
    by = {b["serial"]: b for b in results["bearings"]}
    for serial in serials:
        step = c.get(f"/api/v1/lots/{CODE}/bearings/{serial}/next", headers=rig).json()
        b = by[serial]
        assert (
            b["verdict"] == step["verdict"] and b["error_probability"] == step["error_probability"]
        )
        assert b["sequential"]["action"] == "done"
        assert b["sequential"]["recordings"] == step["recordings_taken"] == len(b["sequential"]["steps"])  # fmt: skip
        assert b["verdict_basis"].startswith(f"sequential: {step['verdict']}")
        assert b["note"].startswith(f"sequential: {step['verdict']} after")
    half = by["HALF1"]
    assert half["verdict"] == "incomplete" and "still being measured" in half["note"]
    assert "error_probability" not in half and half["sequential"]["action"] == "measure"
    for b in results["bearings"]:  # the references keep the fixed plan's verdicts
        if b["role"] == "reference":
            assert "sequential" not in b and "error_probability" not in b
            assert not b["verdict_basis"].startswith("sequential")
    to_screen = [by[s]["verdict"] for s in [*serials, "HALF1"]]
    counts = results["summary"]["by_role"]["unknown"]["counts"]
    assert counts == {v: to_screen.count(v) for v in ("pass", "fail", "marginal", "incomplete")}
    assert counts["fail"] == sum(1 for s in serials if lot.bearing(s).truth != "nominal")
    seq = results["summary"]["sequential"]
    assert (seq["done"], seq["measuring"]) == (len(serials), 1)
    assert seq["fixed_recordings"] == len(serials) * ready["fixed_plan_recordings"]
    assert 0 < seq["saved"] < 1 and seq["recordings"] < seq["fixed_recordings"]
    # The verdicts' CSV carries each call's error probability ...
    text = c.get(f"/api/v1/lots/{CODE}/results", headers=qa | {"Accept": "text/csv"}).text
    rows = {row["serial"]: row for row in csv.DictReader(io.StringIO(text))}
    for serial in serials:
        assert rows[serial]["verdict"] == by[serial]["verdict"]
        assert float(rows[serial]["error_probability"]) == by[serial]["error_probability"]
    assert rows["HALF1"]["error_probability"] == "" and rows["HALF1"]["verdict"] == "incomplete"
    # ... the report's CSV and the report say it, and the disposition counts the calls.
    text = c.get(f"/api/v1/lots/{CODE}/report.csv", headers=qa).text
    report_rows = {row["serial"]: row for row in csv.DictReader(io.StringIO(text))}
    assert report_rows[serials[0]]["verdict"] == by[serials[0]]["verdict"]
    assert report_rows[serials[0]]["note"] == by[serials[0]]["note"]
    report = c.get(f"/api/v1/lots/{CODE}/report", headers=qa).text
    assert "sequential: " in report and "still being measured" in report
    assert "by the sequential rule" in report  # which verdict ruled: the rule's call
    dispo = c.get(f"/api/v1/lots/{CODE}/disposition", headers=qa).json()
    assert dispo["counts"]["nonconforming"] == counts["fail"]
    assert dispo["counts"]["unscreened"] == counts["incomplete"] == 1
    assert dispo["proposed"] != "accept"  # HALF1 is not screened yet


def _page(service: Service, query: str = "") -> tuple[int, str]:
    """The lot page as alice (logged in for the one request)."""
    c = service.client
    form = c.get("/login").text
    token = re.search(r'name="csrf_token" value="([^"]+)"', form).group(1)  # type: ignore[union-attr]
    r = c.post(
        "/login",
        data={"username": "alice", "password": "correct horse", "csrf_token": token},
        follow_redirects=False,
    )
    assert r.status_code == 303, r.text
    r = c.get(f"/lots/{CODE}{query}")
    c.cookies.clear()
    return r.status_code, r.text


def _rows(page: str) -> list[tuple[str, str]]:
    return re.findall(r'<tr data-serial="([^"]+)" data-source="([^"]+)">', page)


def test_the_lot_page_shows_each_path_and_the_time_saved(
    service: Service, lot: SimulatedLot, ready: dict, monkeypatch: pytest.MonkeyPatch
) -> None:
    status, page = _page(service)
    assert status == 200
    assert 'id="sequential"' in page and 'id="fig-sequential"' in page
    # Every bearing to screen, each call read from the screening stored after the last recording.
    serials = [*rig_bearings(lot), "HALF1"]
    assert _rows(page) == [(s, "screening") for s in serials]
    saved = re.search(r'data-total="saved">(\d+) % saved', page)
    assert saved and 0 < int(saved.group(1)) < 100, page[page.index('id="sequential"') :][:2000]
    assert re.search(r'data-total="done">(\d+)<', page).group(1) == str(len(serials) - 1)  # type: ignore[union-attr]
    assert "verdict-pass" in page and "verdict-fail" in page
    # the lot's bearing table says which verdict ruled: the rule's call, not R's
    assert "by the sequential rule" in page
    # A page at a time, the totals over all of them.
    monkeypatch.setattr(pages_sequential, "PAGE_SIZE", 2)
    status, page = _page(service, "?seq_page=2")
    assert status == 200 and [s for s, _ in _rows(page)] == serials[2:4]
    assert "seq_page=3#sequential" in page and 'id="sequential-prev"' in page
    assert re.search(r'data-total="done">(\d+)<', page).group(1) == str(len(serials) - 1)  # type: ignore[union-attr]
    status, page = _page(service, "?seq_page=99")
    assert status == 422 and "seq_page 99" in page, page[:500]
    monkeypatch.setattr(pages_sequential, "PAGE_SIZE", 100)
    # A bearing recorded since the screening: its call made again for the view ...
    step = service.client.get(
        f"/api/v1/lots/{CODE}/bearings/HALF1/next", headers=service.headers["rig"]
    ).json()
    _post_step(service, lot, "HALF1", rig_bearings(lot)[0], step)
    status, page = _page(service)
    assert _rows(page)[-1] == ("HALF1", "now") and _rows(page)[0][1] == "screening"
    # ... or, past the replays one view makes, listed until the lot is screened again.
    monkeypatch.setattr(pages_sequential, "MAX_REPLAYS", 0)
    status, page = _page(service)
    assert _rows(page)[-1] == ("HALF1", "unscreened") and 'id="sequential-unscreened"' in page


@pytest.mark.parametrize(
    "body,field",
    [
        ({**RATES, "false_accept_rate": 0.0005}, "false_accept_rate"),
        ({**RATES, "false_reject_rate": 0.5}, "false_reject_rate"),
        ({**RATES, "false_reject_rate": "0.05"}, "false_reject_rate"),
        ({"false_accept_rate": 0.01}, "false_reject_rate"),
        ({**RATES, "speeds_rpm": [3815.0]}, "speeds_rpm"),
        ({**RATES, "speeds_rpm": [3815.0, -1.0]}, "speeds_rpm"),
        ({**RATES, "max_repeats": 0}, "max_repeats"),
        ({**RATES, "max_repeats": 6}, "max_repeats"),
        ({**RATES, "remount_allowed": "yes"}, "remount_allowed"),
        ({**RATES, "speeds": [3815.0, 3960.0]}, "speeds"),
        ({**RATES, "speeds_rpm": None}, "speeds_rpm"),
        ({**RATES, "max_repeats": None}, "max_repeats"),
        ({**RATES, "thresholds": "loose"}, "thresholds"),
    ],
)
def test_a_bad_plan_is_refused_naming_its_field(
    service: Service, ready: dict, body: dict, field: str
) -> None:
    r = service.client.put(
        f"/api/v1/lots/{CODE}/sequential", json=body, headers=service.headers["qa"]
    )
    assert r.status_code == 422, r.text
    assert field in r.json()["detail"]


def test_the_plan_must_hold_the_criterions_speeds(service: Service, ready: dict) -> None:
    r = service.client.put(
        f"/api/v1/lots/{CODE}/sequential",
        json={**RATES, "speeds_rpm": [3480.0, 3650.0]},
        headers=service.headers["qa"],
    )
    assert r.status_code == 422 and "speeds_rpm" in r.json()["detail"]
    assert "3815" in r.json()["detail"] and "3960" in r.json()["detail"]


def test_opting_in_needs_a_criterion_and_a_design(service: Service) -> None:
    c, qa = service.client, service.headers["qa"]
    assert c.post("/api/v1/lots", json={"code": "SEQ-BARE"}, headers=qa).status_code == 201
    r = c.put("/api/v1/lots/SEQ-BARE/sequential", json=RATES, headers=qa)
    assert r.status_code == 409 and "/api/v1/lots/SEQ-BARE/criterion" in r.json()["detail"]
    manual = {"reference_speed_rpm": 3815, "fault_speed_rpm": 3960}
    assert c.put("/api/v1/lots/SEQ-BARE/criterion", json=manual, headers=qa).status_code == 200
    r = c.put("/api/v1/lots/SEQ-BARE/sequential", json=RATES, headers=qa)
    assert r.status_code == 409 and "design_id" in r.json()["detail"]
    assert c.put("/api/v1/lots/NO-LOT/sequential", json=RATES, headers=qa).status_code == 404


def test_next_on_the_fixed_plan_says_how_to_opt_in(service: Service) -> None:
    c, qa, rig = service.client, service.headers["qa"], service.headers["rig"]
    assert c.post("/api/v1/lots", json={"code": "SEQ-FIXED"}, headers=qa).status_code == 201
    assert c.post("/api/v1/lots/SEQ-FIXED/bearings", json={"serial": "B1"}, headers=rig)
    r = c.get("/api/v1/lots/SEQ-FIXED/bearings/B1/next", headers=rig)
    assert r.status_code == 409
    assert "fixed plan" in r.json()["detail"]
    assert "PUT /api/v1/lots/SEQ-FIXED/sequential" in r.json()["detail"]
    r = c.get("/api/v1/lots/SEQ-FIXED/sequential", headers=rig)
    assert r.status_code == 200 and r.json()["status"] == "fixed", r.text
    assert r.json()["speeds_rpm"] is None and r.json()["false_accept_rate"] is None
    r = c.get("/api/v1/lots/SEQ-FIXED/bearings/NOPE/next", headers=rig)
    assert r.status_code == 404 and "NOPE" in r.json()["detail"]
    r = c.get("/api/v1/lots/NO-LOT/bearings/B1/next", headers=rig)
    assert r.status_code == 404 and "NO-LOT" in r.json()["detail"]


def test_a_recording_off_the_plan_is_a_409_naming_the_set_points(
    service: Service, lot: SimulatedLot, ready: dict
) -> None:
    c, rig = service.client, service.headers["rig"]
    assert c.post(f"/api/v1/lots/{CODE}/bearings", json={"serial": "OFF1"}, headers=rig)
    rec = lot.recordings[0]
    r = c.post(
        f"/api/v1/lots/{CODE}/bearings/OFF1/recordings",
        params={"speed_rpm": 3333, "sample_rate_hz": rec.sample_rate_hz},
        content=rec.samples_m_s2.astype("<f4").tobytes(),
        headers=rig | {"Content-Type": "application/octet-stream"},
    )
    assert r.status_code == 201, r.text
    r = c.get(f"/api/v1/lots/{CODE}/bearings/OFF1/next", headers=rig)
    assert r.status_code == 409 and "3333" in r.json()["detail"], r.text
    # Screened, it is not called (not screened yet), and the page says why.
    qa = service.headers["qa"]
    wait_job(c, qa, c.post(f"/api/v1/lots/{CODE}/screen", headers=qa).json())
    (off,) = [
        b
        for b in c.get(f"/api/v1/lots/{CODE}/results", headers=qa).json()["bearings"]
        if b["serial"] == "OFF1"
    ]
    assert off["verdict"] == "incomplete" and "3333" in off["note"], off
    assert off["sequential"]["action"] == "off_plan" and "error_probability" not in off
    status, page = _page(service)
    assert ("OFF1", "screening") in _rows(page) and "off the plan" in page


def test_opting_out_and_in_again_is_audited(service: Service, ready: dict) -> None:
    c, qa = service.client, service.headers["qa"]
    assert c.delete(f"/api/v1/lots/{CODE}/sequential", headers=service.headers["rig"]).status_code == 403  # fmt: skip
    assert c.delete(f"/api/v1/lots/{CODE}/sequential", headers=qa).status_code == 204
    assert c.get(f"/api/v1/lots/{CODE}/sequential", headers=qa).json()["status"] == "fixed"
    r = c.get(f"/api/v1/lots/{CODE}/bearings/OFF1/next", headers=qa)
    assert r.status_code == 409 and "fixed plan" in r.json()["detail"]
    # On the fixed plan already: nothing to do, nothing audited.
    assert c.delete(f"/api/v1/lots/{CODE}/sequential", headers=qa).status_code == 204
    assert c.delete("/api/v1/lots/NO-LOT/sequential", headers=qa).status_code == 404
    r = c.put(f"/api/v1/lots/{CODE}/sequential", json={**RATES, "max_repeats": 1}, headers=qa)
    assert r.status_code == 202, r.text
    preparing = c.get(f"/api/v1/lots/{CODE}/sequential", headers=qa).json()
    assert preparing["job_id"] == r.json()["id"] and preparing["max_repeats"] == 1
    wait_job(c, qa, r.json())
    with session_scope(service.factory, read_only=True) as s:
        rows = s.execute(
            select(AuditEntry.action, AuditEntry.detail_json).where(
                AuditEntry.target == f"lot:{CODE}", AuditEntry.action.like("sequential.%")
            )
        ).all()
    assert [a for a, _ in rows] == ["sequential.set", "sequential.clear", "sequential.set"]
    assert rows[0][1]["false_accept_rate"] == 0.01 and rows[-1][1]["max_repeats"] == 1


def test_calibrated_thresholds_are_prepared_and_used(
    service: Service, lot: SimulatedLot, ready: dict
) -> None:
    c, qa, rig = service.client, service.headers["qa"], service.headers["rig"]
    body = {**RATES, "speeds_rpm": ready["speeds_rpm"], "thresholds": "calibrated"}
    r = c.put(f"/api/v1/lots/{CODE}/sequential", json=body, headers=qa)
    assert r.status_code == 202, r.text
    job = wait_job(c, qa, r.json())
    plan = c.get(f"/api/v1/lots/{CODE}/sequential", headers=qa).json()
    assert plan["status"] == "ready" and plan["thresholds"] == "calibrated"
    assert 0.05 <= plan["fail_scale"] <= 2 and 0.05 <= plan["pass_scale"] <= 2
    assert (job["result"]["fail_scale"], job["result"]["pass_scale"]) == (
        plan["fail_scale"], plan["pass_scale"],
    )  # fmt: skip
    serial = rig_bearings(lot)[0]
    step = c.get(f"/api/v1/lots/{CODE}/bearings/{serial}/next", headers=rig).json()
    assert step["action"] == "done" and step["verdict"] == "pass"  # a clear nominal bearing
    r = c.post(f"/api/v1/lots/{CODE}/screen", headers=qa)
    wait_job(c, qa, r.json())
    seq = c.get(f"/api/v1/lots/{CODE}/results", headers=qa).json()["summary"]["sequential"]
    a, b = 0.99 / 0.05, 0.01 / 0.95  # Wald's (1 - beta) / alpha, beta / (1 - alpha)
    assert seq["fail_threshold"] == pytest.approx(a ** plan["fail_scale"])
    assert seq["pass_threshold"] == pytest.approx(b ** plan["pass_scale"])
    # Back to Wald's: the scales are gone with the new preparation.
    body["thresholds"] = "wald"
    wait_job(c, qa, c.put(f"/api/v1/lots/{CODE}/sequential", json=body, headers=qa).json())
    plan = c.get(f"/api/v1/lots/{CODE}/sequential", headers=qa).json()
    assert (plan["thresholds"], plan["fail_scale"], plan["pass_scale"]) == ("wald", None, None)


def test_a_screening_waits_for_a_plan_that_can_call(service: Service, ready: dict) -> None:
    c, qa = service.client, service.headers["qa"]
    # The criterion by hand: the plan was prepared for the references' one.
    crit = c.get(f"/api/v1/lots/{CODE}", headers=qa).json()["criterion"]
    manual = {"reference_speed_rpm": crit["reference_speed_rpm"],
              "fault_speed_rpm": crit["fault_speed_rpm"], "threshold": 1.05}  # fmt: skip
    assert c.put(f"/api/v1/lots/{CODE}/criterion", json=manual, headers=qa).status_code == 200
    r = c.post(f"/api/v1/lots/{CODE}/screen", headers=qa)
    assert r.status_code == 409, r.text
    assert "criterion" in r.json()["detail"] and f"/api/v1/lots/{CODE}/sequential" in r.json()["detail"]  # fmt: skip
