"""What runs inside a worker process: :func:`run_job` and the registry of job kinds.

Each kind maps to a plain function ``task(ctx: TaskContext, payload) -> dict`` in
its domain's own ``tasks.py`` (``app.lots.tasks``, ``app.designs.tasks``, ...),
named by a string so this module imports no domain. The worker opens its own
database engine (one per process), so only the job id and two strings cross the
process boundary.

Exactly once: a run whose claim was superseded (its lease expired while it ran and
another process claimed the job again) must write nothing. A task makes every write of
its results in :meth:`TaskContext.write`, which first locks the job's row and checks
that this attempt still holds it (else :class:`Superseded`); its last write can mark the
job done in the same transaction (``write(done=result)``), so there are never results
without a done job nor a done job without its results.
"""

from __future__ import annotations

import importlib
import logging
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy import Engine
from sqlalchemy.orm import Session, sessionmaker

from app.core.db import make_engine, make_sessionmaker, session_scope
from app.core.errors import ServiceError
from app.core.logs import ensure_configured
from app.core.models import Job
from app.jobs import cluster, service  # cluster imports distributed only when it connects

log = logging.getLogger("bearing_screen.jobs")

TASKS: dict[str, str] = {
    "ingest_zip": "app.recordings.tasks:ingest_zip",
    "screen": "app.lots.tasks:screen",
    "criterion": "app.lots.tasks:criterion",
    "sequential": "app.lots.sequential_tasks:prepare",
    "simulate": "app.designs.tasks:simulate",
    "calibrate": "app.designs.tasks:calibrate",
}
"""Job kind -> ``module:function`` (imported in the worker on first use)."""

if os.environ.get("BEARING_SCREEN_DIAGNOSTIC_TASKS") == "1":
    # Only for the crash-recovery tests: a task that kills its own worker.
    TASKS["diagnostic.crash"] = "app.jobs.tasks:_crash_task"
    TASKS["diagnostic.sleep"] = "app.jobs.tasks:_sleep_task"

_ENGINES: dict[str, tuple[Engine, sessionmaker[Session]]] = {}


class UserError(Exception):
    """A task failure caused by the input (shown to the user as is, without a traceback)."""


class Superseded(Exception):  # noqa: N818 -- an event, like WorkerLost
    """This run's attempt no longer holds its job (its lease expired and the job was
    re-queued or claimed again): it writes nothing more, and :func:`run_job` records no
    outcome."""


@dataclass
class TaskContext:
    """What a task gets besides its payload."""

    job_id: int
    factory: sessionmaker[Session]
    data_dir: Path
    actor: str
    attempt: int | None = None  # writes are made only while this attempt holds the job
    finished: bool = False  # the job was marked done by :meth:`write` (``done=``)
    _last_write: float = 0.0
    _last_value: float = 0.0

    @contextmanager
    def write(self, *, done: dict[str, Any] | None = None) -> Iterator[Session]:
        """A write transaction of this attempt: every write of a task's results goes here.

        The job's row is locked first and the attempt checked
        (:func:`app.jobs.service.hold`), so the block's writes commit only if this run
        still holds the job, and no claim or recovery changes the job meanwhile. Keep the
        block to writes (no :meth:`progress` in it: that is another transaction, which on
        SQLite would wait for this one).

        Parameters
        ----------
        done
            The task's result, when this is its last write: the job is marked done with
            it in the same transaction (the task then returns the same dict).

        Raises
        ------
        Superseded
            The attempt no longer holds the job; nothing was written.
        """
        with session_scope(self.factory) as session:
            if not service.hold(session, self.job_id, self.attempt):
                raise Superseded(f"job {self.job_id}: attempt {self.attempt} no longer holds it")
            yield session
            if done is not None and not service.finish(
                session, self.job_id, result=done, attempt=self.attempt
            ):  # cannot happen while the row is held; never commit results without it
                raise Superseded(f"job {self.job_id}: attempt {self.attempt} lost it")
        self.finished = self.finished or done is not None

    def progress(self, fraction: float) -> None:
        """Record progress 0-1, at most a few times a second (each is a write)."""
        now = time.monotonic()
        if fraction < 1.0 and (
            now - self._last_write < 0.25 or fraction - self._last_value < 0.005
        ):
            return
        with session_scope(self.factory) as session:
            service.set_progress(session, self.job_id, fraction, attempt=self.attempt)
        self._last_write, self._last_value = now, fraction


def _factory(database_url: str) -> sessionmaker[Session]:
    if database_url not in _ENGINES:
        engine = make_engine(database_url)
        _ENGINES[database_url] = (engine, make_sessionmaker(engine))
    return _ENGINES[database_url][1]


