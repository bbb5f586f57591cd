"""The service's verdicts equal the offline ``bearing-screen screen`` on the same simulated lot."""

from __future__ import annotations

import json

import pytest

from app import screen_cli
from tests.lotgen import NOMINAL, simulate_lot


@pytest.fixture(scope="module")
def lot(tmp_path_factory):  # noqa: ANN001, ANN201
    """4 + 4 references and 16 bearings to screen, 6 speeds x 2 repeats, in every file format."""
    return simulate_lot(tmp_path_factory.mktemp("lot") / "lot.zip", 4, 4, 10, 6, repeats=2, seed=3)


def _offline(lot, tmp_path, *args: str) -> dict:  # noqa: ANN001
    out = tmp_path / "offline.json"
    assert screen_cli.main_for_test([str(lot.path), *args, "--json", str(out), "--quiet"]) == 0
    return json.loads(out.read_text())


def _compare(service_json: dict, offline: dict) -> None:
    assert set(service_json) == {"criterion", "bearings", "summary"}
    sc, oc = service_json["criterion"], offline["criterion"]
    for key in ("reference_speed_rpm", "fault_speed_rpm", "threshold", "source", "description"):
        assert sc[key] == oc[key], key
    s_b = {b["serial"]: b for b in service_json["bearings"]}
    o_b = {b["serial"]: b for b in offline["bearings"]}
    assert set(s_b) == set(o_b)
    for serial, ob in o_b.items():
        sb = s_b[serial]
        assert sb["verdict"] == ob["verdict"], serial
        assert sb["role"] == ob["role"]
        assert sb["ratio"] == pytest.approx(ob["ratio"], rel=1e-6), serial
    ss, os_ = service_json["summary"], offline["summary"]
    assert ss["counts"] == os_["counts"]
    assert ss["pass_rate"] == pytest.approx(os_["pass_rate"])
    assert ss["problems"] == os_["problems"] == []


def test_service_verdicts_equal_offline_screen(service, lot, tmp_path) -> None:  # noqa: ANN001
    c, qa, rig = service.client, service.headers["qa"], service.headers["rig"]
    assert c.post("/api/v1/lots", json={"code": "SIM-1"}, headers=qa).status_code == 201
    r = c.post("/api/v1/lots/SIM-1/uploads", content=lot.path.read_bytes(),
               headers=rig | {"Content-Type": "application/zip"})
    assert r.status_code == 202, r.text
    ingest = service.wait_job(r.json(), timeout=120)
    assert ingest["status"] == "done", ingest
    assert ingest["result"]["recordings_created"] == lot.n_recordings and ingest["result"]["errors"] == []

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

    # CSV: the same rows as `bearing-screen screen --csv`.
    csv = c.get("/api/v1/lots/SIM-1/results", headers=rig | {"Accept": "text/csv"})
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    offline_csv = tmp_path / "offline.csv"
    assert screen_cli.main_for_test([str(lot.path), "--criterion", "references", "--csv",
                                     str(offline_csv), "--quiet"]) == 0
    s_rows = sorted(csv.text.strip().splitlines()[1:])
    o_rows = sorted(offline_csv.read_text().strip().splitlines()[1:])
    assert csv.text.splitlines()[0] == offline_csv.read_text().splitlines()[0]
    assert [r.split(",")[0::5] for r in s_rows] == [r.split(",")[0::5] for r in o_rows]  # serial, verdict

    lot_view = c.get("/api/v1/lots/SIM-1", headers=rig).json()
    assert lot_view["status"] == "screened" and lot_view["criterion"]["source"] == "references"
    assert lot_view["summary"]["counts"] == got.json()["summary"]["counts"]
    bearing = c.get(f"/api/v1/lots/SIM-1/bearings/{next(iter(lot.truth))}", headers=rig).json()
    assert bearing["result"]["verdict"] in ("pass", "fail")

    # A criterion by hand, the same as the offline --reference-speed/--fault-speed.
    ref, fault = got.json()["criterion"]["reference_speed_rpm"], got.json()["criterion"]["fault_speed_rpm"]
    r = c.put("/api/v1/lots/SIM-1/criterion",
              json={"reference_speed_rpm": ref, "fault_speed_rpm": fault, "threshold": 1.05}, headers=qa)
    assert r.status_code == 200 and r.json()["criterion"]["source"] == "manual"
    assert service.wait_job(c.post("/api/v1/lots/SIM-1/screen", headers=qa).json())["status"] == "done"
    _compare(c.get("/api/v1/lots/SIM-1/results", headers=rig).json(),
             _offline(lot, tmp_path, "--reference-speed", f"{ref:g}", "--fault-speed", f"{fault:g}",
                      "--threshold", "1.05"))
