"""A job's writes are its attempt's only, enforced by the database.

A run whose lease expired while it ran (the job was re-queued and claimed again, by
another process) used to store its screening anyway, so the lot got two. Now a job
body writes its results in ``TaskContext.write``, which locks the job's row and checks
the attempt first, and ``screen`` writes its screening and the done outcome in that one
transaction. On a real database file (SQLite) or a fresh PostgreSQL database
(``--postgres``), with the job runs in this process and in several processes at once.
"""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from app.core.db import make_engine, make_sessionmaker, session_scope
from app.core.models import AuditEntry, Bearing, Job, Lot, Recording, Result, Screening
from app.jobs import service as jobs
from app.jobs.cluster import WorkerLost
from app.jobs.tasks import TASKS, Superseded, TaskContext, run_job, run_task
from app.lots import tasks as lot_tasks
from app.recordings import tasks as recording_tasks
from app.recordings.store import BlobStore
from app.simulation import write_test_lot
from tests.pg import database_url_for
from tests.servers import running_service

LOT = "W"
REFS = "C"  # a simulated lot with reference bearings, ingested by the app
EMPTY = "D"  # a lot with no bearings yet, for the ingest job of these tests
SERIALS = ("B1", "B2", "B3")
RUNS_AT_ONCE = 6


@dataclass
class LotDb:
    """A database with lot ``W`` (three bearings, two speeds, a criterion by hand), lot
    ``C`` (a simulated lot zip with references, no criterion) and lot ``D`` (empty)."""

    url: str
    data_dir: Path
    factory: sessionmaker[Session]
    zip_sha256: str  # lot C's zip, in the blob store
    zip_recordings: int


@pytest.fixture(scope="module")
def lot_db(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LotDb]:
    """Lot ``W`` made over HTTP by the app, which is then stopped: no dispatcher runs the
    jobs of these tests, they are claimed and run here."""
    data = tmp_path_factory.mktemp("job-writes") / "data"
    with running_service(data) as svc:
        c, qa = svc.client, svc.headers["qa"]
        assert c.post("/api/v1/lots", json={"code": LOT}, headers=qa).status_code == 201
        rng = np.random.default_rng(7)
        for serial in SERIALS:
            r = c.post(f"/api/v1/lots/{LOT}/bearings", json={"serial": serial}, headers=qa)
            assert r.status_code == 201, r.text
            for speed in (3800, 4000):
                r = c.post(
                    f"/api/v1/lots/{LOT}/bearings/{serial}/recordings"
                    f"?speed_rpm={speed}&sample_rate_hz=10000",
                    content=rng.normal(size=4096).astype("<f4").tobytes(),
                    headers=qa | {"Content-Type": "application/octet-stream"},
                )
                assert r.status_code == 201, r.text
        r = c.put(
            f"/api/v1/lots/{LOT}/criterion",
            json={"reference_speed_rpm": 3800, "fault_speed_rpm": 4000},
            headers=qa,
        )
        assert r.status_code == 200, r.text
        lot = write_test_lot(data.parent / "lot.zip", 2, 2, 1, 1, repeats=1, seed=3)
        for code in (REFS, EMPTY):
            assert c.post("/api/v1/lots", json={"code": code}, headers=qa).status_code == 201
        r = c.post(
            f"/api/v1/lots/{REFS}/uploads",
            content=lot.path.read_bytes(),
            headers=qa | {"Content-Type": "application/zip"},
        )
        assert svc.wait_job(r.json(), timeout=120)["status"] == "done"
    sha, _ = BlobStore(data).put_bytes(lot.path.read_bytes())  # kept, or placed again
    url = database_url_for(data)
    engine = make_engine(url)
    yield LotDb(url, data, make_sessionmaker(engine), sha, lot.n_recordings)
    engine.dispose()


def _claimed_job(
    factory: sessionmaker[Session], kind: str = "screen", payload: dict | None = None
) -> int:
    """A job (default: screen lot W), queued and claimed (attempt 1) in one transaction."""
    with session_scope(factory) as s:
        job_id = jobs.enqueue(s, kind, payload or {"lot": LOT}, actor="test").id
        assert jobs.claim(s, job_id, owner="first-process", lease_s=60) == 1
    return job_id


