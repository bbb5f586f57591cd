"""Routes that receive recordings (one file, or a lot zip) and hand raw bytes back.

The body is streamed to disk (``store.receive_upload``, hashing as it goes),
parsed and measured in the ingest process pool (or a worker thread), and only
then fsync'd, placed and written in one short transaction: a slow client never
holds the database's write lock.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Header, Query, Request
from fastapi import Path as PathParam
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse
from sqlalchemy import bindparam, select
from sqlalchemy.orm import Session

from app.auth.deps import Reader, RigWriter
from app.core.db import SessionDep, read_connection, session_scope
from app.core.errors import MAX_ID, Invalid, NotFound
from app.core.models import Bearing, Blob, Job, Lot, Recording
from app.jobs.schemas import JobOut
from app.jobs.service import create_job
from app.lots.service import get_bearing, get_lot
from app.recordings import service
from app.recordings import store as _store_module
from app.recordings.formats import MAX_REPEAT
from app.recordings.schemas import RecordingOut
from app.recordings.store import BlobStore, Upload, fsync_path, receive_upload

router = APIRouter(prefix="/api/v1", tags=["recordings"])

Units = Literal["m/s^2", "m/s2", "m/s²", "g"]
"""The units of the samples (the parsers' names); g is scaled by standard gravity."""

BODY_DOC = {
    "requestBody": {
        "description": (
            "The recording: the raw body with its Content-Type (text/csv, audio/wav, "
            "application/x-npy, application/octet-stream = float32 LE, application/x-tdms, "
            "application/x-matlab-data), or multipart/form-data with the file in the part `file`."
        ),
        "required": True,
        "content": {
            ct: {"schema": {"type": "string", "format": "binary"}}
            for ct in (*service.RAW_CONTENT_TYPES,)
        }
        | {
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "properties": {"file": {"type": "string", "format": "binary"}},
                    "required": ["file"],
                }
            }
        },
    }
}
ZIP_DOC = {
    "requestBody": {
        "description": "A lot zip (manifest.csv + recordings): raw application/zip, or multipart `file`.",
        "required": True,
        "content": {
            "application/zip": {"schema": {"type": "string", "format": "binary"}},
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "properties": {"file": {"type": "string", "format": "binary"}},
                    "required": ["file"],
                }
            },
        },
    }
}
ERRORS: dict[int | str, dict[str, Any]] = {
    401: {"description": "no or bad credentials"},
    403: {"description": "the caller's role may not do this"},
    404: {"description": "unknown lot or bearing"},
    409: {
        "description": "Idempotency-Key reused for another request, or the repeat number is taken"
    },
    413: {"description": "body over BEARING_SCREEN_MAX_UPLOAD_MB"},
    415: {"description": "unsupported Content-Type"},
    422: {"description": "bad parameter or unreadable file; `detail` says which and why"},
}


def _store(request: Request) -> BlobStore:
    return request.app.state.blob_store


_LOT_ID = select(Lot.id).where(Lot.code == bindparam("code"))


def _check_target(request: Request, code: str, serial: str | None) -> None:
    # A read-only look before the body is read: a wrong URL fails fast (404)
    # without streaming megabytes; the write transaction checks again. One Core
    # query on a plain connection; the ORM look-up only to word a 404.
    factory = request.app.state.sessionmaker
    with read_connection(factory) as conn:
        if serial is None:
            found = conn.scalar(_LOT_ID, {"code": code})
        else:
            found = service.bearing_id_of(conn, code, serial)
    if found is None:
        with session_scope(factory, read_only=True) as session:
            if serial is None:
                get_lot(session, code)
            else:
                get_bearing(session, code, serial)


