"""Two ``bearing-screen serve`` processes on one database and one data directory.

- 16 clients at once, alternating between the two: twelve post different recordings
  to one bearing and speed without a repeat (and resend one), four upload the same lot
  zip. Afterwards every repeat is unique, nothing is duplicated or lost, and every job
  ran exactly once (attempts 1, and the zip's recordings counted once in all); with the
  jobs on each server's local pool, and on one Dask LocalCluster of two workers.
- A second server started while the first is mid-upload and mid-job disturbs neither:
  the upload's ``.part`` file stays, the job keeps its owner and is not re-queued.

On the run's database (PostgreSQL with ``pytest --postgres``). ``start_server`` takes
environment overrides (e.g. ``BEARING_SCREEN_EXECUTOR`` for a Dask cluster).
"""

from __future__ import annotations

import hashlib
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.core.db import make_engine, make_sessionmaker, session_scope
from app.core.models import Bearing, Job, Recording
from app.jobs import service as jobs
from tests.cluster.local import executor_env
from tests.concurrency.helpers import F32, ZIP, signal, start_two, token, wait_jobs
from tests.lot_zips import lot_zip
from tests.pg import database_url_for
from tests.servers import LiveServer, start_server, stop_server

POSTERS, PER_POSTER, ZIPPERS = 12, 4, 4
SHARED = "/api/v1/lots/TWO/bearings/SHARED/recordings?speed_rpm=3800&sample_rate_hz=25600"