def _claim_again(factory: sessionmaker[Session], job_id: int, attempt: int) -> int:
    """What another process does once ``attempt``'s lease expired: re-queue, claim; the
    new attempt."""
    with session_scope(factory) as s:
        status = jobs.requeue_or_fail(
            s, job_id, max_attempts=10, reason="test: the lease expired", attempt=attempt
        )
        assert status == "queued"
        new = jobs.claim(s, job_id, owner=f"process-{attempt + 1}", lease_s=60)
    assert new == attempt + 1
    return new


def _counts(factory: sessionmaker[Session], job_id: int) -> dict[str, int]:
    """The job's screenings, their result rows, and the audit's screenings of the lot."""
    with session_scope(factory, read_only=True) as s:
        screenings = s.scalars(select(Screening.id).where(Screening.job_id == job_id)).all()
        results = s.scalar(
            select(func.count()).select_from(Result).where(Result.screening_id.in_(screenings))
        )
        audited = s.scalar(
            select(func.count()).select_from(AuditEntry).where(AuditEntry.action == "lot.screen")
        )
    return {"screenings": len(screenings), "results": results or 0, "audit": audited or 0}


def _job(factory: sessionmaker[Session], job_id: int) -> Job:
    with session_scope(factory, read_only=True) as s:
        job = s.get(Job, job_id)
        assert job is not None
        return job


def test_a_run_superseded_in_the_middle_writes_no_screening_and_no_outcome(
    lot_db: LotDb, monkeypatch: pytest.MonkeyPatch
) -> None:
    job_id = _claimed_job(lot_db.factory)
    before = _counts(lot_db.factory, job_id)
    unmeasured = lot_tasks.unmeasured_bearings

    def claimed_again_meanwhile(*args: Any) -> Any:
        # The verdicts are being computed when another process claims the job (attempt 2).
        _claim_again(lot_db.factory, job_id, 1)
        return unmeasured(*args)

    monkeypatch.setattr(lot_tasks, "unmeasured_bearings", claimed_again_meanwhile)
    assert run_job(job_id, lot_db.url, str(lot_db.data_dir), attempt=1) == "superseded"
    assert _counts(lot_db.factory, job_id) == before  # no screening, no result, no audit
    job = _job(lot_db.factory, job_id)
    assert (job.status, job.attempts, job.owner, job.result_json, job.error) == (
        "running",
        2,
        "process-2",
        None,
        None,
    )
    monkeypatch.undo()
    # The run of the attempt that holds the job stores exactly one screening.
    assert run_job(job_id, lot_db.url, str(lot_db.data_dir), attempt=2) == "done"
    after = _counts(lot_db.factory, job_id)
    assert after == {
        "screenings": 1,
        "results": len(SERIALS),
        "audit": before["audit"] + 1,
    }
    job = _job(lot_db.factory, job_id)
    assert (job.status, job.attempts, job.progress) == ("done", 2, 1.0)
    assert job.result_json["lot"] == LOT and job.result_json["results"].endswith("/results")
    # The superseded run, woken again, and a duplicate of the current one: nothing more.
    assert run_job(job_id, lot_db.url, str(lot_db.data_dir), attempt=1) == "done"
    ctx = TaskContext(job_id, lot_db.factory, lot_db.data_dir, "test", attempt=2)
    assert run_task(ctx, "screen", {"lot": LOT}) == "superseded"
    assert _counts(lot_db.factory, job_id) == after


def test_write_refuses_an_attempt_that_no_longer_holds_the_job(lot_db: LotDb) -> None:
    job_id = _claimed_job(lot_db.factory)
    first = TaskContext(job_id, lot_db.factory, lot_db.data_dir, "test", attempt=1)
    with first.write() as s:  # held: the block runs and commits
        s.add(AuditEntry(actor="test", action="test.write", target=f"job:{job_id}", detail_json={}))
    _claim_again(lot_db.factory, job_id, 1)
    with pytest.raises(Superseded), first.write() as s:
        raise AssertionError("the block of a superseded attempt must not run")
    second = TaskContext(job_id, lot_db.factory, lot_db.data_dir, "test", attempt=2)
    with second.write(done={"ok": True}):
        pass
    assert second.finished and _job(lot_db.factory, job_id).status == "done"
    with pytest.raises(Superseded), second.write():  # done: nobody writes any more
        pass


