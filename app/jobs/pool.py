"""The executor and the dispatcher that feeds it jobs from the database.

The executor is any ``concurrent.futures.Executor``: by default a
``ProcessPoolExecutor`` with the ``spawn`` start method (no fork of a process
holding SQLite connections and threads), or, when
``BEARING_SCREEN_EXECUTOR=tcp://scheduler:8786``, a Dask cluster
(``app.jobs.cluster.ClusterExecutor``: each submission runs once, and a lost
worker comes back here as ``WorkerLost``). Only plain, picklable arguments
cross into a worker: the job id, the database URL and the data directory; the
worker reads the payload and writes progress and the outcome to the database
itself (SQLite's busy_timeout makes that safe).

The dispatcher is one thread in the web process. It polls the job table (and
is woken when a route commits a job), claims queued jobs up to twice the
worker count (on a cluster: its worker threads; ``FOR UPDATE SKIP LOCKED`` on
PostgreSQL, so several processes share one queue), holds them by a lease it
renews while they run (``BEARING_SCREEN_JOB_LEASE_S``), re-queues jobs whose
lease expired (their process died), and watches its futures. A
``BrokenProcessPool`` (a worker was killed, e.g. out of memory) recreates the
pool and re-queues the jobs that were in it, and a lost Dask worker re-queues
its job the same way, up to ``BEARING_SCREEN_JOB_ATTEMPTS`` tries each; a job
is never left ``running`` with nothing running it.
"""

from __future__ import annotations

import asyncio
import ctypes
import functools
import itertools
import logging
import math
import multiprocessing
import threading
import time
from collections.abc import Callable
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, TypeVar

from sqlalchemy.orm import Session, sessionmaker
from starlette.concurrency import run_in_threadpool

from app.core.db import session_scope
from app.core.process import process_tag
from app.core.settings import Settings
from app.jobs import cluster, service
from app.jobs.lifeline import kill_workers, start_worker
from app.jobs.tasks import run_job

log = logging.getLogger(__name__)
T = TypeVar("T")

STALL_S = 60.0
"""A dispatcher that has not ticked (or whose ticks have failed) this long is reported by
/healthz [s]: a tick waits at most SQLite's busy timeout (30 s) for the write lock."""
MAX_BACKOFF_S = 5.0
"""The longest wait between two ticks while they fail (the database is down) [s]."""


def make_executor(settings: Settings) -> Executor:
    """The configured executor: a local spawn process pool, or a Dask cluster
    (:func:`app.jobs.cluster.connect`; a ClusterError when no scheduler answers)."""
    if settings.executor:
        return cluster.connect(settings.executor, settings.executor_timeout_s)
    return ProcessPoolExecutor(
        max_workers=settings.workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=functools.partial(start_worker, "app.jobs.pool:_job_worker_init"),
    )


def inflight_limit(executor: Executor, settings: Settings) -> int:
    """How many jobs the dispatcher claims at once: the cluster's worker threads, or twice
    the local pool's processes (one running, one ready for each)."""
    if isinstance(executor, cluster.ClusterExecutor):
        return executor.total_threads()
    return 2 * max(1, settings.workers)


def _job_worker_init() -> None:
    """Load the compiled RK4 kernel when a job worker starts (``warm_up_compiled_kernel``).

    About 0.7 s from numba's disk cache (6 s to compile on a fresh install), paid
    here in the background instead of by the first simulation or calibration job.
    In a broken install without numba there is nothing to load (the job says why). Called by
    :func:`app.jobs.lifeline.start_worker`, which first ties the worker's life to the
    server's.
    """
    # Here, not at the top: the ingest workers import this module too and need no model.
    from engine.dynamics import compiled_kernel_available, warm_up_compiled_kernel

    if compiled_kernel_available():
        try:
            warm_up_compiled_kernel()
        except Exception:  # an initializer that raises breaks the whole pool
            log.exception("could not load the compiled RK4 kernel; the first job compiles it")


