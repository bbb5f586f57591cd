"""The job table: create, read, claim, finish, and recover after a crash.

A job is a row; the dispatcher (``app.jobs.pool``) only ever sees committed
rows, so a job is never run before the transaction that created it commits,
and a rolled-back request leaves no job behind.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from app.core import audit
from app.core.errors import NotFound
from app.core.models import Job, utcnow


def create_job(
    session: Session,
    kind: str,
    payload: dict[str, Any],
    *,
    actor: str,
    lot_id: int | None = None,
    design_id: int | None = None,
) -> Job:
    """Add a queued job to the session's transaction (it runs once that commits)."""
    job = Job(
        kind=kind,
        payload_json=payload,
        status="queued",
        progress=0.0,
        lot_id=lot_id,
        design_id=design_id,
        created_by=actor,
    )
    session.add(job)
    session.flush()
    audit.record(session, actor, "job.create", f"job:{job.id}", kind=kind)
    return job


def get_job(session: Session, job_id: int) -> Job:
    """The job, or 404."""
    job = session.get(Job, job_id)
    if job is None:
        raise NotFound(f"job {job_id} does not exist; a route that starts a job answers its id")
    return job


def queued_job_ids(session: Session, limit: int) -> list[int]:
    """The oldest queued jobs first."""
    rows = session.scalars(
        select(Job.id).where(Job.status == "queued").order_by(Job.id).limit(limit)
    )
    return list(rows)


def claim(session: Session, job_id: int) -> int | None:
    """Mark a queued job running; returns its attempt number, or None if taken already."""
    result = session.execute(
        update(Job)
        .where(Job.id == job_id, Job.status == "queued")
        .values(status="running", attempts=Job.attempts + 1, started_at=utcnow(), error=None)
    )
    if result.rowcount != 1:
        return None
    return session.scalar(select(Job.attempts).where(Job.id == job_id))


def set_progress(session: Session, job_id: int, fraction: float) -> None:
    """Record progress 0-1 of a running job."""
    session.execute(
        update(Job)
        .where(Job.id == job_id, Job.status == "running")
        .values(progress=min(1.0, max(0.0, float(fraction))))
    )


def finish(
    session: Session, job_id: int, *, result: dict[str, Any] | None = None, error: str | None = None
) -> None:
    """Mark a job done (``result``) or failed (``error``)."""
    values: dict[str, Any] = {"finished_at": utcnow()}
    if error is None:
        values.update(status="done", progress=1.0, result_json=result or {})
    else:
        values.update(status="failed", error=error)
    session.execute(update(Job).where(Job.id == job_id).values(**values))


def requeue_or_fail(session: Session, job_id: int, *, max_attempts: int, reason: str) -> str:
    """After a worker died under a job: queue it again, or fail it after ``max_attempts``."""
    job = session.get(Job, job_id)
    if job is None or job.status != "running":
        return job.status if job else "missing"
    if job.attempts >= max_attempts:
        job.status = "failed"
        job.error = f"{reason}; gave up after {job.attempts} attempts"
        job.finished_at = utcnow()
    else:
        job.status = "queued"
        job.progress = 0.0
        job.error = f"{reason}; re-queued (attempt {job.attempts} of {max_attempts})"
    return job.status


def recover(session: Session, *, max_attempts: int) -> list[int]:
    """At start-up: jobs left ``running`` by a crash go back to the queue (or fail)."""
    ids = list(session.scalars(select(Job.id).where(Job.status == "running")))
    for job_id in ids:
        requeue_or_fail(
            session, job_id, max_attempts=max_attempts, reason="the server stopped while it ran"
        )
    return ids
