"""Engines, sessions and the SQLite set-up (docs/RELIABILITY.md "SQLite under concurrency").

SQLite: WAL (readers never block the writer), ``busy_timeout`` (a writer waits
for the lock instead of failing), foreign keys on, and write transactions that
``BEGIN IMMEDIATE``: with a deferred BEGIN a transaction that reads and then
writes upgrades its lock late and gets SQLITE_BUSY at once, whatever the
timeout. pysqlite's own transaction handling is switched off (``isolation_level
= None``) and SQLAlchemy's ``begin`` event emits the BEGIN itself: the recipe of
SQLAlchemy's pysqlite docs ("Serializable isolation / Savepoints / Transactional
DDL"). Read-only sessions (GET requests) begin DEFERRED so they never queue
behind writers. Nothing here is SQLite-only in effect: on PostgreSQL the hooks
are not installed.
"""

from __future__ import annotations

import functools
import sqlite3
import threading
import weakref
from collections.abc import AsyncIterator, Iterator
from contextlib import contextmanager
from typing import Annotated, Any

import anyio
from fastapi import Depends, Request
from fastapi.concurrency import run_in_threadpool
from sqlalchemy import Connection, Engine, Insert, Table, create_engine, event
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session, sessionmaker

from app.core.capacity import request_slot
from app.core.files import precreate_sqlite

BUSY_TIMEOUT_MS = 30_000
"""How long a writer waits for SQLite's lock before giving up [ms]."""


def _install_sqlite_hooks(engine: Engine, busy_timeout_ms: int) -> None:
    # Writers of this process queue on a Python lock before BEGIN IMMEDIATE. SQLite's
    # own busy handler polls with growing sleeps (up to 100 ms), so 16 threads all
    # waiting on SQLite take turns slowly; a lock hands over at once. Other
    # processes (job workers) still meet at SQLite's lock, with busy_timeout.
    write_lock = threading.Lock()

    def _release(info: dict[str, Any]) -> None:
        if info.pop("holds_write_lock", False):
            write_lock.release()

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: Any, _record: Any) -> None:
        # Hand BEGIN/COMMIT to SQLAlchemy (also makes DDL transactional).
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute(f"PRAGMA busy_timeout = {int(busy_timeout_ms)}")
        cursor.execute("PRAGMA journal_mode = WAL")
        # NORMAL is durable against a crash of the process (kill -9); only a power
        # cut can lose the last commits. docs/RELIABILITY.md says so.
        cursor.execute("PRAGMA synchronous = NORMAL")
        cursor.execute("PRAGMA foreign_keys = ON")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Any) -> None:
        mode = conn.get_execution_options().get("sqlite_begin", "IMMEDIATE")
        if mode == "IMMEDIATE" and not conn.info.get("holds_write_lock"):
            if not write_lock.acquire(timeout=busy_timeout_ms / 1000):
                raise OperationalError(
                    "BEGIN IMMEDIATE",
                    None,
                    sqlite3.OperationalError(
                        "database is locked (waited for this process's writers)"
                    ),
                )
            conn.info["holds_write_lock"] = True
        try:
            conn.exec_driver_sql(f"BEGIN {mode}")
        except BaseException:
            _release(conn.info)
            raise

    # The next writer may go once this transaction ends (a writer that begins during
    # our COMMIT meets SQLite's lock for a moment, with its short first back-off).
    @event.listens_for(engine, "commit")
    def _on_commit(conn: Any) -> None:
        _release(conn.info)

    @event.listens_for(engine, "rollback")
    def _on_rollback(conn: Any) -> None:
        _release(conn.info)

    @event.listens_for(engine, "checkin")
    def _on_checkin(_dbapi_connection: Any, record: Any) -> None:
        _release(record.info)  # a connection returned without commit or rollback


