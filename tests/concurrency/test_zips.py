"""The same lot zip uploaded twice at once: both jobs end done, every recording is stored
once, and the bearings they make are made once.

Against a live ``bearing-screen serve`` with two job workers (the two jobs run at the
same time) on the run's database. On PostgreSQL the second job used to fail with
``UniqueViolation uq_bearings_lot_serial``.
"""

from __future__ import annotations

import threading
from pathlib import Path

import httpx

from tests.concurrency.helpers import ZIP, token, wait_jobs
from tests.lot_zips import lot_zip
from tests.servers import start_server, stop_server


def test_identical_zips_uploaded_at_once_both_succeed(tmp_path: Path) -> None:
    data = tmp_path / "data"
    server = start_server(data, env={"BEARING_SCREEN_WORKERS": "2"})
    try:
        qa = token(data)
        with httpx.Client(base_url=server.url, timeout=30) as c:
            assert c.post("/api/v1/lots", json={"code": "ZZ"}, headers=qa).status_code == 201
        body = lot_zip(n_bearings=6, speeds=(3700.0, 3800.0, 3900.0))
        answers: list = [None, None]
        start = threading.Barrier(2)

        def upload(i: int) -> None:
            with httpx.Client(base_url=server.url, timeout=60) as c:
                start.wait()
                answers[i] = c.post("/api/v1/lots/ZZ/uploads", content=body, headers=qa | ZIP)

        threads = [threading.Thread(target=upload, args=(i,)) for i in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert [r.status_code for r in answers] == [202, 202], [r.text for r in answers]
        jobs = wait_jobs(server.url, [r.json()["id"] for r in answers], qa)
        print("two identical zips:", [(j["status"], j["result"]) for j in jobs])
        assert [j["status"] for j in jobs] == ["done", "done"], jobs
        results = [j["result"] for j in jobs]
        assert sum(r["recordings_created"] for r in results) == 18
        assert all(r["recordings_created"] + r["duplicates"] == 18 for r in results)
        assert sum(r["bearings_created"] for r in results) == 6
        assert all(r["refused"] == 0 for r in results), results
        with httpx.Client(base_url=server.url, timeout=30) as c:
            lot = c.get("/api/v1/lots/ZZ", headers=qa).json()
        assert lot["recordings"] == 18 and lot["bearings"] == 6, lot
    finally:
        stop_server(server)