@router.post(
    "/lots/{code}/bearings/{serial}/recordings",
    status_code=201,
    response_model=RecordingOut,
    responses={
        **ERRORS,
        200: {"model": RecordingOut, "description": "the same bytes were stored already"},
    },
    openapi_extra=BODY_DOC,
)
async def post_recording(
    code: str,
    serial: str,
    request: Request,
    principal: RigWriter,
    speed_rpm: Annotated[
        float, Query(gt=0, le=100_000, allow_inf_nan=False, description="speed set point [rpm]")
    ],
    sample_rate_hz: Annotated[
        float | None,
        Query(
            gt=0,
            le=10_000_000,
            allow_inf_nan=False,
            description="[Hz]; needed when the file has none",
        ),
    ] = None,
    units: Annotated[Units, Query(description="m/s^2 (or m/s2) or g")] = "m/s^2",
    repeat: Annotated[
        int | None, Query(ge=1, le=MAX_REPEAT, description="1, 2 ...; default: the next one")
    ] = None,
    measured_speed_rpm: Annotated[
        float | None, Query(gt=0, le=100_000, allow_inf_nan=False)
    ] = None,
    axis: Annotated[str | None, Query(max_length=20)] = None,
    rig: Annotated[str | None, Query(max_length=100)] = None,
    operator: Annotated[str | None, Query(max_length=100)] = None,
    measured_at: Annotated[dt.datetime | None, Query(description="ISO 8601")] = None,
    variable: Annotated[
        str | None, Query(max_length=100, description=".mat variable / TDMS channel")
    ] = None,
    idempotency_key: Annotated[str | None, Header(max_length=200)] = None,
) -> JSONResponse:
    """One recording of one bearing at one speed: 201 with its id, sha256 and rms; 200 with the
    existing id when the same bytes were posted for this bearing and speed before."""
    settings = request.app.state.settings
    store = _store(request)
    await run_in_threadpool(_check_target, request, code, serial)
    # fsync'd later, in _store_and_commit's thread, before the file is placed.
    upload = await receive_upload(request, store, settings.max_upload_bytes, fsync=False)
    placed: dict[str, bool] = {}  # set in the worker thread once the raw file is linked
    referenced = False
    try:
        service.check_content_type(upload.content_type, upload.filename)
        analysis = await analyse_in_pool(
            request,
            upload.path,
            filename=upload.filename,
            content_type=upload.content_type,
            sample_rate_hz=sample_rate_hz,
            units=units,
            variable=variable,
        )
        meta = service.RecordingMeta(
            speed_rpm=speed_rpm,
            units=units,
            repeat=repeat,
            measured_speed_rpm=measured_speed_rpm,
            axis=axis,
            rig=rig,
            operator=operator,
            measured_at=measured_at,
            filename=upload.filename,
        )
        status, body = await run_in_threadpool(
            _store_and_commit,
            request,
            upload,
            analysis,
            code,
            serial,
            meta,
            principal.actor,
            idempotency_key,
            placed,
        )
        referenced = body.get("sha256") == upload.sha256
    finally:
        upload.discard()
        if placed.get("new") and not referenced:
            # Refused, or an idempotent replay of other bytes: no row, no file.
            await run_in_threadpool(
                service.discard_new_blob, request.app.state.sessionmaker, store, upload.sha256
            )
    return JSONResponse(body, status_code=status)


async def analyse_in_pool(request: Request, path: Path, **kwargs: Any) -> service.Analysis:
    """Parse and measure in the ingest process pool (other cores, and the event loop's
    GIL stays free); in a thread when the app runs without its lifespan."""
    pool = getattr(request.app.state, "ingest_pool", None)
    if pool is None:
        return await run_in_threadpool(service.analyse, path, **kwargs)
    return await pool.run(service.analyse, path, **kwargs)


def _store_and_commit(
    request: Request,
    upload: Upload,
    analysis: service.Analysis,
    code: str,
    serial: str,
    meta: service.RecordingMeta,
    actor: str,
    key: str | None,
    placed: dict[str, bool],
) -> tuple[int, dict[str, Any]]:
    """fsync the received body, place it, write the rows and commit, in one worker thread;
    a 201 is only sent for a committed row.

    The temp file is fsync'd here (not when it was received: a refused body never is),
    then hard-linked into the store with its directory fsync, before the write
    transaction: outside the write lock (``placed["new"]`` tells the caller to remove
    it again if no row ends up referring to it). The session is made here for this
    one transaction (not the request-scoped ``SessionDep``, whose set-up and commit
    would be two more thread hops).
    """
    if _store_module.FSYNC_UPLOADS:
        fsync_path(upload.path)
    placed["new"] = _store(request).link_file(upload.path, upload.sha256)
    session = request.app.state.sessionmaker()
    try:
        return service.store_recording_retrying(
            session,
            _store(request),
            upload,
            analysis,
            lot_code=code,
            serial=serial,
            meta=meta,
            actor=actor,
            idempotency_key=key,
            request_path=f"{request.url.path}?{request.url.query}",
        )
    finally:
        session.close()


