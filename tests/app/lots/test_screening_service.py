"""The service's verdicts equal the offline ``bearing-screen screen`` on the same simulated lot."""

from __future__ import annotations

import json
import statistics
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from app.cli import main as cli_main
from app.simulation import FAST_PARAMS, NOMINAL, write_test_lot
from engine.design import BearingDesign
from engine.dynamics import params_to_json
from engine.screening import (
    CriterionError,
    Measurement,
    criterion_from_model,
    criterion_from_references,
    manual_criterion,
    screen,
)
from tests.app.lots.helpers import upload_lot
from tests.servers import Service


@pytest.fixture(scope="module")
def lot(tmp_path_factory: pytest.TempPathFactory):
    """4 + 4 references and 16 bearings to screen, 6 speeds x 2 repeats, in every file format."""
    return write_test_lot(
        tmp_path_factory.mktemp("lot") / "lot.zip", 4, 4, 10, 6, repeats=2, seed=3
    )


def _offline(lot, tmp_path: Path, *args: str) -> dict:
    out = tmp_path / "offline.json"
    assert cli_main(["screen", str(lot.path), *args, "--json", str(out), "--quiet"]) == 0
    return json.loads(out.read_text())


def _compare(service_json: dict, offline: dict) -> None:
    assert set(service_json) == {"criterion", "bearings", "summary"}
    sc, oc = service_json["criterion"], offline["criterion"]
    for key in (
        "reference_speed_rpm",
        "fault_speed_rpm",
        "threshold",
        "source",
        "description",
        "band_hz",
    ):
        assert sc[key] == oc[key], key
    s_b = {b["serial"]: b for b in service_json["bearings"]}
    o_b = {b["serial"]: b for b in offline["bearings"]}
    assert set(s_b) == set(o_b)
    for serial, ob in o_b.items():
        sb = s_b[serial]
        assert sb["verdict"] == ob["verdict"], serial
        assert sb["role"] == ob["role"]
        assert sb["ratio"] == pytest.approx(ob["ratio"], rel=1e-6), serial
        assert set(sb["rms_by_speed_rpm"]) == set(ob["rms_by_speed_rpm"]), serial
        for speed, value in ob["rms_by_speed_rpm"].items():
            assert sb["rms_by_speed_rpm"][speed] == pytest.approx(value, rel=1e-6), (serial, speed)
    ss, os_ = service_json["summary"], offline["summary"]
    assert ss["counts"] == os_["counts"]
    assert ss["pass_rate"] == pytest.approx(os_["pass_rate"])
    assert ss["problems"] == os_["problems"] == []


def _screened(service: Service, code: str) -> None:
    """Screen lot ``code`` (a job) and wait until it is done."""
    r = service.client.post(f"/api/v1/lots/{code}/screen", headers=service.headers["qa"])
    assert service.wait_job(r.json())["status"] == "done"


def _csv_equals_offline(service: Service, lot, tmp_path: Path, code: str) -> None:
    """The results CSV of the service has the rows of `bearing-screen screen --csv`."""
    rig = service.headers["rig"]
    csv = service.client.get(f"/api/v1/lots/{code}/results", headers=rig | {"Accept": "text/csv"})
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    offline_csv = tmp_path / "offline.csv"
    argv = ["screen", str(lot.path), "--criterion", "references", "--csv", str(offline_csv)]
    assert cli_main([*argv, "--quiet"]) == 0
    s_rows = sorted(csv.text.strip().splitlines()[1:])
    o_rows = sorted(offline_csv.read_text().strip().splitlines()[1:])
    assert csv.text.splitlines()[0] == offline_csv.read_text().splitlines()[0]
    # Every cell, rms included: ingest's features and the offline rms are one summation
    # (engine.signals._mean_square), so they agree to the last digit.
    assert s_rows == o_rows