Task = Callable[[TaskContext, dict[str, Any]], dict[str, Any]]
"""A job body: ``task(ctx, payload) -> result`` (JSON in, JSON out)."""


def resolve(kind: str) -> Task:
    """The task function of a job kind."""
    module, _, name = TASKS[kind].partition(":")
    task: Task = getattr(importlib.import_module(module), name)
    return task


def run_job(job_id: int, database_url: str, data_dir: str, attempt: int = 1) -> str:
    """Run one claimed job to its end and record the outcome; returns the final status.

    ``attempt`` is the claim's attempt number: a run whose claim was superseded (its
    lease expired and the job was claimed again) does not start, and writes neither
    results, progress nor an outcome (``"superseded"``). It also makes every submission
    distinct (a Dask executor must never merge a retry with the run that crashed).

    Raises
    ------
    app.jobs.cluster.WorkerLost
        A Dask worker running a part of the job was lost: the job did not fail, and the
        dispatcher re-queues it by the job table's rules (``requeue_or_fail``).
    """
    factory = _factory(database_url)
    with session_scope(factory, read_only=True) as session:
        job = session.get(Job, job_id)
        if job is None or job.status != "running":
            return job.status if job else "missing"
        if job.attempts != attempt:
            return "superseded"
        kind, payload, actor = job.kind, dict(job.payload_json), job.created_by
    ctx = TaskContext(
        job_id=job_id, factory=factory, data_dir=Path(data_dir), actor=actor, attempt=attempt
    )
    ensure_configured()  # a job worker process: the service's log format
    event = {"job_id": job_id, "kind": kind, "attempt": attempt}
    log.info("job %s started (attempt %s)", job_id, attempt, extra=event)
    started = time.monotonic()
    status = "lost"  # a lost Dask worker raises out of run_task
    try:
        status = run_task(ctx, kind, payload)
    finally:
        seconds = round(time.monotonic() - started, 3)
        log.info(
            "job %s %s", job_id, status, extra={**event, "status": status, "duration_s": seconds}
        )
    return status


def run_task(ctx: TaskContext, kind: str, payload: dict[str, Any]) -> str:
    """Run a job's task in ``ctx`` and record its outcome (if the attempt still holds the
    job); ``"done"``, ``"failed"`` or ``"superseded"``. A lost Dask worker is raised."""
    try:
        if kind not in TASKS:
            raise UserError(f"unknown job kind {kind!r}")
        task = resolve(kind)
        result = service.retry_transient(
            lambda: task(ctx, payload), may_retry=lambda: not ctx.finished
        )
    except Superseded:
        return "superseded"
    except (UserError, ValueError, ServiceError) as exc:  # the input's fault: its message
        error = service.failure_line(exc, input_fault=True)
    except service.TransientFault:
        raise  # the database, not the job: the dispatcher re-queues it, as a lost worker's
    except Exception as exc:
        if cluster.is_worker_lost(exc):
            raise  # not the job's failure: the dispatcher re-queues it
        log.error("job %s failed", ctx.job_id, exc_info=True)  # the traceback: the log's only
        error = service.failure_line(exc)
    else:
        if ctx.finished:  # the task's last write marked it done
            return "done"
        with session_scope(ctx.factory) as session:
            written = service.finish(session, ctx.job_id, result=result, attempt=ctx.attempt)
        return "done" if written else "superseded"
    if ctx.finished:  # failed after its outcome was committed: the job stays done
        return "done"
    with session_scope(ctx.factory) as session:
        written = service.finish(session, ctx.job_id, error=error, attempt=ctx.attempt)
    return "failed" if written else "superseded"


def _crash_task(ctx: TaskContext, payload: dict[str, Any]) -> dict[str, Any]:
    """Kill this worker process (diagnostic): exercises the BrokenProcessPool path."""
    if payload.get("only_first_attempt"):
        with session_scope(ctx.factory, read_only=True) as session:
            if session.get(Job, ctx.job_id).attempts > 1:  # type: ignore[union-attr]
                return {"survived": True}
    os._exit(13)


def _sleep_task(ctx: TaskContext, payload: dict[str, Any]) -> dict[str, Any]:
    """Sleep, reporting progress (diagnostic): a job that is running for a while."""
    steps = int(payload.get("steps", 10))
    for i in range(steps):
        time.sleep(float(payload.get("seconds", 1.0)) / steps)
        ctx.progress((i + 1) / steps)
    return {"slept": True}