@router.post(
    "/lots/{code}/uploads",
    status_code=202,
    response_model=JobOut,
    responses=ERRORS,
    openapi_extra=ZIP_DOC,
)
async def post_lot_zip(
    code: str, request: Request, session: SessionDep, principal: RigWriter
) -> JSONResponse:
    """A lot zip (manifest.csv + recordings): checked at once (422 for a missing manifest, a
    missing file, a ``..`` path), then ingested by a job that creates missing bearings."""
    settings = request.app.state.settings
    store = _store(request)
    await run_in_threadpool(_check_target, request, code, None)
    upload = await receive_upload(request, store, settings.max_upload_bytes)
    try:
        if upload.size == 0:
            raise Invalid("file: the body is empty (0 bytes); send the lot's .zip as the body")
        summary = await run_in_threadpool(service.check_lot_zip, upload.path)
        job = await run_in_threadpool(
            _queue_zip_job, session, store, upload, code, principal.actor, summary
        )
    except BaseException:
        upload.discard()
        raise
    dispatcher = getattr(request.app.state, "dispatcher", None)
    if dispatcher is not None:
        dispatcher.wake()
    return JSONResponse(JobOut.of(job).model_dump(mode="json"), status_code=202)


def _queue_zip_job(
    session: Session,
    store: BlobStore,
    upload: Upload,
    code: str,
    actor: str,
    summary: dict[str, Any],
) -> Job:
    """Keep the zip as a blob and queue its ingest; committed before the 202 goes out."""
    lot = get_lot(session, code)
    store.put_file(upload.path, upload.sha256)
    if session.get(Blob, upload.sha256) is None:
        session.add(
            Blob(
                sha256=upload.sha256,
                size_bytes=upload.size,
                path=store.relative_path(upload.sha256),
            )
        )
    job = create_job(
        session,
        "ingest_zip",
        {
            "lot": code,
            "zip_sha256": upload.sha256,
            "recordings": summary["recordings"],
            "warnings": summary["warnings"],
            "filename": upload.filename,
        },
        actor=actor,
        lot_id=lot.id,
    )
    session.commit()  # committed before the dispatcher is woken and before the 202
    return job


@router.get("/recordings/{recording_id}", response_model=RecordingOut, responses=ERRORS)
def get_recording(
    recording_id: Annotated[int, PathParam(ge=1, le=MAX_ID)], session: SessionDep, principal: Reader
) -> dict[str, Any]:
    """One recording's metadata and features."""
    row = session.execute(
        select(Recording, Bearing.serial, Lot.code)
        .join(Bearing, Recording.bearing_id == Bearing.id)
        .join(Lot, Bearing.lot_id == Lot.id)
        .where(Recording.id == recording_id)
    ).first()
    if row is None:
        raise NotFound(f"recording {recording_id} does not exist")
    rec, serial, code = row
    return service.recording_json(rec, lot_code=code, serial=serial)


@router.get(
    "/recordings/{recording_id}/raw",
    response_class=FileResponse,
    responses={
        **ERRORS,
        200: {
            "description": "the raw bytes exactly as uploaded",
            "content": {
                "application/octet-stream": {"schema": {"type": "string", "format": "binary"}}
            },
        },
    },
)
def get_raw(
    recording_id: Annotated[int, PathParam(ge=1, le=MAX_ID)],
    request: Request,
    session: SessionDep,
    principal: Reader,
) -> FileResponse:
    """The raw bytes exactly as uploaded."""
    rec = session.get(Recording, recording_id)
    if rec is None:
        raise NotFound(f"recording {recording_id} does not exist")
    return FileResponse(
        _store(request).path(rec.sha256),
        media_type="application/octet-stream",
        filename=rec.filename or f"recording-{rec.id}.bin",
    )
