"""A recording that names a new bearing (``bearing_role``): the bearing is made in the
recording's own transaction, so a refused upload leaves no bearing and no row; and the
201's ``measured_at`` is the same ISO 8601 text (``+00:00``) as a later GET."""

from __future__ import annotations

import numpy as np
import pytest

from tests.app.recordings.samples import FS, csv_bytes, make_lot, sample_signal
from tests.servers import Service

CSV = {"Content-Type": "text/csv"}
BASE = "/api/v1/lots/R1/bearings"


@pytest.fixture(scope="module")
def lot(service: Service):
    return make_lot(service)


def _nan_csv() -> bytes:
    x = sample_signal(seed=6).astype(float)
    x[100] = np.nan
    return csv_bytes(x)


def test_a_refused_upload_for_a_new_serial_leaves_no_bearing(lot) -> None:
    c, rig = lot.client, lot.headers["rig"]
    before = lot.snapshot()
    r = c.post(
        f"{BASE}/B0900/recordings?speed_rpm=3800&sample_rate_hz={FS}&bearing_role=unknown",
        content=_nan_csv(),
        headers={**rig, **CSV},
    )
    assert r.status_code == 422, r.text
    assert "NaN" in r.json()["detail"] or "finite" in r.json()["detail"]
    assert lot.snapshot() == before
    assert c.get(f"{BASE}/B0900", headers=rig).status_code == 404
    lot_json = c.get("/api/v1/lots/R1", headers=rig).json()
    assert lot_json["bearings"] == 1  # B1 alone


def test_a_good_upload_makes_the_bearing_with_its_role(lot) -> None:
    c, rig = lot.client, lot.headers["rig"]
    r = c.post(
        f"{BASE}/R0901/recordings?speed_rpm=3800&sample_rate_hz={FS}"
        "&bearing_role=reference&grease_fraction=0.5",
        content=csv_bytes(sample_signal(seed=11)),
        headers={**rig, **CSV},
    )
    assert r.status_code == 201, r.text
    b = c.get(f"{BASE}/R0901", headers=rig).json()
    assert (b["role"], b["grease_fraction"], len(b["recordings"])) == ("reference", 0.5, 1)
    # The bearing exists now: the role is not asked again, a second recording joins it.
    r = c.post(
        f"{BASE}/R0901/recordings?speed_rpm=3900&sample_rate_hz={FS}&bearing_role=unknown",
        content=csv_bytes(sample_signal(seed=12)),
        headers={**rig, **CSV},
    )
    assert r.status_code == 201, r.text
    assert c.get(f"{BASE}/R0901", headers=rig).json()["role"] == "reference"


@pytest.mark.parametrize(
    ("query", "word"),
    [
        ("bearing_role=reference", "grease_fraction"),
        ("bearing_role=unknown&grease_fraction=0.5", "grease_fraction"),
        ("grease_fraction=0.5", "bearing_role"),
        ("bearing_role=maybe", "bearing_role"),
    ],
)
def test_a_bad_new_bearing_is_refused_before_anything_is_written(lot, query, word) -> None:
    c, rig = lot.client, lot.headers["rig"]
    before = lot.snapshot()
    r = c.post(
        f"{BASE}/B0902/recordings?speed_rpm=3800&sample_rate_hz={FS}&{query}",
        content=csv_bytes(sample_signal(seed=13)),
        headers={**rig, **CSV},
    )
    assert r.status_code == 422, r.text
    assert word in r.json()["detail"]
    assert lot.snapshot() == before


def test_without_bearing_role_an_unknown_serial_is_still_a_404(lot) -> None:
    r = lot.client.post(
        f"{BASE}/B0903/recordings?speed_rpm=3800&sample_rate_hz={FS}",
        content=csv_bytes(sample_signal(seed=14)),
        headers={**lot.headers["rig"], **CSV},
    )
    assert r.status_code == 404 and "B0903" in r.json()["detail"], r.text


@pytest.mark.parametrize(
    "sent", ["2026-01-02T03:04:05", "2026-01-02T03:04:05Z", "2026-01-02T05:04:05+02:00"]
)
def test_measured_at_is_the_same_iso_text_in_the_201_and_the_get(lot, sent) -> None:
    c, rig = lot.client, lot.headers["rig"]
    seed = 20 + len(sent)
    r = c.post(
        f"{BASE}/B1/recordings",
        params={"speed_rpm": 3700 + seed, "sample_rate_hz": FS, "measured_at": sent},
        content=csv_bytes(sample_signal(seed=seed)),
        headers={**rig, **CSV},
    )
    assert r.status_code == 201, r.text
    posted = r.json()["measured_at"]
    assert posted == "2026-01-02T03:04:05+00:00"
    got = c.get(f"/api/v1/recordings/{r.json()['id']}", headers=rig).json()["measured_at"]
    assert got == posted