def _shutdown(executor: Executor) -> None:
    """Stop an executor without waiting for running tasks (start-up recovery re-queues them)."""
    kill_workers(executor)  # first: shutdown() forgets the processes
    try:
        executor.shutdown(wait=False, cancel_futures=True)
    except TypeError:  # an Executor without cancel_futures (older Dask ClientExecutor)
        executor.shutdown(wait=False)


class ExecutorHolder:
    """The current executor, replaced when a process pool breaks."""

    def __init__(self, settings: Settings) -> None:
        self._settings = settings
        self._lock = threading.Lock()
        self.generation = 0
        self.executor = make_executor(settings)

    def recreate(self, broken_generation: int) -> None:
        """A new pool, once per broken generation (several futures report the same break)."""
        with self._lock:
            if broken_generation != self.generation:
                return
            old = self.executor
            self.executor = make_executor(self._settings)
            self.generation += 1
        _shutdown(old)

    def shutdown(self) -> None:
        """Stop the workers (running tasks are abandoned; start-up recovery re-queues them)."""
        _shutdown(self.executor)


_DISPATCHER_NUMBERS = itertools.count(1)


@dataclass
class _InFlight:
    job_id: int
    attempt: int
    generation: int
    future: Future[str]


class Dispatcher:
    """Moves committed queued jobs into the executor and records crashes."""

    def __init__(
        self, factory: sessionmaker[Session], settings: Settings, holder: ExecutorHolder
    ) -> None:
        self._factory = factory
        self._settings = settings
        self._holder = holder
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._inflight: dict[int, _InFlight] = {}
        self._thread = threading.Thread(target=self._loop, name="job-dispatcher", daemon=True)
        self.poll_seconds = 0.5
        # jobs.owner of the jobs this dispatcher claims: its process, and which dispatcher
        self.owner = f"{process_tag()}/{next(_DISPATCHER_NUMBERS)}"
        self._renewed_at = self._recovered_at = time.monotonic()
        # Outcomes the database could not take yet (it was down): written at the next tick.
        self._unrecorded: dict[int, tuple[_InFlight, BaseException]] = {}
        self.last_tick = time.monotonic()  # the end of the last tick, whatever its outcome
        self._failing_since: float | None = None  # the first of the ticks failing in a row
        self._last_fault = ""

    def start(self) -> None:
        """Start the dispatcher thread."""
        self._thread.start()

    def stop(self) -> None:
        """Stop the dispatcher thread. Jobs still running stay ``running`` with their leases
        let go: the next recovery (another process's, or this service's next start)
        re-queues them at once."""
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=10)
        try:
            with session_scope(self._factory) as session:
                service.release_leases(session, self.owner)
        except Exception:  # the database is gone: the leases expire by themselves
            log.exception("job dispatcher: could not release the leases at shutdown")

    def wake(self) -> None:
        """Look at the queue now (called after a route commits a job)."""
        self._wake.set()

    def _loop(self) -> None:
        failures = 0
        while not self._stop.is_set():
            try:
                self._renew()
                self._reap()
                self._recover()
                self._dispatch()
            except Exception as exc:  # keep dispatching; the next poll retries
                failures += 1
                self._failing_since = self._failing_since or time.monotonic()
                self._last_fault = service.failure_line(exc)
                log.exception("job dispatcher (tick %d failing in a row)", failures)
                # Once the database answers again: renew and recover at the first tick,
                # not a third of a lease or a whole lease later.
                self._renewed_at = self._recovered_at = -math.inf
            else:
                if failures:
                    log.warning(
                        "job dispatcher: the database answers again (%d ticks failed)", failures
                    )
                failures, self._failing_since = 0, None
            self.last_tick = time.monotonic()
            # A bounded back-off while ticks fail: 0.5, 1, 2, 4, 5, 5 ... s.
            self._wake.wait(min(self.poll_seconds * 2 ** min(failures, 4), MAX_BACKOFF_S))
            self._wake.clear()

    def health_problem(self) -> str | None:
        """Why this dispatcher cannot be counted on (for ``/healthz``), or None: its thread
        ended, it has not ticked for :data:`STALL_S`, or its ticks have failed that long."""
        if self._stop.is_set():
            return None  # stopping: the service is going down on purpose
        now = time.monotonic()
        if not self._thread.is_alive():
            return "jobs: the job dispatcher thread has ended; restart the service"
        if now - self.last_tick > STALL_S:
            return f"jobs: the job dispatcher has not ticked for {now - self.last_tick:.0f} s"
        if self._failing_since is not None and now - self._failing_since > STALL_S:
            return (
                f"jobs: every tick of the job dispatcher has failed for "
                f"{now - self._failing_since:.0f} s ({self._last_fault})"
            )
        return None

    def _renew(self) -> None:
        """Every third of the lease: extend the leases of the jobs this process runs."""
        if time.monotonic() - self._renewed_at < self._settings.job_lease_s / 3:
            return
        self._renewed_at = time.monotonic()
        ids = [*self._inflight, *self._unrecorded]
        with session_scope(self._factory) as session:
            renewed = service.renew_leases(session, self.owner, ids, self._settings.job_lease_s)
        for job_id in set(ids) - renewed:
            # Finished meanwhile, or re-queued elsewhere after the lease expired (this
            # process hung): that run can no longer write its outcome (its attempt).
            log.info("job %s: no longer held by this process", job_id)

    def _recover(self) -> None:
        """Every lease: re-queue jobs whose lease expired (a process that died or hung)."""
        if time.monotonic() - self._recovered_at < self._settings.job_lease_s:
            return
        with session_scope(self._factory) as session:
            ids = service.recover(
                session,
                max_attempts=self._settings.job_attempts,
                keep={*self._inflight, *self._unrecorded},
            )
        self._recovered_at = time.monotonic()  # after it worked: a failed tick is retried soon
        if ids:
            log.warning("re-queued jobs whose process stopped renewing them: %s", ids)

    def _dispatch(self) -> None:
        capacity = inflight_limit(self._holder.executor, self._settings) - len(self._inflight)
        if capacity <= 0:
            return
        with session_scope(self._factory) as session:
            claimed = service.claim_next(
                session, capacity, owner=self.owner, lease_s=self._settings.job_lease_s
            )
        for job_id, attempt in claimed:
            self._submit(job_id, attempt)

    def _submit(self, job_id: int, attempt: int) -> None:
        generation = self._holder.generation
        settings = self._settings
        try:
            future = self._holder.executor.submit(
                run_job,
                job_id,
                settings.resolved_database_url,
                str(settings.resolved_data_dir),
                attempt,
            )
        except (BrokenProcessPool, RuntimeError) as exc:
            # The pool broke (or was shut down) between two jobs: a new pool, and retry.
            self._holder.recreate(generation)
            with session_scope(self._factory) as session:
                service.requeue_or_fail(
                    session,
                    job_id,
                    max_attempts=settings.job_attempts,
                    reason=f"the worker pool was broken ({type(exc).__name__})",
                    attempt=attempt,
                )
            self._wake.set()
            return
        future.add_done_callback(lambda _f: self._wake.set())
        self._inflight[job_id] = _InFlight(job_id, attempt, generation, future)

    def _reap(self) -> None:
        for job_id, item in list(self._inflight.items()):
            if not item.future.done():
                continue
            del self._inflight[job_id]
            exc = item.future.exception()
            if exc is None:
                continue  # the worker recorded done or failed itself
            if isinstance(exc, BrokenProcessPool):  # a Dask client outlives its workers
                self._holder.recreate(item.generation)
            self._unrecorded[job_id] = (item, exc)
        for job_id, (item, exc) in list(self._unrecorded.items()):
            self._record(item, exc)  # raises while the database is down: kept for the next tick
            del self._unrecorded[job_id]

    def _record(self, item: _InFlight, exc: BaseException) -> None:
        """The outcome of a run that ended with ``exc`` outside its task's own handling."""
        if isinstance(exc, BrokenProcessPool) or cluster.is_worker_lost(exc):
            reason = "the worker process running this job died (killed, or out of memory)"
        elif isinstance(exc, service.TransientFault) or service.is_transient(exc):
            # The database failed under the job (a connection cut, a restart): a new
            # attempt, counted as a lost worker's is, and the job's error says so.
            reason = (
                str(exc)
                if isinstance(exc, service.TransientFault)
                else (f"the job's worker lost the database ({service.failure_line(exc)})")
            )
        else:  # an error outside the task itself (e.g. the worker could not import)
            log.error("job %s: its run failed", item.job_id, exc_info=exc)
            with session_scope(self._factory) as session:
                service.finish(
                    session, item.job_id, error=service.failure_line(exc), attempt=item.attempt
                )
            return
        with session_scope(self._factory) as session:
            status = service.requeue_or_fail(
                session,
                item.job_id,
                max_attempts=self._settings.job_attempts,
                reason=reason,
                attempt=item.attempt,
            )
        log.warning("job %s: %s; now %s", item.job_id, reason, status)