def test_service_verdicts_equal_offline_screen(service: Service, lot, tmp_path: Path) -> None:
    c, qa, rig = service.client, service.headers["qa"], service.headers["rig"]
    ingest = upload_lot(service, lot, "SIM-1")
    assert ingest["status"] == "done", ingest
    assert (
        ingest["result"]["recordings_created"] == lot.n_recordings
        and ingest["result"]["errors"] == []
    )

    # The rig may read the lot, but not screen it.
    assert c.post("/api/v1/lots/SIM-1/screen", headers=rig).status_code == 403
    r = c.post("/api/v1/lots/SIM-1/screen", headers=qa)
    assert r.status_code == 409 and "criterion" in r.json()["detail"]

    r = c.put("/api/v1/lots/SIM-1/criterion", json={"source": "references"}, headers=qa)
    assert r.status_code == 202
    crit = service.wait_job(r.json())
    assert crit["status"] == "done", crit
    r = c.post("/api/v1/lots/SIM-1/screen", headers=qa)
    assert r.status_code == 202
    done = service.wait_job(r.json())
    assert done["status"] == "done", done

    got = c.get("/api/v1/lots/SIM-1/results", headers=rig)
    assert got.status_code == 200 and got.headers["content-type"].startswith("application/json")
    _compare(got.json(), _offline(lot, tmp_path, "--criterion", "references"))
    # And the truth: nominal bearings pass, under-lubricated ones fail.
    verdicts = {b["serial"]: b["verdict"] for b in got.json()["bearings"]}
    assert verdicts == {s: "pass" if t == NOMINAL else "fail" for s, t in lot.truth.items()}

    _csv_equals_offline(service, lot, tmp_path, "SIM-1")

    lot_view = c.get("/api/v1/lots/SIM-1", headers=rig).json()
    assert lot_view["status"] == "screened" and lot_view["criterion"]["source"] == "references"
    assert lot_view["summary"]["counts"] == got.json()["summary"]["counts"]
    bearing = c.get(f"/api/v1/lots/SIM-1/bearings/{next(iter(lot.truth))}", headers=rig).json()
    assert bearing["result"]["verdict"] in ("pass", "fail")

    # A criterion by hand, the same as the offline --reference-speed/--fault-speed.
    ref, fault = (
        got.json()["criterion"]["reference_speed_rpm"],
        got.json()["criterion"]["fault_speed_rpm"],
    )
    r = c.put(
        "/api/v1/lots/SIM-1/criterion",
        json={"reference_speed_rpm": ref, "fault_speed_rpm": fault, "threshold": 1.05},
        headers=qa,
    )
    assert r.status_code == 200 and r.json()["criterion"]["source"] == "manual"
    _screened(service, "SIM-1")
    _compare(
        c.get("/api/v1/lots/SIM-1/results", headers=rig).json(),
        _offline(
            lot,
            tmp_path,
            "--reference-speed",
            f"{ref:g}",
            "--fault-speed",
            f"{fault:g}",
            "--threshold",
            "1.05",
        ),
    )


BAND_HZ = [400.0, 3000.0]
"""A measurement band inside the lot's 10 kHz recordings (Nyquist 5 kHz)."""


def _plain_rms_by_speed(service: Service, code: str, serial: str) -> dict[str, list[float]]:
    """speed -> the plain rms stored at ingest of each of the bearing's recordings."""
    bearing = service.client.get(
        f"/api/v1/lots/{code}/bearings/{serial}", headers=service.headers["rig"]
    ).json()
    plain: dict[str, list[float]] = {}
    for rec in bearing["recordings"]:
        plain.setdefault(f"{rec['speed_rpm']:g}", []).append(rec["rms_m_s2"])
    return plain


def _add_slow_bearing(service: Service, code: str, ref: float, fault: float) -> None:
    """Bearing SLOW1 with a recording at s_ref too slow for the band and one at s_fault fine."""
    c, rig = service.client, service.headers["rig"]
    assert (
        c.post(f"/api/v1/lots/{code}/bearings", json={"serial": "SLOW1"}, headers=rig).status_code
        == 201
    )
    samples = np.random.default_rng(5).normal(size=4000).astype("<f4").tobytes()
    for speed, rate in ((ref, 4000), (fault, 10000)):  # s_ref too slow, s_fault fine
        r = c.post(
            f"/api/v1/lots/{code}/bearings/SLOW1/recordings?speed_rpm={speed:g}&sample_rate_hz={rate}",
            content=samples,
            headers=rig | {"Content-Type": "application/octet-stream"},
        )
        assert r.status_code == 201, r.text


