"""One uploaded recording into the database: deduplicated, idempotent, one short write lock.

``POST /lots/{code}/bearings/{serial}/recordings`` receives the body
(``app.recordings.store.receive_upload``) and measures it
(:func:`app.recordings.service.analyse`); :func:`store_upload` then places the
raw file and writes the rows in one transaction (the recording's row with
:func:`app.recordings.write.write_recording`, as a lot zip's are). The same bytes at the same
bearing and speed are stored once (200 with the existing id), and an
``Idempotency-Key`` replays its first answer.
"""

from __future__ import annotations

import datetime as dt
import logging
from dataclasses import replace
from pathlib import Path
from typing import Any

from fastapi.concurrency import run_in_threadpool
from sqlalchemy.orm import Session, sessionmaker

from app.core.errors import Conflict, Invalid
from app.core.models import IdempotencyKey, Recording
from app.jobs.pool import IngestPool
from app.lots.service import create_bearing, get_bearing
from app.recordings import store as _store_module
from app.recordings.schemas import RecordingOut
from app.recordings.service import (
    Analysis,
    analyse,
    check_content_type,
    discard_new_blob,
)
from app.recordings.store import BlobStore, Upload, fsync_path
from app.recordings.targets import bearing_id_of
from app.recordings.write import RecordingMeta, next_repeat, retrying, write_recording

log = logging.getLogger(__name__)


def replay_idempotent(
    session: Session,
    actor: str,
    key: str | None,
    method: str,
    path: str,
    sha256: str | None = None,
) -> tuple[int, dict[str, Any]] | None:
    """The stored answer to an earlier request with this ``Idempotency-Key``, if any.

    A key reused for another route or query is a 409; for other bytes (given
    ``sha256``) a 422, as the IETF Idempotency-Key draft has it: a retry repeats its
    request exactly, and answering for the first body would silently drop the second.
    """
    if not key:
        return None
    row = session.get(IdempotencyKey, (actor, key))
    if row is None:
        return None
    if (row.method, row.path) != (method, path):
        raise Conflict(
            f"Idempotency-Key {key!r} was already used for {row.method} {row.path}; "
            "use a new key for each distinct request"
        )
    stored_sha256 = row.response_json.get("sha256")
    if sha256 is not None and stored_sha256 is not None and stored_sha256 != sha256:
        raise Invalid(
            f"Idempotency-Key {key!r} was already used for a body with sha256 {stored_sha256}, "
            f"and this body's is {sha256}; a retry must send the same bytes: use a new key "
            "for a new recording"
        )
    return row.status_code, row.response_json


def remember_idempotent(
    session: Session,
    actor: str,
    key: str | None,
    method: str,
    path: str,
    status: int,
    body: dict[str, Any],
) -> None:
    """Keep the answer so that a retry with the same key gets it again."""
    if key:
        session.add(
            IdempotencyKey(
                actor=actor,
                key=key,
                method=method,
                path=path,
                status_code=status,
                response_json=body,
            )
        )


def _answer_existing(
    session: Session,
    recording_id: int,
    *,
    lot_code: str,
    serial: str,
    actor: str,
    idempotency_key: str | None,
    request_path: str,
) -> tuple[int, dict[str, Any]]:
    existing = session.get(Recording, recording_id)
    assert existing is not None
    body = RecordingOut.of(existing, lot=lot_code, serial=serial, duplicate=True).model_dump()
    remember_idempotent(session, actor, idempotency_key, "POST", request_path, 200, body)
    return 200, body


