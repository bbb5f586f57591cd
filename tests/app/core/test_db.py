"""Migrations match the models (on the run's database); SQLite runs with WAL, busy_timeout,
FKs and BEGIN IMMEDIATE (those tests are SQLite's own and skip on PostgreSQL)."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import insert, inspect, select, text
from sqlalchemy.exc import IntegrityError, OperationalError
from sqlalchemy.orm import Session

from app.core.db import make_engine, make_sessionmaker, session_scope
from app.core.migrate import alembic_config, upgrade
from app.core.models import Base, Bearing, Blob, Lot, Recording, utcnow
from tests.pg import database_url_for, on_postgres

_LOT_DEFAULTS = {"notes": "", "status": "open", "threshold": 1.0}
_LOT_DEFAULTS |= {"created_at": utcnow(), "updated_at": utcnow()}

sqlite_only = pytest.mark.skipif(on_postgres(), reason="SQLite's own set-up (pragmas, locks)")


@pytest.fixture
def db_url(tmp_path: Path) -> str:
    url = database_url_for(tmp_path)
    upgrade(url)
    return url


def test_upgrade_from_empty_matches_models(db_url: str) -> None:
    engine = make_engine(db_url)
    with engine.connect() as conn:
        diff = compare_metadata(
            MigrationContext.configure(conn, opts={"compare_type": True}), Base.metadata
        )
        tables = set(inspect(conn).get_table_names())
    assert diff == []
    assert set(Base.metadata.tables) <= tables
    assert {
        "lots",
        "bearings",
        "recordings",
        "blobs",
        "jobs",
        "users",
        "tokens",
        "sessions",
        "audit",
        "idempotency_keys",
        "designs",
        "results",
        "screenings",
    } <= tables
    upgrade(db_url)  # a second upgrade is a no-op


@sqlite_only
def test_pragmas(db_url: str) -> None:
    engine = make_engine(db_url)
    with engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        assert conn.exec_driver_sql("PRAGMA busy_timeout").scalar() == 30_000


def test_foreign_keys_enforced(db_url: str) -> None:
    factory = make_sessionmaker(make_engine(db_url))
    with pytest.raises(IntegrityError), session_scope(factory) as s:
        s.add(Bearing(lot_id=999, serial="X", role="unknown", created_by="t"))


@sqlite_only
def test_write_transactions_begin_immediate(db_url: str) -> None:
    """A second writer waits at BEGIN (not later, at its first write); readers never wait."""
    holder = make_sessionmaker(make_engine(db_url))
    impatient = make_sessionmaker(make_engine(db_url, busy_timeout_ms=200))
    held = threading.Event()
    release = threading.Event()

    def hold_write_lock() -> None:
        with session_scope(holder) as s:
            s.execute(text("SELECT 1"))  # BEGIN IMMEDIATE already took the write lock
            held.set()
            release.wait(5)

    t = threading.Thread(target=hold_write_lock)
    t.start()
    try:
        assert held.wait(5)
        # Even a pure read in a write session fails: its BEGIN IMMEDIATE needs the lock.
        start = time.monotonic()
        with pytest.raises(OperationalError, match="locked"), session_scope(impatient) as s:
            s.execute(select(Bearing.id))
        assert time.monotonic() - start >= 0.15  # it waited for busy_timeout first
        # A read-only session (BEGIN DEFERRED) goes through at once under WAL.
        with session_scope(impatient, read_only=True) as s:
            assert s.execute(text("SELECT 1")).scalar() == 1
    finally:
        release.set()
        t.join()


def _lot_bearing(s: Session) -> Bearing:
    lot = Lot(code="L", created_by="t")
    s.add(lot)
    s.flush()
    bearing = Bearing(lot_id=lot.id, serial="B", created_by="t")
    s.add(bearing)
    s.flush()
    s.add(Blob(sha256="a" * 64, size_bytes=1, path="raw/x"))
    s.add(Blob(sha256="b" * 64, size_bytes=1, path="raw/y"))
    return bearing


def _recording(bearing_id: int, sha: str, repeat: int | None) -> dict:
    return dict(
        bearing_id=bearing_id,
        speed_rpm=3800.0,
        repeat=repeat,
        sample_rate_hz=1.0,
        sha256=sha,
        source_format="f32",
        n_samples=1,
        rms_m_s2=1.0,
        features_json={},
        created_at=utcnow(),
        created_by="t",
    )


def test_the_database_keeps_repeats_unique(db_url: str) -> None:
    factory = make_sessionmaker(make_engine(db_url))
    with session_scope(factory) as s:
        bearing_id = _lot_bearing(s).id
        s.execute(insert(Recording), _recording(bearing_id, "a" * 64, 1))
    with pytest.raises(IntegrityError), session_scope(factory) as s:
        s.execute(insert(Recording), _recording(bearing_id, "b" * 64, 1))


def test_migration_renumbers_repeats_that_collided_before(tmp_path: Path) -> None:
    """Rows stored before the unique key with a repeat taken twice keep their data; the
    later one moves past the bearing's last repeat at that speed."""
    url = database_url_for(tmp_path)
    command.upgrade(alembic_config(url), "0002")
    engine = make_engine(url)
    with engine.begin() as conn:
        conn.execute(insert(Lot.__table__), {"code": "L", "created_by": "t", **_LOT_DEFAULTS})
        lot_id = conn.scalar(select(Lot.id))
        conn.execute(
            insert(Bearing.__table__),
            {"lot_id": lot_id, "serial": "B", "role": "unknown", "created_by": "t"}
            | {"created_at": utcnow()},
        )
        bearing_id = conn.scalar(select(Bearing.id))
        conn.execute(insert(Blob.__table__), {"sha256": "a" * 64, "size_bytes": 1, "path": "x"})
        conn.execute(insert(Blob.__table__), {"sha256": "b" * 64, "size_bytes": 1, "path": "y"})
        conn.execute(insert(Blob.__table__), {"sha256": "c" * 64, "size_bytes": 1, "path": "z"})
        cols = [c.name for c in Recording.__table__.columns]
        old = Recording.__table__  # the 0002 recordings table has the same columns
        for sha, repeat in (("a", 1), ("b", 1), ("c", 2)):
            conn.execute(
                insert(old),
                {k: v for k, v in _recording(bearing_id, sha * 64, repeat).items() if k in cols},
            )
    engine.dispose()
    upgrade(url)
    engine = make_engine(url)
    with engine.connect() as conn:
        got = dict(conn.execute(select(Recording.sha256, Recording.repeat)).all())
    engine.dispose()
    assert got == {"a" * 64: 1, "b" * 64: 3, "c" * 64: 2}


def test_ids_past_two_to_the_31(db_url: str) -> None:
    """Ids are 64-bit on both databases: PostgreSQL's columns and sequences are BIGINT."""
    factory = make_sessionmaker(make_engine(db_url))
    big = 2**31 + 5
    with session_scope(factory) as s:
        if s.bind.dialect.name == "postgresql":
            s.execute(text("SELECT setval(pg_get_serial_sequence('lots', 'id'), :v)"), {"v": big})
        else:
            s.add(Lot(id=big, code="FIRST", created_by="t"))
    with session_scope(factory) as s:
        lot = Lot(code="BIG", created_by="t")
        s.add(lot)
        s.flush()
        assert lot.id == big + 1
        s.add(Bearing(lot_id=lot.id, serial="B", created_by="t"))
    with session_scope(factory, read_only=True) as s:
        assert s.scalar(select(Bearing.lot_id)) == big + 1
        assert s.get(Lot, 2**63 - 1) is None
