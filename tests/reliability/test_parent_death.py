"""Worker processes die with their server (app.jobs.lifeline).

Without the lifeline, ``kill -9`` of the web process alone (what the OOM killer does) leaves
the ingest and job workers running: after a restart the re-queued job runs beside its orphan
(progress 0.64 -> 0.09 -> 0.91 -> 0.27), and a SIGTERM to ``serve`` alone leaves a pool
worker and the resource tracker behind.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import httpx
import psutil
import pytest

from app.core.db import make_engine, make_sessionmaker, session_scope
from app.jobs import service as jobs
from tests.reliability.helpers import descendants
from tests.servers import start_server, stop_server, token_header

DIAGNOSTIC = {"BEARING_SCREEN_DIAGNOSTIC_TASKS": "1"}
GONE_WITHIN_S = 5.0


def _alive(procs: list[psutil.Process]) -> list[psutil.Process]:
    out = []
    for proc in procs:
        try:
            if proc.is_running() and proc.status() != psutil.STATUS_ZOMBIE:
                out.append(proc)
        except psutil.NoSuchProcess:
            pass
    return out


def _seconds_until_gone(procs: list[psutil.Process], limit_s: float) -> float:
    t0 = time.monotonic()
    while _alive(procs) and time.monotonic() - t0 < limit_s + 5:
        time.sleep(0.02)
    return time.monotonic() - t0


def _job(url: str, job_id: int, headers: dict) -> dict:
    return httpx.get(f"{url}/api/v1/jobs/{job_id}", headers=headers, timeout=10).json()


def _wait_until_running(url: str, job_id: int, headers: dict) -> None:
    deadline = time.monotonic() + 30
    while (j := _job(url, job_id, headers))["progress"] <= 0.05:
        assert time.monotonic() < deadline, j
        time.sleep(0.05)


def test_kill9_of_the_web_process_alone_takes_its_workers_and_runs_no_job_twice(
    tmp_path: Path,
) -> None:
    data = tmp_path / "data"
    server = start_server(data, env=DIAGNOSTIC)
    qa = token_header(data, "qa")
    factory = make_sessionmaker(make_engine(f"sqlite:///{data / 'bearing-screen.sqlite3'}"))
    with session_scope(factory) as s:
        job_id = jobs.enqueue(s, "diagnostic.sleep", {"seconds": 4.0, "steps": 40}, actor="t").id
    _wait_until_running(server.url, job_id, qa)
    workers = descendants(server.process.pid)
    assert len(workers) >= 2, workers  # the ingest worker, the job worker (and the tracker)
    os.kill(server.process.pid, signal.SIGKILL)  # the web process only, as the OOM killer
    server.process.wait(timeout=10)
    seconds = _seconds_until_gone(workers, GONE_WITHIN_S)
    print(f"\nkill -9 of the web process: its {len(workers)} workers gone after {seconds:.2f} s")
    assert not _alive(workers) and seconds < GONE_WITHIN_S
    # Nothing writes the job any more: its progress stays where the dead worker left it.
    with session_scope(factory, read_only=True) as s:
        frozen = jobs.get_job(s, job_id).progress
    time.sleep(1.0)
    with session_scope(factory, read_only=True) as s:
        assert jobs.get_job(s, job_id).progress == frozen
    server = start_server(data, env=DIAGNOSTIC)
    try:
        seen = []
        deadline = time.monotonic() + 60
        while (j := _job(server.url, job_id, qa))["status"] not in ("done", "failed"):
            seen.append((j["attempts"], j["progress"]))
            assert time.monotonic() < deadline, j
            time.sleep(0.05)
        assert j["status"] == "done" and j["attempts"] == 2, j
        # One run at a time: the dead attempt's frozen progress, then attempt 2 from its start
        # (once the old lease expired), never going back within an attempt.
        assert seen == sorted(seen), seen
    finally:
        stop_server(server)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_to_serve_alone_leaves_nothing_behind(tmp_path: Path, sig: signal.Signals) -> None:
    data = tmp_path / "data"
    server = start_server(data)
    try:
        rig = token_header(data, "rig")
        # Make the pools start their workers (an upload wakes the ingest worker).
        httpx.get(server.url + "/api/v1/lots", headers=rig, timeout=10)
        workers = descendants(server.process.pid)
        assert workers
        t0 = time.monotonic()
        os.kill(server.process.pid, sig)  # serve alone, not its process group
        server.process.wait(timeout=15)
        _seconds_until_gone(workers, GONE_WITHIN_S)
        seconds = time.monotonic() - t0
        print(
            f"\n{sig.name} to serve: it and its {len(workers)} workers gone after {seconds:.2f} s"
        )
        assert not _alive(workers), _alive(workers)
        assert seconds < GONE_WITHIN_S + 1
    finally:
        stop_server(server)