def store_recording(
    session: Session,
    store: BlobStore,
    upload: Upload,
    analysis: Analysis,
    *,
    lot_code: str,
    serial: str,
    meta: RecordingMeta,
    actor: str,
    idempotency_key: str | None = None,
    request_path: str = "",
) -> tuple[int, dict[str, Any]]:
    """Store one analysed upload: (201, recording), or (200, the existing one) for the same
    bytes at the same bearing and speed, or the replay of an ``Idempotency-Key``.

    The raw file was linked into the store before (outside the write lock,
    :meth:`BlobStore.link_file`); :func:`app.recordings.write.write_recording` holds the
    bearing and the blob, places the file again if a clean-up removed it meanwhile, and
    writes the rows (the same bytes, the repeat, the blob reference, the recording and
    its audit entry), as it does for a lot zip's recordings. If no row ends up referring
    to the file, :func:`app.recordings.service.discard_new_blob` removes it again.

    The unique keys stay the last word: an ``IntegrityError`` (e.g. the same
    ``Idempotency-Key`` sent twice at once) makes :func:`store_recording_retrying` roll
    back and call again, and that call answers from the committed row.

    The hot path is Core statements (a handful of indexed look-ups and three
    inserts), no ORM unit of work: ingest is the busiest write of the service.
    """
    replay = replay_idempotent(
        session, actor, idempotency_key, "POST", request_path, sha256=upload.sha256
    )
    if replay is not None:
        upload.discard()
        return replay
    conn = session.connection()  # BEGIN IMMEDIATE: the write lock, from here to the commit
    # A new serial's bearing is made here, in this transaction (a refused upload leaves none);
    # two uploads making it at once collide on uq_bearings_lot_serial and the retry finds it.
    bearing_id = bearing_id_of(conn, lot_code, serial) or _new_bearing_id(
        session, lot_code, serial, meta, actor
    )
    meta = meta if meta.filename else replace(meta, filename=upload.filename)
    written = write_recording(
        conn,
        store,
        bearing_id=bearing_id,
        sha256=upload.sha256,
        size=upload.size,
        analysis=analysis,
        meta=meta,
        actor=actor,
        place=lambda: store.ensure_placed(upload.path, upload.sha256),
        audit_target=f"lot:{lot_code}/bearing:{serial}",
    )
    if written.outcome == "duplicate":
        upload.discard()
        return _answer_existing(
            session,
            written.recording_id,
            lot_code=lot_code,
            serial=serial,
            actor=actor,
            idempotency_key=idempotency_key,
            request_path=request_path,
        )
    if written.outcome == "repeat_taken":
        # As the offline lot manifest: one recording per bearing, speed and repeat.
        raise Conflict(
            f"repeat: bearing {serial!r} already has repeat {meta.repeat} at {meta.speed_rpm:g} rpm "
            f"(recording {written.recording_id}, other bytes); leave repeat out to store this one "
            f"as repeat {next_repeat(conn, bearing_id, meta.speed_rpm)}, or give an unused repeat "
            "number"
        )
    assert written.row is not None
    body = RecordingOut.of(
        written.row | {"id": written.recording_id}, lot=lot_code, serial=serial, duplicate=False
    ).model_dump()
    remember_idempotent(session, actor, idempotency_key, "POST", request_path, 201, body)
    return 201, body


def _new_bearing_id(
    session: Session, lot_code: str, serial: str, meta: RecordingMeta, actor: str
) -> int:
    """The id of the bearing made for this recording (``meta.new_bearing``), in the same
    transaction: a refused or rolled-back upload leaves no bearing. 404 without it."""
    if meta.new_bearing is None:
        get_bearing(session, lot_code, serial)  # the 404 naming what is missing
        raise AssertionError("unreachable")  # pragma: no cover
    bearing_role, grease = meta.new_bearing
    bearing = create_bearing(
        session,
        code=lot_code,
        serial=serial,
        bearing_role=bearing_role,
        grease_fraction=grease,
        actor=actor,
    )
    return bearing.id


def utc_time(value: dt.datetime | None) -> dt.datetime | None:
    """A client's time in UTC (a time without a zone is taken as UTC), as the database
    gives it back, so a 201 and a later GET show the same ISO 8601 text with ``+00:00``.

    Parameters
    ----------
    value : datetime or None
        E.g. the ``measured_at`` query parameter.

    Returns
    -------
    datetime or None
        Timezone-aware, UTC.
    """
    if value is None:
        return None
    return value.replace(tzinfo=dt.UTC) if value.tzinfo is None else value.astimezone(dt.UTC)


def store_recording_retrying(
    session: Session, *args: Any, **kwargs: Any
) -> tuple[int, dict[str, Any]]:
    """:func:`store_recording` and commit, in one transaction that
    :func:`app.recordings.write.retrying` tries again after an ``IntegrityError`` (a
    concurrent request committed the same unique key, recording, repeat or
    Idempotency-Key, first): the retry answers as for a repeat (200, existing id, or the
    stored Idempotency-Key answer), or takes the next free repeat. A 201 is only returned
    for a committed row."""

    def transaction() -> tuple[int, dict[str, Any]]:
        try:
            result = store_recording(session, *args, **kwargs)
            session.commit()
            return result
        except BaseException:
            session.rollback()
            raise

    return retrying(transaction)