def test_model_band_measured_rms_service_equals_offline(
    service: Service, lot, tmp_path: Path
) -> None:
    """With a model whose params set band_hz, the measured rms are taken in that band
    (docs/MODEL.md section 4: simulated and measured rms compare like with like) by the offline
    screen and by the service alike (the one engine.screening.measurement_rms), so the
    criterion, every rms, ratio and verdict agree."""
    c, qa, rig = service.client, service.headers["qa"], service.headers["rig"]
    params = {**params_to_json(FAST_PARAMS), "band_hz": BAND_HZ}
    design_id = c.post("/api/v1/designs", json={"params": params}, headers=qa).json()["id"]
    assert upload_lot(service, lot, "BAND-1")["status"] == "done"
    assert (
        c.patch("/api/v1/lots/BAND-1", json={"design_id": design_id}, headers=qa).status_code == 200
    )
    r = c.put("/api/v1/lots/BAND-1/criterion", json={"source": "model"}, headers=qa)
    assert r.status_code == 202, r.text
    crit = service.wait_job(r.json(), timeout=240)
    assert crit["status"] == "done", crit
    assert crit["result"]["criterion"]["band_hz"] == BAND_HZ
    _screened(service, "BAND-1")
    got = c.get("/api/v1/lots/BAND-1/results", headers=rig).json()
    assert got["criterion"]["source"] == "model" and got["criterion"]["band_hz"] == BAND_HZ
    assert "rms in 400-3000 Hz" in got["criterion"]["description"]

    design_file, params_file = tmp_path / "d.json", tmp_path / "p.json"
    design_file.write_text("{}")
    params_file.write_text(json.dumps(params))
    offline = _offline(
        lot,
        tmp_path,
        "--criterion",
        "model",
        "--design",
        str(design_file),
        "--params",
        str(params_file),
        "--workers",
        "1",
    )
    _compare(got, offline)

    # The band is really applied: each median rms is below that of the plain rms stored at ingest.
    serial = next(iter(lot.truth))
    plain = _plain_rms_by_speed(service, "BAND-1", serial)
    banded = next(b for b in got["bearings"] if b["serial"] == serial)["rms_by_speed_rpm"]
    assert set(banded) == set(plain)
    assert all(banded[v] < statistics.median(plain[v]) for v in banded), (banded, plain)  # medians

    # A criterion by hand compares measured with measured: plain rms again, as offline.
    ref, fault = got["criterion"]["reference_speed_rpm"], got["criterion"]["fault_speed_rpm"]
    r = c.put(
        "/api/v1/lots/BAND-1/criterion",
        json={"reference_speed_rpm": ref, "fault_speed_rpm": fault},
        headers=qa,
    )
    assert r.status_code == 200 and r.json()["criterion"]["band_hz"] is None
    _screened(service, "BAND-1")
    _compare(
        c.get("/api/v1/lots/BAND-1/results", headers=rig).json(),
        _offline(lot, tmp_path, "--reference-speed", f"{ref:g}", "--fault-speed", f"{fault:g}"),
    )

    # A recording too slow for the band cannot be measured in it: left out and listed (as offline
    # lists it), its bearing incomplete; the rest of the lot is screened.
    _add_slow_bearing(service, "BAND-1", ref, fault)
    r = c.put("/api/v1/lots/BAND-1/criterion", json={"source": "model"}, headers=qa)
    assert service.wait_job(r.json(), timeout=240)["status"] == "done"
    _screened(service, "BAND-1")
    again = c.get("/api/v1/lots/BAND-1/results", headers=rig).json()
    slow = next(b for b in again["bearings"] if b["serial"] == "SLOW1")
    assert slow["verdict"] == "incomplete"
    problems = [p for p in again["summary"]["problems"] if "SLOW1" in p["message"]]
    assert len(problems) == 1 and problems[0]["column"] == "sample_rate_hz"
    assert f"at {ref:g} rpm" in problems[0]["message"]
    assert "needs a sample rate above 6000 Hz, the recording has 4000 Hz" in problems[0]["message"]
    others = {b["serial"]: b["verdict"] for b in again["bearings"] if b["serial"] != "SLOW1"}
    assert others == {b["serial"]: b["verdict"] for b in got["bearings"]}


def test_screening_refuses_rms_taken_in_another_band() -> None:
    """The band travels with the rms and the criterion: mixing plain and band rms is refused
    by name, not screened into verdicts that compare unlike with like."""

    plain = [Measurement("A", "unknown", None, v, 1, r) for v, r in ((3815.0, 2.0), (3960.0, 1.0))]
    banded = [
        Measurement("B", "unknown", None, v, 1, r, band_hz=(400, 3000))
        for v, r in ((3815.0, 2.0), (3960.0, 1.0))
    ]
    assert banded[0].band_hz == (400.0, 3000.0)
    assert screen(plain, manual_criterion(3815, 3960)).bearings[0].verdict == "pass"
    with pytest.raises(ValueError, match=r"plain \(no band\), but rms in 400-3000 Hz"):
        screen(plain + banded, manual_criterion(3815, 3960))
    refs = [
        Measurement(s, "reference", g, v, 1, r, band_hz=(400, 3000))
        for s, g, peak in (("N", 1.0, 3815.0), ("F", 0.5, 3960.0))
        for v, r in (
            (3815.0, 2.0 if peak == 3815.0 else 1.0),
            (3960.0, 2.0 if peak == 3960.0 else 1.0),
        )
    ]
    crit = criterion_from_references(refs)
    assert crit.band_hz == (400.0, 3000.0) and crit.to_json()["band_hz"] == [400.0, 3000.0]
    assert {b.verdict for b in screen(refs, crit).bearings} == {"pass", "fail"}

    with pytest.raises(
        CriterionError, match=r"model's rms is in 400-3000 Hz .* but measured rms plain"
    ):
        criterion_from_model(plain, BearingDesign(), replace(FAST_PARAMS, band=(400.0, 3000.0)))
