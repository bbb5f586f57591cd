"""Lots over HTTP: the results' content negotiation, the criterion's early refusals, and the
stiffness factor the screening job fits with the lot's design."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import select

from app.cli import main as cli_main
from app.core.db import session_scope
from app.core.models import AuditEntry, Job
from app.jobs.service import enqueue
from app.lots import service as lots
from app.lots.router import wants_csv
from app.simulation import FAST_PARAMS, NOMINAL, write_test_lot
from engine.dynamics import params_to_json
from tests.app.lots.helpers import upload_lot
from tests.servers import Service


@pytest.mark.parametrize(
    ("accept", "csv"),
    [
        ("text/csv", True),
        ("text/csv;q=0.9, application/json;q=0.5", True),
        ("text/*", True),
        ("", False),
        ("*/*", False),
        ("application/json", False),
        ("application/json, text/csv;q=0.1", False),
        ("text/html,application/xhtml+xml,application/xml;q=0.9,*/*;q=0.8", False),
        ("text/csv;q=0", False),
    ],
)
def test_csv_only_when_preferred(accept: str, csv: bool) -> None:
    assert wants_csv(accept) is csv


def test_results_json_wins_when_preferred(service: Service) -> None:
    c, qa = service.client, service.headers["qa"]
    assert c.post("/api/v1/lots", json={"code": "NEG-1"}, headers=qa).status_code == 201
    assert (
        c.post("/api/v1/lots/NEG-1/bearings", json={"serial": "B1"}, headers=qa).status_code == 201
    )
    samples = np.random.default_rng(3).normal(size=4096).astype("<f4").tobytes()
    for speed in (3800, 4000):
        r = c.post(
            f"/api/v1/lots/NEG-1/bearings/B1/recordings?speed_rpm={speed}&sample_rate_hz=10000",
            content=samples,
            headers=qa | {"Content-Type": "application/octet-stream"},
        )
        assert r.status_code == 201, r.text
    r = c.put(
        "/api/v1/lots/NEG-1/criterion",
        json={"reference_speed_rpm": 3800, "fault_speed_rpm": 4000},
        headers=qa,
    )
    assert r.status_code == 200, r.text
    job = c.post("/api/v1/lots/NEG-1/screen", headers=qa).json()
    assert service.wait_job(job)["status"] == "done"
    r = c.get(
        "/api/v1/lots/NEG-1/results", headers=qa | {"Accept": "application/json, text/csv;q=0.1"}
    )
    assert (
        r.headers["content-type"].startswith("application/json")
        and r.json()["bearings"][0]["serial"] == "B1"
    )
    r = c.get("/api/v1/lots/NEG-1/results", headers=qa | {"Accept": "text/csv"})
    assert r.headers["content-type"].startswith("text/csv") and r.text.startswith("serial,")


def test_criterion_from_references_without_references_is_422_not_a_failed_job(
    service: Service,
) -> None:
    c, qa = service.client, service.headers["qa"]
    assert c.post("/api/v1/lots", json={"code": "NOREF"}, headers=qa).status_code == 201
    assert (
        c.post(
            "/api/v1/lots/NOREF/bearings",
            json={"serial": "N1", "role": "reference", "grease_fraction": 1.0},
            headers=qa,
        ).status_code
        == 201
    )
    before = service.snapshot()
    r = c.put("/api/v1/lots/NOREF/criterion", json={"source": "model"}, headers=qa)
    assert r.status_code == 422 and "design_id" in r.json()["detail"]
    r = c.put("/api/v1/lots/NOREF/criterion", json={"source": "references"}, headers=qa)
    assert r.status_code == 409 and "no recordings yet" in r.json()["detail"], r.text
    assert "/api/v1/lots/NOREF/uploads" in r.json()["detail"]
    samples = np.random.default_rng(4).normal(size=4096).astype("<f4").tobytes()
    r = c.post(
        "/api/v1/lots/NOREF/bearings/N1/recordings?speed_rpm=3800&sample_rate_hz=10000",
        content=samples,
        headers=qa | {"Content-Type": "application/octet-stream"},
    )
    assert r.status_code == 201, r.text
    before = service.snapshot()
    r = c.put("/api/v1/lots/NOREF/criterion", json={"source": "references"}, headers=qa)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert detail.startswith("source:") and "1 nominal and 0 under-lubricated" in detail
    assert "/api/v1/lots/NOREF/bearings" in detail and "--" not in detail  # API words, no CLI flags
    assert service.snapshot() == before  # no job queued


def _audit(service: Service, action: str) -> list[tuple[str, str, dict]]:
    with session_scope(service.factory, read_only=True) as s:
        rows = s.execute(
            select(AuditEntry.actor, AuditEntry.target, AuditEntry.detail_json)
            .where(AuditEntry.action == action)
            .order_by(AuditEntry.id)
        ).all()
    return [tuple(r) for r in rows]


def test_patch_lot_sets_design_and_notes(service: Service) -> None:
    c, qa, rig = service.client, service.headers["qa"], service.headers["rig"]
    design_id = c.post("/api/v1/designs", json={"name": "d"}, headers=qa).json()["id"]
    assert c.post("/api/v1/lots", json={"code": "PATCH-1"}, headers=qa).status_code == 201
    r = c.patch("/api/v1/lots/PATCH-1", json={"design_id": design_id}, headers=qa)
    assert r.status_code == 200, r.text
    assert r.json()["design_id"] == design_id and r.json()["notes"] == ""
    assert c.get("/api/v1/lots/PATCH-1", headers=rig).json()["design_id"] == design_id
    r = c.patch("/api/v1/lots/PATCH-1", json={"notes": "grease batch 7"}, headers=qa)
    assert r.status_code == 200 and r.json()["notes"] == "grease batch 7"
    assert r.json()["design_id"] == design_id  # not sent: kept
    assert _audit(service, "lot.update")[-2:] == [
        ("token:test-qa", "lot:PATCH-1", {"design_id": [None, design_id]}),
        ("token:test-qa", "lot:PATCH-1", {"notes": True}),
    ]
    # The same value again changes nothing and writes no audit row.
    n = len(_audit(service, "lot.update"))
    assert (
        c.patch("/api/v1/lots/PATCH-1", json={"design_id": design_id}, headers=qa).status_code
        == 200
    )
    assert len(_audit(service, "lot.update")) == n
    # null removes the design.
    r = c.patch("/api/v1/lots/PATCH-1", json={"design_id": None}, headers=qa)
    assert r.status_code == 200 and r.json()["design_id"] is None


def test_patch_lot_refusals_say_how_to_fix(service: Service) -> None:
    c, qa, rig = service.client, service.headers["qa"], service.headers["rig"]
    assert c.post("/api/v1/lots", json={"code": "PATCH-2"}, headers=qa).status_code == 201
    r = c.patch("/api/v1/lots/NO-SUCH-LOT", json={"notes": "x"}, headers=qa)
    assert r.status_code == 404 and "POST /api/v1/lots" in r.json()["detail"]
    r = c.patch("/api/v1/lots/PATCH-2", json={"design_id": 424242}, headers=qa)
    assert r.status_code == 404
    assert (
        "design 424242 does not exist" in r.json()["detail"]
        and "POST /api/v1/designs" in r.json()["detail"]
    )
    r = c.patch("/api/v1/lots/PATCH-2", json={}, headers=qa)
    assert r.status_code == 422 and "nothing to change" in r.json()["detail"]
    r = c.patch("/api/v1/lots/PATCH-2", json={"code": "RENAMED"}, headers=qa)
    assert r.status_code == 422 and "code (body): is not a known field" in r.json()["detail"]
    r = c.patch("/api/v1/lots/PATCH-2", json={"clear_criterion": True}, headers=qa)
    assert r.status_code == 422 and "design_id" in r.json()["detail"]
    r = c.patch("/api/v1/lots/PATCH-2", json={"notes": "x"}, headers=rig)
    assert r.status_code == 403
    assert c.get("/api/v1/lots/PATCH-2", headers=qa).json()["notes"] == ""
    # The criterion from the model without a design names the PATCH that fixes it.
    r = c.put("/api/v1/lots/PATCH-2/criterion", json={"source": "model"}, headers=qa)
    assert r.status_code == 422 and "PATCH /api/v1/lots/PATCH-2" in r.json()["detail"]


def test_numbers_the_database_cannot_hold_are_422_and_change_nothing(service: Service) -> None:
    """A design_id past SQLite's INTEGER range, and a threshold of Infinity (JSON accepts it
    from Python clients), were a 500 and a stored null threshold."""
    c, qa = service.client, service.headers["qa"]
    r = c.post("/api/v1/lots", json={"code": "BIG-1", "design_id": 2**63}, headers=qa)
    assert r.status_code == 422 and "design_id" in r.json()["detail"], r.text
    assert c.get("/api/v1/lots/BIG-1", headers=qa).status_code == 404
    assert c.post("/api/v1/lots", json={"code": "BIG-1"}, headers=qa).status_code == 201
    r = c.patch("/api/v1/lots/BIG-1", json={"design_id": 10**30}, headers=qa)
    assert r.status_code == 422 and "design_id" in r.json()["detail"], r.text
    r = c.patch("/api/v1/lots/BIG-1", json={"design_id": -(10**30)}, headers=qa)
    assert r.status_code == 422 and "design_id" in r.json()["detail"], r.text
    body = b'{"reference_speed_rpm": 3000, "fault_speed_rpm": 4000, "threshold": Infinity}'
    r = c.put(
        "/api/v1/lots/BIG-1/criterion",
        content=body,
        headers={**qa, "Content-Type": "application/json"},
    )
    assert r.status_code == 422 and "threshold" in r.json()["detail"], r.text
    lot = c.get("/api/v1/lots/BIG-1", headers=qa).json()
    assert lot["criterion"] is None and lot["design_id"] is None


def test_patch_design_under_a_model_criterion_is_409_unless_cleared(service: Service) -> None:
    c, qa = service.client, service.headers["qa"]
    d1 = c.post("/api/v1/designs", json={"name": "d1"}, headers=qa).json()["id"]
    d2 = c.post("/api/v1/designs", json={"name": "d2"}, headers=qa).json()["id"]
    assert (
        c.post("/api/v1/lots", json={"code": "PATCH-3", "design_id": d1}, headers=qa).status_code
        == 201
    )
    # A criterion by hand does not depend on the design: it stays.
    r = c.put(
        "/api/v1/lots/PATCH-3/criterion",
        json={"reference_speed_rpm": 3800, "fault_speed_rpm": 4000},
        headers=qa,
    )
    assert r.status_code == 200
    r = c.patch("/api/v1/lots/PATCH-3", json={"design_id": d2}, headers=qa)
    assert r.status_code == 200 and r.json()["criterion"]["source"] == "manual"
    # As the criterion job leaves it: derived from the model of design d2.
    with session_scope(service.factory) as s:
        lots.set_criterion(
            s,
            "PATCH-3",
            reference_speed_rpm=3800,
            fault_speed_rpm=4000,
            threshold=1.0,
            source="model",
            details={"details": {}},
            actor="test",
        )
    r = c.patch("/api/v1/lots/PATCH-3", json={"design_id": d1, "notes": "kept?"}, headers=qa)
    assert r.status_code == 409, r.text
    detail = r.json()["detail"]
    assert "criterion from the model" in detail and '"clear_criterion": true' in detail
    assert '{"source": "model"}' in detail
    lot = c.get("/api/v1/lots/PATCH-3", headers=qa).json()
    assert lot["design_id"] == d2 and lot["criterion"]["source"] == "model" and lot["notes"] == ""
    # Notes alone may change under any criterion.
    assert c.patch("/api/v1/lots/PATCH-3", json={"notes": "n"}, headers=qa).status_code == 200
    r = c.patch("/api/v1/lots/PATCH-3", json={"design_id": d1, "clear_criterion": True}, headers=qa)
    assert r.status_code == 200, r.text
    assert r.json()["design_id"] == d1 and r.json()["criterion"] is None
    assert _audit(service, "lot.update")[-1][2] == {
        "criterion_cleared": True,
        "design_id": [d2, d1],
    }
    r = c.post("/api/v1/lots/PATCH-3/screen", headers=qa)
    assert r.status_code == 409 and "no criterion yet" in r.json()["detail"]


def test_patch_design_while_a_criterion_job_is_queued_is_409(service: Service) -> None:
    c, qa = service.client, service.headers["qa"]
    d1 = c.post("/api/v1/designs", json={"name": "d1"}, headers=qa).json()["id"]
    assert c.post("/api/v1/lots", json={"code": "PATCH-4"}, headers=qa).status_code == 201
    lot_id = None
    with session_scope(service.factory) as s:
        lot_id = lots.get_lot(s, "PATCH-4").id
        job = enqueue(
            s, "criterion", {"lot": "PATCH-4", "source": "model"}, actor="test", lot_id=lot_id
        )
        job.status = "running"  # as the dispatcher leaves it while it works (never picked up here)
        job_id = job.id
    r = c.patch("/api/v1/lots/PATCH-4", json={"design_id": d1}, headers=qa)
    assert r.status_code == 409 and f"/api/v1/jobs/{job_id}" in r.json()["detail"]
    with session_scope(service.factory) as s:
        s.get(Job, job_id).status = "failed"
    assert c.patch("/api/v1/lots/PATCH-4", json={"design_id": d1}, headers=qa).status_code == 200


@pytest.fixture(scope="module")
def small_lot(tmp_path_factory: pytest.TempPathFactory):
    """3 + 3 references and 6 bearings to screen, 6 speeds x 2 repeats (the model's FAST_PARAMS)."""
    return write_test_lot(tmp_path_factory.mktemp("lot") / "lot.zip", 3, 3, 6, 6, repeats=2, seed=5)


def test_screening_a_lot_with_a_design_fits_each_bearings_stiffness_factor(
    service,
    small_lot,
    tmp_path: Path,
) -> None:
    """With the lot's design, the screening job fits each bearing's stiffness factor
    to the model's curves (one batched sweep, kept for the next screening) and carries
    stiffness_factor, stiffness_factor_interval and verdict_basis beside the existing fields, in
    the JSON and the CSV; `bearing-screen screen --design` gives the same numbers offline."""
    c, qa, rig = service.client, service.headers["qa"], service.headers["rig"]
    params = params_to_json(FAST_PARAMS)
    design_id = c.post("/api/v1/designs", json={"params": params}, headers=qa).json()["id"]
    assert upload_lot(service, small_lot, "K-1")["status"] == "done"
    assert c.patch("/api/v1/lots/K-1", json={"design_id": design_id}, headers=qa).status_code == 200
    r = c.put("/api/v1/lots/K-1/criterion", json={"source": "references"}, headers=qa)
    assert service.wait_job(r.json())["status"] == "done"
    r = c.post("/api/v1/lots/K-1/screen", headers=qa)
    first = service.wait_job(r.json(), timeout=240)
    assert first["status"] == "done", first
    got = c.get("/api/v1/lots/K-1/results", headers=rig).json()
    assert got["summary"]["stiffness"]["family"]["source"] == "model"
    assert got["summary"]["stiffness"]["threshold"]["source"] == "references"
    truth = small_lot.lot
    for b in got["bearings"]:
        assert {"ratio", "ratio_uncertainty", "verdict", "rms_by_speed_rpm", "note"} <= set(b)
        lo, hi = b["stiffness_factor_interval"]
        true_factor = truth.bearing(b["serial"]).stiffness_factor
        assert (
            lo <= b["stiffness_factor"] <= hi
            and lo <= true_factor * 1.01
            and hi >= true_factor * 0.99
        )
        assert b["verdict_basis"].startswith(
            "stiffness_factor: curve fit over 6 speeds x 2 repeats"
        )
        assert b["verdict"] == ("pass" if truth.truth[b["serial"]] == NOMINAL else "fail")
    # Offline with the same design: the same factors, intervals and verdicts (the same sweep).
    design_file, params_file = tmp_path / "d.json", tmp_path / "p.json"
    design_file.write_text("{}")
    params_file.write_text(json.dumps(params))
    out = tmp_path / "k.json"
    argv = [
        "screen",
        str(small_lot.path),
        "--criterion",
        "references",
        "--design",
        str(design_file),
    ]
    argv += ["--params", str(params_file), "--workers", "1", "--json", str(out), "--quiet"]
    assert cli_main(argv) == 0
    offline = {b["serial"]: b for b in json.loads(out.read_text())["bearings"]}
    for b in got["bearings"]:
        o = offline[b["serial"]]
        assert (o["verdict"], o["verdict_basis"]) == (b["verdict"], b["verdict_basis"])
        assert o["stiffness_factor"] == pytest.approx(b["stiffness_factor"], rel=1e-9)
        assert o["stiffness_factor_interval"] == pytest.approx(
            b["stiffness_factor_interval"], rel=1e-9
        )
    # The CSV carries the new columns beside the old ones.
    text = c.get("/api/v1/lots/K-1/results", headers=rig | {"Accept": "text/csv"}).text
    rows = {row["serial"]: row for row in csv.DictReader(io.StringIO(text))}
    for b in got["bearings"]:
        row = rows[b["serial"]]
        assert (
            float(row["stiffness_factor"]) == b["stiffness_factor"]
            and row["verdict"] == b["verdict"]
        )
        assert (
            row["stiffness_factor_interval"].startswith("[")
            and row["verdict_basis"] == b["verdict_basis"]
        )
        assert float(row["ratio"]) == b["ratio"]
    # The report shows the factor beside R, its figure, and which rules.
    html = c.get("/api/v1/lots/K-1/report", headers=rig).text
    assert 'id="report-stiffness"' in html and "k/k_b [95 % interval]" in html
    assert "Which rules" in html and "R says" in html and "by k" in html
    # Screening again reuses the sweep (kept per design, speeds and band in the worker process).
    r = c.post("/api/v1/lots/K-1/screen", headers=qa)
    again = service.wait_job(r.json())
    assert again["status"] == "done"
    assert c.get("/api/v1/lots/K-1/results", headers=rig).json()["bearings"] == got["bearings"]