def store_upload(
    session_factory: sessionmaker[Session],
    store: BlobStore,
    upload: Upload,
    analysis: Analysis,
    *,
    placed: dict[str, bool],
    **kwargs: Any,
) -> tuple[int, dict[str, Any]]:
    """fsync the received body, place it, write the rows and commit, in one worker thread;
    a 201 is only returned for a committed row.

    The temp file is fsync'd here (not when it was received: a refused body never is),
    then hard-linked into the store with its directory fsync, before the write
    transaction: outside the write lock (``placed["new"]`` tells the caller to remove
    it again, :func:`discard_new_blob`, if no row ends up referring to it). The session
    is made here for this one transaction (not the request-scoped ``SessionDep``,
    whose set-up and commit would be two more thread hops).

    Parameters
    ----------
    session_factory : sessionmaker
        The app's sessions.
    store : BlobStore
        The raw files.
    upload : Upload
        The received body (its temp file is kept; the caller removes it).
    analysis : Analysis
        What :func:`analyse` found in it.
    placed : dict
        Set ``placed["new"]`` to whether this call placed the raw file.
    **kwargs
        ``lot_code``, ``serial``, ``meta``, ``actor``, ``idempotency_key``,
        ``request_path`` of :func:`store_recording`.

    Returns
    -------
    (int, dict)
        The status (201 new, 200 the same bytes stored before, or an
        Idempotency-Key's stored status) and the recording's JSON.
    """
    if _store_module.FSYNC_UPLOADS:
        fsync_path(upload.path)
    placed["new"] = store.link_file(upload.path, upload.sha256)
    session = session_factory()
    try:
        return store_recording_retrying(session, store, upload, analysis, **kwargs)
    finally:
        session.close()


async def analyse_in_pool(pool: IngestPool | None, path: Path, **kwargs: Any) -> Analysis:
    """Parse and measure in the ingest process pool (other cores, and the event loop's
    GIL stays free); in a worker thread when there is no pool (the app runs without its
    lifespan).

    Parameters
    ----------
    pool : IngestPool or None
        The app's ingest pool (``app.state.ingest_pool``), if it has one.
    path : Path
        The received file.
    **kwargs
        The other arguments of :func:`app.recordings.service.analyse`.

    Returns
    -------
    Analysis
        What :func:`app.recordings.service.analyse` found in the file.
    """
    if pool is None:
        return await run_in_threadpool(analyse, path, **kwargs)
    return await pool.run(analyse, path, **kwargs)


async def analyse_and_store(
    session_factory: sessionmaker[Session],
    store: BlobStore,
    pool: IngestPool | None,
    upload: Upload,
    *,
    request_path: str,
    sample_rate_hz: float | None,
    variable: str | None,
    **store_kwargs: Any,
) -> tuple[int, dict[str, Any]]:
    """Parse and measure the received body (:func:`analyse_in_pool`), then store it
    (:func:`store_upload`, in a worker thread); the temp file is always removed, and a raw
    file placed for no row is removed again (:func:`app.recordings.service.discard_new_blob`).

    Parameters
    ----------
    session_factory : sessionmaker
        The app's sessions.
    store : BlobStore
        The raw files.
    pool : IngestPool or None
        The app's ingest pool, if it has one.
    upload : Upload
        The received body; its temp file is removed here.
    request_path : str
        The request's path and query (the Idempotency-Key's scope).
    sample_rate_hz : float or None
        [Hz]; needed when the file has none.
    variable : str or None
        The .mat variable / TDMS channel.
    **store_kwargs
        ``lot_code``, ``serial``, ``meta``, ``actor``, ``idempotency_key`` of
        :func:`store_recording`.

    Returns
    -------
    (int, dict)
        The status and the recording's JSON, as :func:`store_upload`.
    """
    placed: dict[str, bool] = {}  # set in the worker thread once the raw file is linked
    referenced = False
    try:
        check_content_type(upload.content_type, upload.filename)
        analysis = await analyse_in_pool(
            pool,
            upload.path,
            filename=upload.filename,
            content_type=upload.content_type,
            sample_rate_hz=sample_rate_hz,
            units=store_kwargs["meta"].units,
            variable=variable,
        )
        status, body = await run_in_threadpool(
            store_upload,
            session_factory,
            store,
            upload,
            analysis,
            placed=placed,
            request_path=request_path,
            **store_kwargs,
        )
        referenced = body.get("sha256") == upload.sha256
    finally:
        upload.discard()
        if placed.get("new") and not referenced:
            # Refused, or an idempotent replay of other bytes: no row, no file.
            await _discard_placed(session_factory, store, upload.sha256)
    return status, body


async def _discard_placed(
    session_factory: sessionmaker[Session], store: BlobStore, sha256: str
) -> None:
    """Remove a raw file placed for no row; when the database cannot be asked (it is down,
    or its disk is full), leave it to the sweeper (:mod:`app.recordings.sweep`) rather than
    hide the request's own error behind this one."""
    try:
        await run_in_threadpool(discard_new_blob, session_factory, store, sha256)
    except Exception:  # noqa: BLE001 - logged; the orphan sweep removes the file later
        log.warning("raw file %s placed for no row is left to the sweeper", sha256, exc_info=True)