def _run_at_once(url: str, data_dir: str, job_id: int, attempt: int, start: Any, out: Any) -> None:
    """In a process of its own: a run of the screen job in ``attempt`` that got past the
    start check (as a run whose lease expired while it computed), released with the others."""
    engine = make_engine(url)
    ctx = TaskContext(job_id, make_sessionmaker(engine), Path(data_dir), "test", attempt=attempt)
    start.wait(timeout=120)
    t0 = time.monotonic()
    status = run_task(ctx, "screen", {"lot": LOT})
    out.put((attempt, status, t0, time.monotonic()))
    engine.dispose()


def test_several_processes_running_one_job_store_one_screening(lot_db: LotDb) -> None:
    """Runs of attempts 1, 2 and 3 (twice each) at once, in six processes: one screening,
    written by an attempt-3 run, which alone marks the job done."""
    job_id = _claimed_job(lot_db.factory)
    current = _claim_again(lot_db.factory, job_id, _claim_again(lot_db.factory, job_id, 1))
    before = _counts(lot_db.factory, job_id)
    mp = multiprocessing.get_context("spawn")
    start, out = mp.Barrier(RUNS_AT_ONCE), mp.Queue()
    attempts = [1, 2, 3] * (RUNS_AT_ONCE // 3)
    procs = [
        mp.Process(
            target=_run_at_once,
            args=(lot_db.url, str(lot_db.data_dir), job_id, a, start, out),
        )
        for a in attempts
    ]
    for p in procs:
        p.start()
    runs = [out.get(timeout=180) for _ in procs]
    for p in procs:
        p.join(timeout=30)
        assert p.exitcode == 0

    statuses = sorted((a, status) for a, status, _, _ in runs)
    assert statuses == [
        (1, "superseded"),
        (1, "superseded"),
        (2, "superseded"),
        (2, "superseded"),
        (3, "done"),
        (3, "superseded"),
    ], runs
    # They ran at once: every run started before the first one ended.
    assert max(t0 for _, _, t0, _ in runs) < min(t1 for _, _, _, t1 in runs), runs
    assert _counts(lot_db.factory, job_id) == {
        "screenings": 1,
        "results": len(SERIALS),
        "audit": before["audit"] + 1,
    }
    job = _job(lot_db.factory, job_id)
    assert (job.status, job.attempts, job.owner) == ("done", current, "process-3")


def _lot(factory: sessionmaker[Session], code: str) -> tuple[Lot, int]:
    """The lot's row and how many recordings it has."""
    with session_scope(factory, read_only=True) as s:
        lot = s.scalar(select(Lot).where(Lot.code == code))
        assert lot is not None
        n = s.scalar(
            select(func.count())
            .select_from(Recording)
            .join(Bearing)
            .where(Bearing.lot_id == lot.id)
        )
        return lot, n or 0


def test_a_superseded_criterion_run_leaves_the_lot_as_it_was(
    lot_db: LotDb, monkeypatch: pytest.MonkeyPatch
) -> None:
    payload = {"lot": REFS, "source": "references", "threshold": None}
    job_id = _claimed_job(lot_db.factory, "criterion", payload)
    measurements = lot_tasks.lot_measurements

    def claimed_again_meanwhile(*args: Any, **kwargs: Any) -> Any:
        _claim_again(lot_db.factory, job_id, 1)
        return measurements(*args, **kwargs)

    monkeypatch.setattr(lot_tasks, "lot_measurements", claimed_again_meanwhile)
    assert run_job(job_id, lot_db.url, str(lot_db.data_dir), attempt=1) == "superseded"
    lot, _ = _lot(lot_db.factory, REFS)
    assert (lot.criterion_source, lot.reference_speed_rpm) == (None, None)
    assert _job(lot_db.factory, job_id).result_json is None
    monkeypatch.undo()
    assert run_job(job_id, lot_db.url, str(lot_db.data_dir), attempt=2) == "done"
    lot, _ = _lot(lot_db.factory, REFS)
    job = _job(lot_db.factory, job_id)
    assert lot.criterion_source == "references" and job.status == "done"
    assert job.result_json["criterion"]["reference_speed_rpm"] == lot.reference_speed_rpm


def test_a_superseded_ingest_stops_at_its_next_batch_and_the_next_run_completes_it(
    lot_db: LotDb, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The ingest stays idempotent: what the superseded run stored is a duplicate for the
    run that holds the job, which stores the rest."""
    batch = 10
    assert lot_db.zip_recordings > 2 * batch
    monkeypatch.setattr(recording_tasks, "BATCH", batch)
    payload = {"lot": EMPTY, "zip_sha256": lot_db.zip_sha256}
    job_id = _claimed_job(lot_db.factory, "ingest_zip", payload)
    write_batch = recording_tasks.write_batch
    batches = []

    def claimed_again_after_the_first_batch(*args: Any) -> Any:
        if len(batches) == 1:
            _claim_again(lot_db.factory, job_id, 1)
        batches.append(len(args[4]))
        return write_batch(*args)

    monkeypatch.setattr(recording_tasks, "write_batch", claimed_again_after_the_first_batch)
    assert run_job(job_id, lot_db.url, str(lot_db.data_dir), attempt=1) == "superseded"
    assert batches == [batch, batch]  # the second batch was refused: the run stopped
    assert _lot(lot_db.factory, EMPTY)[1] == batch
    assert _job(lot_db.factory, job_id).result_json is None
    monkeypatch.setattr(recording_tasks, "write_batch", write_batch)
    assert run_job(job_id, lot_db.url, str(lot_db.data_dir), attempt=2) == "done"
    assert _lot(lot_db.factory, EMPTY)[1] == lot_db.zip_recordings
    result = _job(lot_db.factory, job_id).result_json
    assert (result["recordings_created"], result["duplicates"]) == (
        lot_db.zip_recordings - batch,
        batch,
    )


def test_a_batch_whose_unique_key_was_taken_is_written_again_and_counts_the_duplicates(
    lot_db: LotDb, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The zip ingest's batches and the uploads share one retry
    (``app.recordings.write.retrying``): a batch meeting an ``IntegrityError`` (a
    concurrent ingest committed one of its rows first) is rolled back and written again
    in a new transaction, which finds the stored rows and counts them as duplicates."""
    payload = {"lot": REFS, "zip_sha256": lot_db.zip_sha256}  # lot C holds the zip already
    job_id = _claimed_job(lot_db.factory, "ingest_zip", payload)
    store_batch, calls = recording_tasks.store_batch, []

    def taken_the_first_time(*args: Any) -> None:
        calls.append(len(args[3]))
        store_batch(*args)
        if len(calls) == 1:
            raise IntegrityError("INSERT", {}, Exception("a concurrent ingest took the key"))

    monkeypatch.setattr(recording_tasks, "store_batch", taken_the_first_time)
    assert run_job(job_id, lot_db.url, str(lot_db.data_dir), attempt=1) == "done"
    assert calls[0] == calls[1]  # the same batch, twice
    result = _job(lot_db.factory, job_id).result_json
    assert (result["recordings_created"], result["duplicates"], result["refused"]) == (
        0,
        lot_db.zip_recordings,
        0,
    )
    assert _lot(lot_db.factory, REFS)[1] == lot_db.zip_recordings


def _part_lost(ctx: TaskContext, payload: dict[str, Any]) -> dict[str, Any]:
    """A job body whose part was lost with its Dask worker (as ``ClusterExecutor`` says)."""
    raise WorkerLost("the Dask worker running a part was lost under it")


def test_a_lost_worker_is_raised_for_the_dispatcher_not_recorded_as_a_failure(
    lot_db: LotDb, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(TASKS, "test.part_lost", f"{__name__}:_part_lost")
    job_id = _claimed_job(lot_db.factory, "test.part_lost", {})
    with pytest.raises(WorkerLost):
        run_job(job_id, lot_db.url, str(lot_db.data_dir), attempt=1)
    job = _job(lot_db.factory, job_id)
    assert (job.status, job.error, job.attempts) == ("running", None, 1)
    with session_scope(lot_db.factory) as s:  # what the dispatcher then does with it
        status = jobs.requeue_or_fail(
            s, job_id, max_attempts=3, reason="the Dask worker was lost", attempt=1
        )
    assert status == "queued"
