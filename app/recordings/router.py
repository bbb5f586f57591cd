"""Routes that receive recordings (one file, or a lot zip) and hand raw bytes back.

The body is streamed to disk (``store.receive_upload``, hashing as it goes),
parsed and measured in the ingest process pool (or a worker thread), and only
then fsync'd, placed and written in one short transaction: a slow client never
holds the database's write lock.
"""

from __future__ import annotations

import datetime as dt
from typing import Annotated

from fastapi import APIRouter, Header, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse

from app.auth.deps import Reader, RigWriter
from app.core.bearing_roles import BearingRole
from app.core.deps import IdPath, LotCodePath, SerialPath, SessionDep
from app.core.openapi import UPLOAD_ERRORS, file_body_doc
from app.jobs.schemas import JobOut
from app.recordings import ingest, service, targets
from app.recordings.formats import MAX_REPEAT, MAX_SPEED_RPM
from app.recordings.schemas import BODY_DOC, RecordingOut, Units
from app.recordings.store import BlobStore, receive_upload
from app.recordings.write import RecordingMeta

router = APIRouter(tags=["recordings"])

ZIP_DOC = file_body_doc(
    "A lot zip (manifest.csv + recordings): raw application/zip, or multipart `file`.",
    ["application/zip"],
)


def _store(request: Request) -> BlobStore:
    store: BlobStore = request.app.state.blob_store
    return store


NewBearingRole = Annotated[
    BearingRole | None,
    Query(
        description="create the bearing with this role if it does not exist yet, in the "
        "recording's own transaction (a refused upload leaves no bearing); without it an "
        "unknown serial is a 404. Ignored when the bearing exists"
    ),
]
NewBearingGrease = Annotated[
    float | None,
    Query(
        gt=0,
        le=1,
        allow_inf_nan=False,
        description="the known grease fraction of a new reference bearing (bearing_role=reference)",
    ),
]


@router.post(
    "/lots/{code}/bearings/{serial}/recordings",
    status_code=201,
    response_model=RecordingOut,
    responses={
        **UPLOAD_ERRORS,
        200: {"model": RecordingOut, "description": "the same bytes were stored already"},
    },
    openapi_extra=BODY_DOC,
)
async def post_recording(
    code: LotCodePath,
    serial: SerialPath,
    request: Request,
    principal: RigWriter,
    speed_rpm: Annotated[
        float,
        Query(gt=0, le=MAX_SPEED_RPM, allow_inf_nan=False, description="speed set point [rpm]"),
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
    units: Annotated[
        Units, Query(description="m/s^2 or g (m/s2 and m/s² are read as m/s^2)")
    ] = "m/s^2",
    repeat: Annotated[
        int | None, Query(ge=1, le=MAX_REPEAT, description="1, 2 ...; default: the next one")
    ] = None,
    measured_speed_rpm: Annotated[
        float | None, Query(gt=0, le=MAX_SPEED_RPM, allow_inf_nan=False)
    ] = None,
    axis: Annotated[str | None, Query(max_length=20)] = None,
    rig: Annotated[str | None, Query(max_length=100)] = None,
    operator: Annotated[str | None, Query(max_length=100)] = None,
    measured_at: Annotated[dt.datetime | None, Query(description="ISO 8601")] = None,
    variable: Annotated[
        str | None, Query(max_length=100, description=".mat variable / TDMS channel")
    ] = None,
    idempotency_key: Annotated[str | None, Header(max_length=200)] = None,
    bearing_role: NewBearingRole = None,
    grease_fraction: NewBearingGrease = None,
) -> JSONResponse:
    """One recording of one bearing at one speed: 201 with its id, sha256 and rms; 200 with the
    existing id when the same bytes were posted for this bearing and speed before."""
    factory = request.app.state.sessionmaker
    if (
        bearing_role is None
        and grease_fraction is None
        and targets.known_upload_target(factory, code, serial)
    ):
        new_bearing = None  # found before (bearings are never deleted); no thread hop
    else:
        new_bearing = await run_in_threadpool(
            targets.check_new_bearing_target, factory, code, serial, bearing_role, grease_fraction
        )
    # fsync'd later, in ingest.store_upload's thread, before the file is placed.
    upload = await receive_upload(
        request, _store(request), request.app.state.settings.max_upload_bytes, fsync=False
    )
    meta = RecordingMeta(
        speed_rpm=speed_rpm,
        units=units,
        repeat=repeat,
        measured_speed_rpm=measured_speed_rpm,
        axis=axis,
        rig=rig,
        operator=operator,
        measured_at=ingest.utc_time(measured_at),
        filename=upload.filename,
        new_bearing=new_bearing,
    )
    status, body = await ingest.analyse_and_store(
        request.app.state.sessionmaker,
        _store(request),
        getattr(request.app.state, "ingest_pool", None),
        upload,
        request_path=f"{request.url.path}?{request.url.query}",
        sample_rate_hz=sample_rate_hz,
        variable=variable,
        lot_code=code,
        serial=serial,
        meta=meta,
        actor=principal.actor,
        idempotency_key=idempotency_key,
    )
    return JSONResponse(body, status_code=status)


@router.post(
    "/lots/{code}/uploads",
    status_code=202,
    response_model=JobOut,
    responses=UPLOAD_ERRORS,
    openapi_extra=ZIP_DOC,
)
async def upload_lot_zip(
    code: LotCodePath, request: Request, session: SessionDep, principal: RigWriter
) -> JSONResponse:
    """A lot zip (manifest.csv + recordings): checked at once (422 for a missing manifest, a
    missing file, a ``..`` path), then ingested by a job that creates missing bearings."""
    store = _store(request)
    await run_in_threadpool(targets.check_upload_target, request.app.state.sessionmaker, code, None)
    settings = request.app.state.settings
    upload = await receive_upload(request, store, settings.max_upload_bytes)
    try:
        job = await run_in_threadpool(
            service.accept_lot_zip_committed,
            request.app.state.sessionmaker,
            session,
            store,
            upload,
            lot_code=code,
            actor=principal.actor,
            limits=service.zip_limits_of(settings),
            uploader_role=principal.role,
        )
    except BaseException:
        upload.discard()
        raise
    # Committed before the 202 is sent (the commit wakes the dispatcher).
    return JSONResponse(JobOut.model_validate(job).model_dump(mode="json"), status_code=202)


@router.get("/recordings/{recording_id}", response_model=RecordingOut, responses=UPLOAD_ERRORS)
def get_recording(recording_id: IdPath, session: SessionDep, principal: Reader) -> RecordingOut:
    """One recording's metadata and features."""
    return service.recording_view(session, recording_id)


@router.get(
    "/recordings/{recording_id}/raw",
    response_class=FileResponse,
    responses={
        **UPLOAD_ERRORS,
        200: {
            "description": "the raw bytes exactly as uploaded",
            "content": {
                "application/octet-stream": {"schema": {"type": "string", "format": "binary"}}
            },
        },
    },
)
def get_recording_raw(
    recording_id: IdPath,
    request: Request,
    session: SessionDep,
    principal: Reader,
) -> FileResponse:
    """The raw bytes exactly as uploaded."""
    rec = service.get_recording(session, recording_id)
    return FileResponse(
        _store(request).path(rec.sha256),
        media_type="application/octet-stream",
        filename=rec.filename or f"recording-{rec.id}.bin",
    )
