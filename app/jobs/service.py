"""The job table: queue, read, claim, finish, and recover after a crash.

A job is a row; the dispatcher (``app.jobs.pool``) only ever sees committed
rows, so a job is never run before the transaction that created it commits,
and a rolled-back request leaves no job behind. :func:`enqueue` is the one way
to queue a job: it adds the row to the caller's transaction and marks the
session, and the ``after_commit`` hook of :func:`wake_on_commit` wakes the
dispatcher once that transaction commits (nobody commits or wakes by hand).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from sqlalchemy import event, select, update
from sqlalchemy.orm import Session, SessionTransaction, sessionmaker

from app.core import audit
from app.core.errors import NotFound
from app.core.models import Job, utcnow

_ENQUEUED = "app.jobs.enqueued"
"""``session.info`` key: this session's transaction queued a job (wake the dispatcher on commit)."""


def enqueue(
    session: Session,
    kind: str,
    payload: dict[str, Any],
    *,
    actor: str,
    lot_id: int | None = None,
    design_id: int | None = None,
) -> Job:
    """Add a queued job to the session's transaction; it runs once that transaction commits.

    Parameters
    ----------
    session
        The caller's session; the job is flushed (it has its id) but not committed.
    kind
        A job kind of ``app.jobs.tasks.TASKS``.
    payload
        The task's JSON arguments.
    actor
        Who queued it (audit log, ``created_by``).
    lot_id, design_id
        The lot or design the job works on, if any.

    Returns
    -------
    Job
        The new ``queued`` row. The session is marked, so the dispatcher is woken by the
        hook of :func:`wake_on_commit` when the transaction commits (a rollback leaves no
        job and wakes nobody).
    """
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
    session.info[_ENQUEUED] = True
    return job


@contextmanager
def wake_on_commit(factory: sessionmaker[Session], wake: Callable[[], None]) -> Iterator[None]:
    """Within the block, ``wake()`` after each commit of a ``factory`` session that queued a job.

    Parameters
    ----------
    factory
        The app's sessionmaker (its sessions, made before or after, get the hooks).
    wake
        Called in the committing thread once the transaction is on disk
        (``Dispatcher.wake``).
    """

    def after_commit(session: Session) -> None:
        # A savepoint's release also reports a commit: wait for the outer transaction.
        if not session.in_nested_transaction() and session.info.pop(_ENQUEUED, False):
            wake()

    def after_transaction_end(session: Session, transaction: SessionTransaction) -> None:
        if transaction.parent is None:  # committed (woken above) or rolled back: forget it
            session.info.pop(_ENQUEUED, None)

    event.listen(factory, "after_commit", after_commit)
    event.listen(factory, "after_transaction_end", after_transaction_end)
    try:
        yield
    finally:
        event.remove(factory, "after_commit", after_commit)
        event.remove(factory, "after_transaction_end", after_transaction_end)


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
