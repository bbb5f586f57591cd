"""The login throttle's counts are the database's, shared by every web process.

- Failed logins spread over two ``bearing-screen serve`` processes on one database lock
  the account for both, and a restart keeps the lock (before: each process counted only
  its own, so two processes gave twice the free tries, and a restart cleared them).
- Failures counted at once by several processes all count: the upsert adds in the
  database, no read-modify-write in Python loses one. Their prunes of stale rows, at the same
  time, neither wait for each other nor deadlock.

On the run's database (PostgreSQL with ``pytest --postgres``).
"""

from __future__ import annotations

import datetime as dt
import multiprocessing
from multiprocessing.synchronize import Barrier
from pathlib import Path

import httpx
from sqlalchemy import select

from app.auth.throttle import LoginThrottle
from app.core.db import make_engine, make_sessionmaker, session_scope
from app.core.migrate import upgrade
from app.core.models import LoginFailure, utcnow
from tests.pg import database_url_for

PASSWORD = "correct horse battery"
FREE = 5  # BEARING_SCREEN_LOGIN_FREE_FAILURES' default
LOCKOUT_S = 30  # long enough that the lock outlasts the test's checks
PROCESSES, FAILURES_EACH = 4, 25
STALE_ROWS = 300


def _login(url: str, name: str, password: str) -> httpx.Response:
    with httpx.Client(base_url=url, timeout=30) as c:
        return c.post("/login", data={"username": name, "password": password})


def _failures(url: str) -> dict[str, int]:
    """Each key's count in ``login_failures``."""
    engine = make_engine(url)
    try:
        with session_scope(make_sessionmaker(engine), read_only=True) as s:
            rows = s.execute(select(LoginFailure.key, LoginFailure.failures)).all()
            return {key: failures for key, failures in rows}
    finally:
        engine.dispose()


def test_failures_over_two_servers_lock_the_account_on_both(tmp_path: Path) -> None:
    # Imported here: the spawned processes of the other test import this module, lightly.
    from tests.concurrency.helpers import start_two
    from tests.servers import cli, start_server, stop_server

    data = tmp_path / "data"
    env = {"BEARING_SCREEN_LOGIN_LOCKOUT_BASE_S": str(LOCKOUT_S)}
    servers = start_two(data, env=env)
    try:
        made = cli(data, "user", "create", "--name", "bob", "--role", "qa", "--password-stdin",
                   stdin=PASSWORD + "\n")  # fmt: skip
        assert made.returncode == 0, made.stderr
        urls = [s.url for s in servers]
        # FREE + 1 failures, alternating: each server saw only 3, which locked nothing before.
        codes = [_login(urls[i % 2], "bob", f"guess{i}").status_code for i in range(FREE + 1)]
        assert codes == [401] * (FREE + 1)
        for url in urls:  # the right password is refused on either, unchecked
            locked = _login(url, "bob", PASSWORD)
            assert locked.status_code == 429, locked.text
            assert "Too many failed logins" in locked.text
            assert LOCKOUT_S - 2 <= int(locked.headers["Retry-After"]) <= LOCKOUT_S
        assert _failures(database_url_for(data))["account:bob"] == FREE + 1
        # A restart keeps the lock: the counts are not the process's.
        stop_server(servers[0])
        servers[0] = start_server(data, env=env)
        assert _login(servers[0].url, "bob", PASSWORD).status_code == 429
    finally:
        for server in servers:
            stop_server(server)


def _add_stale_rows(url: str, rows: int) -> None:
    """``rows`` keys whose last failure is two hours old (past the 900 s default)."""
    engine = make_engine(url)
    old = utcnow() - dt.timedelta(hours=2)
    try:
        with session_scope(make_sessionmaker(engine)) as s:
            s.add_all(
                LoginFailure(key=f"account:stale{i}", failures=3, last_failure=old)
                for i in range(rows)
            )
    finally:
        engine.dispose()


def _fail_many(url: str, start: Barrier, worker: int) -> None:
    """One process: ``FAILURES_EACH`` failed logins of ``bob``, each its own transaction,
    from one shared address and one address of its own."""
    engine = make_engine(url)
    factory = make_sessionmaker(engine)
    throttle = LoginThrottle()
    start.wait(timeout=60)
    for i in range(FAILURES_EACH):
        with session_scope(factory) as s:
            throttle.failed(s, "bob", "10.0.0.1" if i % 2 else f"10.0.1.{worker}")
    engine.dispose()


def test_simultaneous_failures_in_several_processes_all_count(tmp_path: Path) -> None:
    url = database_url_for(tmp_path / "data")
    (tmp_path / "data").mkdir()
    upgrade(url)
    _add_stale_rows(url, STALE_ROWS)  # for the processes' prunes to contend over
    ctx = multiprocessing.get_context("spawn")
    start = ctx.Barrier(PROCESSES)
    procs = [ctx.Process(target=_fail_many, args=(url, start, w)) for w in range(PROCESSES)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=120)
    assert [p.exitcode for p in procs] == [0] * PROCESSES
    counts = _failures(url)
    print(
        f"\n{PROCESSES} processes x {FAILURES_EACH} failures at once, {STALE_ROWS} stale rows before: {counts}"
    )
    assert counts["account:bob"] == PROCESSES * FAILURES_EACH  # no lost update
    assert counts["address:10.0.0.1"] == PROCESSES * (FAILURES_EACH // 2)
    for w in range(PROCESSES):
        assert counts[f"address:10.0.1.{w}"] == FAILURES_EACH - FAILURES_EACH // 2
    assert len(counts) == 2 + PROCESSES  # the stale rows were pruned, none deadlocked


def test_a_failure_counts_against_the_forwarded_address_only_behind_a_trusted_proxy(
    tmp_path: Path,
) -> None:
    """Behind a proxy every login comes from the proxy's address: X-Forwarded-For must name
    the client there (else one address's free failures lock everyone out), and must be
    ignored from anyone else (else a client poses as any address)."""
    from tests.servers import start_server, stop_server

    forwarded = {"X-Forwarded-For": "203.0.113.7"}
    for trusted, counted in (("", "127.0.0.1"), ("127.0.0.1", "203.0.113.7")):
        data = tmp_path / f"data-{trusted or 'none'}"
        server = start_server(data, env={"BEARING_SCREEN_TRUSTED_PROXIES": trusted})
        try:
            with httpx.Client(base_url=server.url, timeout=30) as c:
                r = c.post("/login", data={"username": "eve", "password": "x"}, headers=forwarded)
            assert r.status_code == 401, r.text
            keys = set(_failures(database_url_for(data)))
            assert keys == {"account:eve", f"address:{counted}"}, (trusted, keys)
        finally:
            stop_server(server)