def _clients(urls: list[str], qa: dict, body_zip: bytes) -> tuple[list, list[str]]:
    """Run the 16 clients; (every (status, json) answer, the errors)."""
    answers: list = []
    errors: list[str] = []
    lock = threading.Lock()
    start = threading.Barrier(POSTERS + ZIPPERS)

    def poster(i: int) -> None:
        bodies = [signal(1000 * i + k) for k in range(PER_POSTER)]
        for k, body in enumerate([*bodies, bodies[0]]):  # the last one is a resend
            with httpx.Client(base_url=urls[(i + k) % 2], timeout=120) as c:
                if k == 0:
                    start.wait()
                r = c.post(SHARED, content=body, headers=qa | F32)
            with lock:
                answers.append(("post", hashlib.sha256(body).hexdigest(), r.status_code, r.json()))

    def zipper(i: int) -> None:
        with httpx.Client(base_url=urls[i % 2], timeout=120) as c:
            start.wait()
            r = c.post("/api/v1/lots/TWO/uploads", content=body_zip, headers=qa | ZIP)
        with lock:
            answers.append(("zip", None, r.status_code, r.json()))

    def guarded(fn, i: int) -> None:
        try:
            fn(i)
        except BaseException as exc:  # noqa: BLE001
            errors.append(repr(exc))

    threads = [threading.Thread(target=guarded, args=(poster, i)) for i in range(POSTERS)]
    threads += [threading.Thread(target=guarded, args=(zipper, i)) for i in range(ZIPPERS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return answers, errors


@pytest.mark.parametrize("executor", ["processes", "dask"])
def test_sixteen_clients_on_two_servers(tmp_path: Path, executor: str) -> None:
    """Each server's jobs on its local pool, or both on one Dask LocalCluster of two workers."""
    data = tmp_path / "data"
    with executor_env(executor) as env:
        _sixteen_clients(data, start_two(data, env))


def _sixteen_clients(data: Path, servers: list[LiveServer]) -> None:
    try:
        urls = [s.url for s in servers]
        qa = token(data)
        with httpx.Client(base_url=urls[0], timeout=30) as c:
            assert c.post("/api/v1/lots", json={"code": "TWO"}, headers=qa).status_code == 201
            r = c.post("/api/v1/lots/TWO/bearings", json={"serial": "SHARED"}, headers=qa)
            assert r.status_code == 201
        body_zip = lot_zip(n_bearings=5, speeds=(3700.0, 3900.0))  # 10 recordings
        answers, errors = _clients(urls, qa, body_zip)
        assert not errors, errors
        posts = [a for a in answers if a[0] == "post"]
        codes = sorted(code for _, _, code, _ in posts)
        assert codes == [200] * POSTERS + [201] * (POSTERS * PER_POSTER), posts
        zips = [a for a in answers if a[0] == "zip"]
        assert [code for *_, code, _ in zips] == [202] * ZIPPERS, zips
        done = wait_jobs(urls[1], [body["id"] for *_, body in zips], qa)
        _check_stored(data, posts, done)
        for server in servers:
            assert "Traceback" not in server.log(), server.log()
    finally:
        for server in servers:
            stop_server(server)


def _check_stored(data: Path, posts: list, done: list[dict]) -> None:
    """Every repeat unique, every accepted upload stored once, every job run once."""
    factory = make_sessionmaker(make_engine(database_url_for(data)))
    with session_scope(factory, read_only=True) as s:
        shared = s.execute(
            select(Recording.repeat, Recording.sha256)
            .join(Bearing, Bearing.id == Recording.bearing_id)
            .where(Bearing.serial == "SHARED")
        ).all()
        total = len(s.scalars(select(Recording.id)).all())
        job_rows = s.scalars(select(Job).where(Job.kind == "ingest_zip")).all()
    n_posted = POSTERS * PER_POSTER
    repeats = sorted(r for r, _ in shared)
    print(f"repeats at the shared bearing from {n_posted} posts to two servers: {repeats}")
    assert repeats == list(range(1, n_posted + 1))
    assert sorted(sha for _, sha in shared) == sorted(sha for _, sha, c, _ in posts if c == 201)
    assert total == n_posted + 10
    results = [job["result"] for job in done]
    print("the four identical zips:", [(j["status"], j["attempts"]) for j in done])
    assert [job["status"] for job in done] == ["done"] * ZIPPERS, done
    assert sum(r["recordings_created"] for r in results) == 10
    assert all(r["recordings_created"] + r["duplicates"] == 10 for r in results), results
    assert sum(r["bearings_created"] for r in results) == 5
    assert [(j.status, j.attempts) for j in job_rows] == [("done", 1)] * ZIPPERS


def _slow_upload(url: str, qa: dict, body: bytes, release: threading.Event, out: list) -> None:
    """POST ``body`` in two halves, the second sent once ``release`` is set."""

    def halves():
        yield body[: len(body) // 2]
        release.wait(60)
        yield body[len(body) // 2 :]

    path = "/api/v1/lots/MID/bearings/B1/recordings?speed_rpm=3800&sample_rate_hz=25600"
    with httpx.Client(base_url=url, timeout=120) as c:
        out.append(c.post(path, content=halves(), headers=qa | F32))


def test_a_second_server_starting_disturbs_neither_upload_nor_job(tmp_path: Path) -> None:
    data = tmp_path / "data"
    env = {"BEARING_SCREEN_DIAGNOSTIC_TASKS": "1"}
    first = start_server(data, env=env)
    second = None
    release, answer = threading.Event(), []
    try:
        qa = token(data)
        with httpx.Client(base_url=first.url, timeout=30) as c:
            assert c.post("/api/v1/lots", json={"code": "MID"}, headers=qa).status_code == 201
            assert c.post("/api/v1/lots/MID/bearings", json={"serial": "B1"}, headers=qa)
        factory = make_sessionmaker(make_engine(database_url_for(data)))
        with session_scope(factory) as s:  # a job of 25 s: several 4 s leases
            job_id = jobs.enqueue(
                s, "diagnostic.sleep", {"seconds": 25, "steps": 100}, actor="t"
            ).id
        body = np.random.default_rng(5).normal(size=262_144).astype("<f4").tobytes()
        upload = threading.Thread(target=_slow_upload, args=(first.url, qa, body, release, answer))
        upload.start()
        deadline = time.monotonic() + 60
        while not (_parts(data) and _job(factory, job_id).progress > 0):
            assert time.monotonic() < deadline, (_parts(data), _job(factory, job_id))
            time.sleep(0.1)
        owner = _job(factory, job_id).owner
        second = start_server(data, env=env)  # its start-up: clean-up and recovery
        for _ in range(2):  # after its start-up, and past its first periodic recovery
            assert _parts(data), "the second server's clean-up removed the first one's upload"
            job = _job(factory, job_id)
            assert (job.status, job.owner, job.attempts) == ("running", owner, 1)
            time.sleep(5)
        release.set()
        upload.join(60)
        assert answer and answer[0].status_code == 201, answer and answer[0].text
        with httpx.Client(base_url=second.url, timeout=30) as c:
            got = c.get(f"/api/v1/recordings/{answer[0].json()['id']}/raw", headers=qa)
            assert got.content == body  # stored whole, readable through the other server
        (done,) = wait_jobs(second.url, [job_id], qa)
        assert (done["status"], done["attempts"]) == ("done", 1), done
    finally:
        release.set()
        for server in (first, second):
            if server is not None:
                stop_server(server)


def _parts(data: Path) -> list:
    return list((data / "tmp").glob("*/*.part"))


def _job(factory: sessionmaker[Session], job_id: int) -> Job:
    with session_scope(factory, read_only=True) as s:
        return s.get(Job, job_id)