INGEST_MMAP_THRESHOLD = 32 << 20
INGEST_TRIM_THRESHOLD = 128 << 20


def ingest_worker_init() -> None:
    """Keep freed memory in the worker for the next upload (glibc only).

    Each upload allocates some 10 MB of short-lived arrays (the samples as
    float64, the centred copy, the spectrum). glibc's defaults hand such blocks
    back to the kernel when they are freed, so the next upload faults every page
    in again: about 1000 page faults and 2 ms of kernel time per 1 MB recording,
    a quarter of the worker's CPU. With these thresholds (allocations up to 32 MB
    from the heap, up to 128 MB of free heap kept) the pages stay mapped.
    """
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        return  # not glibc: its allocator has its own policy
    mallopt(-3, INGEST_MMAP_THRESHOLD)  # M_MMAP_THRESHOLD
    mallopt(-1, INGEST_TRIM_THRESHOLD)  # M_TRIM_THRESHOLD


def _warm_up() -> None:
    """Import what ingest needs, so the first upload does not pay for it."""
    # The imports are the work: done in each ingest worker as it starts.
    import app.recordings.formats  # noqa: F401
    import engine.signals  # noqa: F401


class IngestPool:
    """A small spawn process pool for the per-request work of an upload (parse, features).

    Separate from the job executor so a long simulation never delays a rig's
    upload, and local even with a Dask cluster (an upload answers at once).
    A broken pool (a worker killed) is recreated and the call retried once.
    """

    def __init__(self, workers: int) -> None:
        # 0: no processes, the work runs in the web process's worker threads (numpy and
        # pocketfft release the GIL for the heavy part; no 1 MB read in another process).
        self._workers = max(0, workers)
        self._lock = threading.Lock()
        self._pool = self._make() if self._workers else None

    def _make(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            max_workers=self._workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=functools.partial(start_worker, "app.jobs.pool:ingest_worker_init"),
        )

    def warm_up(self) -> None:
        """Start the workers now (in the background)."""
        if self._pool is None:
            ingest_worker_init()  # the analyses run in this process's threads
            _warm_up()
            return
        for _ in range(self._workers):
            self._pool.submit(_warm_up)

    async def run(self, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        """``fn(*args, **kwargs)`` in a worker process (fn and arguments picklable)."""
        call = functools.partial(fn, *args, **kwargs)
        if self._pool is None:
            return await run_in_threadpool(call)
        for attempt in (1, 2):
            pool = self._pool
            try:
                return await asyncio.wrap_future(pool.submit(call))
            except BrokenProcessPool:
                with self._lock:
                    if self._pool is pool:
                        self._pool = self._make()
                        pool.shutdown(wait=False, cancel_futures=True)
                if attempt == 2:
                    raise
        raise AssertionError("unreachable")

    def shutdown(self) -> None:
        """Stop the workers."""
        if self._pool is not None:
            kill_workers(self._pool)  # first: shutdown() forgets the processes
            self._pool.shutdown(wait=False, cancel_futures=True)
