"""What the lots tests share: a simulated lot zip uploaded and ingested.

A helper module, not a test module: the tests import it, never each other.
"""

from __future__ import annotations

from typing import Any

from app.simulation import LotZip
from tests.servers import Service


def upload_lot(service: Service, lot: LotZip, code: str) -> dict[str, Any]:
    """Lot ``code`` made by QA, the simulated zip posted by QA too (it holds reference
    bearings, which a rig token may not add); the finished ingest job."""
    c, qa = service.client, service.headers["qa"]
    assert c.post("/api/v1/lots", json={"code": code}, headers=qa).status_code == 201
    r = c.post(
        f"/api/v1/lots/{code}/uploads",
        content=lot.path.read_bytes(),
        headers=qa | {"Content-Type": "application/zip"},
    )
    assert r.status_code == 202, r.text
    return service.wait_job(r.json(), timeout=120)