def make_engine(url: str, *, busy_timeout_ms: int = BUSY_TIMEOUT_MS, **kwargs: Any) -> Engine:
    """An engine for ``url``; SQLite gets WAL, busy_timeout, foreign keys, BEGIN IMMEDIATE."""
    if url.startswith("sqlite"):
        precreate_sqlite(url)  # 0600 before SQLite makes it 0644
        connect_args = kwargs.pop("connect_args", {})
        connect_args.setdefault("timeout", busy_timeout_ms / 1000)
        engine = create_engine(url, connect_args=connect_args, **kwargs)
        _install_sqlite_hooks(engine, busy_timeout_ms)
        return engine
    return create_engine(url, pool_pre_ping=True, **kwargs)


def make_sessionmaker(engine: Engine) -> sessionmaker[Session]:
    """Sessions that keep their objects readable after commit (responses read them)."""
    return sessionmaker(bind=engine, expire_on_commit=False)


_READ_ONLY: weakref.WeakKeyDictionary[Engine, Engine] = weakref.WeakKeyDictionary()


def read_only_bind(engine: Engine) -> Engine:
    """The same engine, beginning DEFERRED (reads only; never waits for the write lock).

    Made once per engine (``execution_options`` builds a new option engine each call,
    and every request's reads go through here).
    """
    bound = _READ_ONLY.get(engine)
    if bound is None:
        bound = _READ_ONLY[engine] = engine.execution_options(sqlite_begin="DEFERRED")
    return bound


@contextmanager
def read_connection(factory: sessionmaker[Session]) -> Iterator[Connection]:
    """A Core connection in a DEFERRED (read) transaction, for the cheap look-ups every
    request makes (token, upload target): no Session, no ORM objects. Rolled back at the
    end (it wrote nothing)."""
    with read_only_bind(factory.kw["bind"]).connect() as conn:
        yield conn


@contextmanager
def session_scope(factory: sessionmaker[Session], *, read_only: bool = False) -> Iterator[Session]:
    """A session that commits at the end of the block or rolls back on an exception."""
    session = factory(bind=read_only_bind(factory.kw["bind"])) if read_only else factory()
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()


def _finish(session: Session, *, commit: bool) -> None:
    try:
        if commit:
            session.commit()
        else:
            session.rollback()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()


async def get_session(request: Request) -> AsyncIterator[Session]:
    """The request's session: committed when the route returns, rolled back on an error.

    Registered with ``scope="function"`` (see :data:`SessionDep`) so the commit
    happens before the response is sent: a 201 means the row is on disk. The request
    first takes a database slot (:func:`app.core.capacity.request_slot`: fewer slots
    than pooled connections, a 503 when none frees in time), so a session always finds
    a connection and no thread ever waits for one that a waiting request holds.
    """
    factory: sessionmaker[Session] = request.app.state.sessionmaker
    read_only = request.method in ("GET", "HEAD", "OPTIONS")
    async with request_slot(request):
        session = factory(bind=read_only_bind(factory.kw["bind"])) if read_only else factory()
        try:
            yield session
        except BaseException:
            with anyio.CancelScope(shield=True):  # a disconnect must not leak the connection
                await run_in_threadpool(_finish, session, commit=False)
            raise
        with anyio.CancelScope(shield=True):
            await run_in_threadpool(_finish, session, commit=True)


SessionDep = Annotated[Session, Depends(get_session, scope="function")]


@functools.cache
def insert_or_ignore(table: Table, dialect_name: str) -> Insert:
    """``INSERT ... ON CONFLICT DO NOTHING`` into ``table`` for the dialect: a get-or-create
    that a concurrent transaction inserting the same key cannot fail (PostgreSQL waits for
    it, then does nothing). Whether this one inserted: add ``.returning(pk)`` and look for
    a row (``rowcount`` is -1 on PostgreSQL, where SQLAlchemy adds RETURNING itself).

    Parameters
    ----------
    table : Table
        The table (``Model.__table__``).
    dialect_name : str
        ``connection.dialect.name``: ``postgresql`` or ``sqlite``.
    """
    dialect_insert = postgresql.insert if dialect_name == "postgresql" else sqlite.insert
    return dialect_insert(table).on_conflict_do_nothing()
