"""Lots over HTTP: the results' content negotiation and the criterion's early refusals."""

from __future__ import annotations

import numpy as np
import pytest

from app.lots.router import wants_csv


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


def test_results_json_wins_when_preferred(service) -> None:  # noqa: ANN001
    c, qa = service.client, service.headers["qa"]
    assert c.post("/api/v1/lots", json={"code": "NEG-1"}, headers=qa).status_code == 201
    assert c.post("/api/v1/lots/NEG-1/bearings", json={"serial": "B1"}, headers=qa).status_code == 201
    samples = np.random.default_rng(3).normal(size=4096).astype("<f4").tobytes()
    for speed in (3800, 4000):
        r = c.post(f"/api/v1/lots/NEG-1/bearings/B1/recordings?speed_rpm={speed}&sample_rate_hz=10000",
                   content=samples, headers=qa | {"Content-Type": "application/octet-stream"})
        assert r.status_code == 201, r.text
    r = c.put("/api/v1/lots/NEG-1/criterion", json={"reference_speed_rpm": 3800, "fault_speed_rpm": 4000},
              headers=qa)
    assert r.status_code == 200, r.text
    job = c.post("/api/v1/lots/NEG-1/screen", headers=qa).json()
    assert service.wait_job(job)["status"] == "done"
    r = c.get("/api/v1/lots/NEG-1/results", headers=qa | {"Accept": "application/json, text/csv;q=0.1"})
    assert r.headers["content-type"].startswith("application/json") and r.json()["bearings"][0]["serial"] == "B1"
    r = c.get("/api/v1/lots/NEG-1/results", headers=qa | {"Accept": "text/csv"})
    assert r.headers["content-type"].startswith("text/csv") and r.text.startswith("serial,")


def test_criterion_from_references_without_references_is_422_not_a_failed_job(service) -> None:  # noqa: ANN001
    c, qa = service.client, service.headers["qa"]
    assert c.post("/api/v1/lots", json={"code": "NOREF"}, headers=qa).status_code == 201
    assert c.post("/api/v1/lots/NOREF/bearings", json={"serial": "N1", "role": "reference",
                                                     "grease_fraction": 1.0}, headers=qa).status_code == 201
    before = service.snapshot()
    r = c.put("/api/v1/lots/NOREF/criterion", json={"source": "model"}, headers=qa)
    assert r.status_code == 422 and "design_id" in r.json()["detail"]
    r = c.put("/api/v1/lots/NOREF/criterion", json={"source": "references"}, headers=qa)
    assert r.status_code == 409 and "no recordings yet" in r.json()["detail"], r.text
    assert "/api/v1/lots/NOREF/uploads" in r.json()["detail"]
    samples = np.random.default_rng(4).normal(size=4096).astype("<f4").tobytes()
    r = c.post("/api/v1/lots/NOREF/bearings/N1/recordings?speed_rpm=3800&sample_rate_hz=10000",
               content=samples, headers=qa | {"Content-Type": "application/octet-stream"})
    assert r.status_code == 201, r.text
    before = service.snapshot()
    r = c.put("/api/v1/lots/NOREF/criterion", json={"source": "references"}, headers=qa)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert detail.startswith("source:") and "1 nominal and 0 under-lubricated" in detail
    assert "/api/v1/lots/NOREF/bearings" in detail and "--" not in detail  # API words, no CLI flags
    assert service.snapshot() == before  # no job queued
