"""Against a live ``bearing-screen serve`` (uvicorn subprocess on a free loopback port):
16 concurrent rigs on one database, and kill -9 in the middle of work."""

from __future__ import annotations

import hashlib
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from sqlalchemy import select

from app.core.db import make_engine, make_sessionmaker, session_scope
from app.core.models import Bearing, Blob, Recording
from app.jobs import service as jobs
from tests.pg import database_url_for
from tests.servers import cli, start_server, stop_server

CLIENTS = 16
PER_CLIENT = 6
F32 = {"Content-Type": "application/octet-stream"}


def _token(data_dir: Path, role: str = "qa") -> dict[str, str]:
    out = cli(data_dir, "token", "create", "--role", role, "--name", f"live-{role}")
    assert out.returncode == 0, out.stderr
    return {"Authorization": f"Bearer {out.stdout.strip().splitlines()[-1]}"}


def _stored(data: Path) -> tuple[list[tuple], list[str]]:
    """(serial, speed, sha256) of every recording, and every blob's sha256."""
    factory = make_sessionmaker(make_engine(database_url_for(data)))
    with session_scope(factory, read_only=True) as s:
        rows = s.execute(
            select(Bearing.serial, Recording.speed_rpm, Recording.sha256).join(
                Bearing, Bearing.id == Recording.bearing_id
            )
        )
        return [tuple(row) for row in rows], list(s.scalars(select(Blob.sha256)))


def test_sixteen_concurrent_rigs_store_every_upload_exactly_once(tmp_path: Path) -> None:
    data = tmp_path / "data"
    server = start_server(data)
    try:
        qa = _token(data)
        rig = _token(data, "rig")
        with httpx.Client(base_url=server.url, timeout=60) as c:
            assert c.post("/api/v1/lots", json={"code": "LIVE"}, headers=qa).status_code == 201
            for i in range(CLIENTS):
                assert (
                    c.post(
                        "/api/v1/lots/LIVE/bearings", json={"serial": f"B{i:02d}"}, headers=rig
                    ).status_code
                    == 201
                )
        results: list[tuple[int, int, str, int, dict]] = []
        errors: list[BaseException] = []
        lock = threading.Lock()
        start = threading.Barrier(CLIENTS)

        def rig_client(i: int) -> None:
            try:
                rng = np.random.default_rng(i)
                bodies = [
                    rng.normal(size=65_536).astype("<f4").tobytes() for _ in range(PER_CLIENT)
                ]
                with httpx.Client(base_url=server.url, timeout=120) as c:
                    start.wait()
                    for k, body in enumerate([*bodies, bodies[0]]):  # the last one is a resend
                        speed = 3000 + 100 * (k % PER_CLIENT)
                        r = c.post(
                            f"/api/v1/lots/LIVE/bearings/B{i:02d}/recordings?speed_rpm={speed}"
                            f"&sample_rate_hz=25600",
                            content=body,
                            headers=rig | F32,
                        )
                        with lock:
                            results.append(
                                (
                                    i,
                                    speed,
                                    hashlib.sha256(body).hexdigest(),
                                    r.status_code,
                                    r.json(),
                                )
                            )
            except BaseException as exc:  # noqa: BLE001
                errors.append(exc)

        threads = [threading.Thread(target=rig_client, args=(i,)) for i in range(CLIENTS)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert not errors, errors
        codes = [code for *_, code, _ in results]
        assert codes.count(201) == CLIENTS * PER_CLIENT and codes.count(200) == CLIENTS, codes
        for _i, _speed, sha, _code, body in results:
            assert body["sha256"] == sha
        # Every accepted upload is in the database exactly once, with its bytes on disk.
        rows, blobs = _stored(data)
        assert len(rows) == len(set(rows)) == CLIENTS * PER_CLIENT
        accepted = {
            (f"B{i:02d}", float(speed), sha) for i, speed, sha, code, _ in results if code == 201
        }
        assert set(rows) == accepted
        for sha in blobs:
            path = data / "raw" / sha[:2] / sha[2:4] / sha
            assert hashlib.sha256(path.read_bytes()).hexdigest() == sha
        assert len(blobs) == CLIENTS * PER_CLIENT
        ids = [body["id"] for *_, code, body in results if code == 200]
        assert len(ids) == CLIENTS  # the resends answered with the existing ids
        assert "database is locked" not in server.log()
    finally:
        stop_server(server)


@pytest.fixture
def diagnostic(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("BEARING_SCREEN_DIAGNOSTIC_TASKS", "1")


def test_kill9_keeps_accepted_uploads_and_requeues_running_jobs(
    tmp_path: Path, diagnostic: None
) -> None:
    data = tmp_path / "data"
    server = start_server(data)
    qa = _token(data)
    body = np.random.default_rng(9).normal(size=100_000).astype("<f4").tobytes()
    with httpx.Client(base_url=server.url, timeout=60) as c:
        assert c.post("/api/v1/lots", json={"code": "K9"}, headers=qa).status_code == 201
        assert (
            c.post("/api/v1/lots/K9/bearings", json={"serial": "B1"}, headers=qa).status_code == 201
        )
        r = c.post(
            "/api/v1/lots/K9/bearings/B1/recordings?speed_rpm=3815&sample_rate_hz=25600",
            content=body,
            headers=qa | F32,
        )
        assert r.status_code == 201
        rec = r.json()
    # A long job, picked up by the live server's dispatcher.
    factory = make_sessionmaker(make_engine(database_url_for(data)))
    with session_scope(factory) as s:
        job_id = jobs.enqueue(s, "diagnostic.sleep", {"seconds": 3.0, "steps": 30}, actor="test").id
    with httpx.Client(base_url=server.url, timeout=10) as c:
        deadline = time.monotonic() + 30
        while (j := c.get(f"/api/v1/jobs/{job_id}", headers=qa).json())["progress"] <= 0:
            assert time.monotonic() < deadline, j
            time.sleep(0.05)
        assert j["status"] == "running"
    server.kill9()  # the server and its worker, mid-job, without any clean-up

    server = start_server(data)
    try:
        with httpx.Client(base_url=server.url, timeout=60) as c:
            got = c.get(f"/api/v1/recordings/{rec['id']}", headers=qa)
            assert got.status_code == 200 and got.json()["sha256"] == rec["sha256"]
            assert c.get(f"/api/v1/recordings/{rec['id']}/raw", headers=qa).content == body
            deadline = time.monotonic() + 60
            while (j := c.get(f"/api/v1/jobs/{job_id}", headers=qa).json())["status"] not in (
                "done",
                "failed",
            ):
                assert time.monotonic() < deadline, j
                time.sleep(0.1)
            assert j["status"] == "done" and j["attempts"] == 2, j
            # Re-sending the accepted upload after the crash: the same recording, not a new one.
            again = c.post(
                "/api/v1/lots/K9/bearings/B1/recordings?speed_rpm=3815&sample_rate_hz=25600",
                content=body,
                headers=qa | F32,
            )
            assert again.status_code == 200 and again.json()["id"] == rec["id"]
    finally:
        stop_server(server)
