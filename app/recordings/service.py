"""Recordings: parse and measure at ingest, store the raw bytes once, deduplicate.

Plain functions shared by the routers, the job worker (zip ingest) and the
CLI. Parsing is ``app.recordings.formats`` (the same code as the offline
``bearing-screen screen``); features are ``engine.signals.recording_features``,
computed once, here, and stored with the row.
"""

from __future__ import annotations

import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import Connection, bindparam, func, insert, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.core.errors import Conflict, Invalid, UnsupportedMediaType
from app.core.models import AuditEntry, Bearing, Blob, IdempotencyKey, Lot, Recording, utcnow
from app.lots.service import CODE_RE, get_bearing
from app.recordings import formats
from app.recordings.store import BlobStore, Upload
from engine import finite_json

RAW_CONTENT_TYPES = tuple(formats.CONTENT_TYPES)
MAX_SPEED_RPM = 100_000.0


@dataclass(frozen=True)
class Analysis:
    """What ingest learns from a recording's bytes."""

    features: dict[str, Any]
    n_samples: int
    sample_rate_hz: float
    source_format: str

    @property
    def rms_m_s2(self) -> float:
        """The rms [m/s^2] (mean removed), the screening's input."""
        return float(self.features["rms_m_s2"])


def features_of(samples_m_s2: np.ndarray, sample_rate_hz: float) -> dict[str, Any]:
    """The ingest features (``engine.signals.recording_features``), JSON-safe."""
    from engine.signals import recording_features

    return finite_json(recording_features(samples_m_s2, sample_rate_hz))


def check_content_type(content_type: str | None, filename: str | None) -> None:
    """415 for a raw body whose Content-Type no parser reads (multipart uses the file name)."""
    ct = (content_type or "").split(";")[0].strip().lower()
    if filename is None and ct not in formats.CONTENT_TYPES:
        raise UnsupportedMediaType(
            f"Content-Type {ct or '(none)'!r} is not a recording format; send the raw body with "
            f"one of {', '.join(RAW_CONTENT_TYPES)}, or multipart/form-data with the file in "
            "the part named 'file'"
        )


def analyse(
    path: Path,
    *,
    filename: str | None,
    content_type: str | None,
    sample_rate_hz: float | None,
    units: str,
    variable: str | None = None,
) -> Analysis:
    """Parse a received file and compute its features (422/415 with the parser's message)."""
    data = path.read_bytes()
    if not data:
        raise Invalid(
            "file: the body is empty (0 bytes); send the recording's bytes as the body, or "
            "as the multipart part named 'file'"
        )
    ct = (content_type or "").split(";")[0].strip().lower()
    if filename and ct in ("", "application/octet-stream", "text/plain"):
        ct = ""  # browsers label unknown files octet-stream: let the extension decide
    try:
        parsed = formats.parse_recording(
            data,
            filename=filename,
            content_type=ct or None,
            sample_rate_hz=sample_rate_hz,
            units=units,
            variable=variable,
        )
    except formats.RecordingError as exc:
        if exc.field == "content_type":
            raise UnsupportedMediaType(f"content_type: {exc.message}") from None
        raise Invalid(f"{exc.field or 'file'}: {exc.message}") from None
    features = features_of(parsed.samples_m_s2, parsed.sample_rate_hz)
    if features.get("rms_m_s2") is None:
        # Finite samples whose squares overflow (|x| near 1e154 and up): no rms to screen.
        peak = float(np.max(np.abs(parsed.samples_m_s2)))
        raise Invalid(
            f"file: the samples reach {peak:.3g} m/s^2, too large to compute an rms (it "
            "overflows); check the file's units and scaling (an accelerometer reads at most "
            "about 1e6 m/s^2)"
        )
    return Analysis(
        features=features,
        n_samples=int(parsed.samples_m_s2.size),
        sample_rate_hz=float(parsed.sample_rate_hz),
        source_format=parsed.source_format,
    )


def check_speed(speed_rpm: float, field: str = "speed_rpm") -> float:
    """The speed set point must be in (0, 100000] rpm."""
    if not (math.isfinite(speed_rpm) and 0 < speed_rpm <= MAX_SPEED_RPM):
        raise Invalid(
            f"{field}: {speed_rpm:g} rpm is outside (0, {MAX_SPEED_RPM:g}] rpm; give the shaft speed in rpm"
        )
    return speed_rpm


def recording_json(rec: Recording, *, lot_code: str, serial: str) -> dict[str, Any]:
    """The API view of a recording."""
    return {
        "id": rec.id,
        "lot": lot_code,
        "serial": serial,
        "speed_rpm": rec.speed_rpm,
        "measured_speed_rpm": rec.measured_speed_rpm,
        "repeat": rec.repeat,
        "sample_rate_hz": rec.sample_rate_hz,
        "units": rec.units,
        "axis": rec.axis,
        "rig": rec.rig,
        "operator": rec.operator,
        "measured_at": rec.measured_at.isoformat() if rec.measured_at else None,
        "sha256": rec.sha256,
        "filename": rec.filename,
        "source_format": rec.source_format,
        "n_samples": rec.n_samples,
        "rms_m_s2": rec.rms_m_s2,
        "features": rec.features_json,
        "created_at": rec.created_at.isoformat(),
        "created_by": rec.created_by,
    }


def _next_repeat(db: Session | Connection, bearing_id: int, speed_rpm: float) -> int:
    # MAX over the unique key's index (bearing_id, speed_rpm, ...); no repeat yet: 1.
    top = db.scalar(_MAX_REPEAT, {"bearing_id": bearing_id, "speed_rpm": speed_rpm})
    return (top or 0) + 1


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


@dataclass(frozen=True)
class RecordingMeta:
    """What the client says about a recording (query parameters or manifest columns)."""

    speed_rpm: float
    units: str = "m/s^2"
    repeat: int | None = None
    measured_speed_rpm: float | None = None
    axis: str | None = None
    rig: str | None = None
    operator: str | None = None
    measured_at: Any = None
    filename: str | None = None


# The statements of every upload, built once: building a select() costs 0.3-0.5 ms of
# CPU, more than SQLite takes to run it (about 0.06 ms for these indexed look-ups).
_AT_SPEED = (
    Recording.bearing_id == bindparam("bearing_id"),
    Recording.speed_rpm == bindparam("speed_rpm"),
)
_BEARING_ID = (
    select(Bearing.id)
    .join(Lot, Bearing.lot_id == Lot.id)
    .where(Lot.code == bindparam("code"), Bearing.serial == bindparam("serial"))
)
_SAME_RECORDING = select(Recording.id).where(*_AT_SPEED, Recording.sha256 == bindparam("sha256"))
_REPEAT_TAKEN = select(Recording.id).where(*_AT_SPEED, Recording.repeat == bindparam("repeat"))
_MAX_REPEAT = select(func.max(Recording.repeat)).where(*_AT_SPEED)
_BLOB_STORED = select(Blob.sha256).where(Blob.sha256 == bindparam("sha256"))
_INSERT_BLOB = insert(Blob)
_INSERT_RECORDING = insert(Recording)
_INSERT_AUDIT = insert(AuditEntry)


def bearing_id_of(db: Session | Connection, lot_code: str, serial: str) -> int | None:
    """The id of a lot's bearing, or None: one indexed Core query (every upload asks)."""
    return db.scalar(_BEARING_ID, {"code": lot_code, "serial": serial})


def _same_recording_id(
    db: Session | Connection, bearing_id: int, speed_rpm: float, sha256: str
) -> int | None:
    """The recording with these bytes at this bearing and speed (the unique key), if any."""
    return db.scalar(
        _SAME_RECORDING, {"bearing_id": bearing_id, "speed_rpm": speed_rpm, "sha256": sha256}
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
    body = recording_json(existing, lot_code=lot_code, serial=serial) | {"duplicate": True}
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
    :meth:`BlobStore.link_file`); here, under the lock, it is checked to be
    still there. If no row ends up referring to it, :func:`discard_new_blob`
    removes it again.

    "The same bytes at the same bearing and speed" is the table's unique key
    (``uq_recordings_bearing_speed_sha``). It is looked up first; a concurrent
    transaction that inserts the same key between that look-up and this insert
    (possible on a server database; SQLite's single writer rules it out) makes
    the insert raise ``IntegrityError``: the caller rolls back and calls again,
    and the second call finds the committed row and answers 200
    (:func:`store_recording_retrying`).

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
    bearing_id = bearing_id_of(conn, lot_code, serial)
    if bearing_id is None:
        get_bearing(session, lot_code, serial)  # the 404 naming what is missing
        raise AssertionError("unreachable")  # pragma: no cover
    same = _same_recording_id(conn, bearing_id, meta.speed_rpm, upload.sha256)
    if same is not None:
        upload.discard()
        return _answer_existing(
            session,
            same,
            lot_code=lot_code,
            serial=serial,
            actor=actor,
            idempotency_key=idempotency_key,
            request_path=request_path,
        )
    if meta.repeat is not None:
        taken = conn.scalar(
            _REPEAT_TAKEN,
            {"bearing_id": bearing_id, "speed_rpm": meta.speed_rpm, "repeat": meta.repeat},
        )
        if taken is not None:
            # As the offline lot manifest: one recording per bearing, speed and repeat.
            raise Conflict(
                f"repeat: bearing {serial!r} already has repeat {meta.repeat} at {meta.speed_rpm:g} rpm "
                f"(recording {taken}, other bytes); leave repeat out to store this one as repeat "
                f"{_next_repeat(session, bearing_id, meta.speed_rpm)}, or give an unused repeat number"
            )
    store.ensure_placed(upload.path, upload.sha256)
    if conn.scalar(_BLOB_STORED, {"sha256": upload.sha256}) is None:
        conn.execute(
            _INSERT_BLOB,
            {
                "sha256": upload.sha256,
                "size_bytes": upload.size,
                "path": store.relative_path(upload.sha256),
            },
        )
    row = {
        "bearing_id": bearing_id,
        "speed_rpm": meta.speed_rpm,
        "measured_speed_rpm": meta.measured_speed_rpm,
        "repeat": meta.repeat or _next_repeat(conn, bearing_id, meta.speed_rpm),
        "sample_rate_hz": analysis.sample_rate_hz,
        "units": meta.units,
        "axis": meta.axis,
        "rig": meta.rig,
        "operator": meta.operator,
        "measured_at": meta.measured_at,
        "sha256": upload.sha256,
        "filename": meta.filename or upload.filename,
        "source_format": analysis.source_format,
        "n_samples": analysis.n_samples,
        "rms_m_s2": analysis.rms_m_s2,
        "features_json": analysis.features,
        "created_at": utcnow(),
        "created_by": actor,
    }
    rec_id = conn.execute(_INSERT_RECORDING, row).inserted_primary_key[0]
    conn.execute(
        _INSERT_AUDIT,
        {
            "at": row["created_at"],
            "actor": actor,
            "action": "recording.create",
            "target": f"lot:{lot_code}/bearing:{serial}/recording:{rec_id}",
            "detail_json": {"sha256": upload.sha256, "speed_rpm": meta.speed_rpm},
        },
    )
    body = _recording_body(rec_id, row, lot_code=lot_code, serial=serial) | {"duplicate": False}
    remember_idempotent(session, actor, idempotency_key, "POST", request_path, 201, body)
    return 201, body


def _recording_body(
    rec_id: int, row: dict[str, Any], *, lot_code: str, serial: str
) -> dict[str, Any]:
    """:func:`recording_json` of a row just inserted (its values, not an ORM object)."""
    measured_at = row["measured_at"]
    return {
        "id": rec_id,
        "lot": lot_code,
        "serial": serial,
        "speed_rpm": row["speed_rpm"],
        "measured_speed_rpm": row["measured_speed_rpm"],
        "repeat": row["repeat"],
        "sample_rate_hz": row["sample_rate_hz"],
        "units": row["units"],
        "axis": row["axis"],
        "rig": row["rig"],
        "operator": row["operator"],
        "measured_at": measured_at.isoformat() if measured_at else None,
        "sha256": row["sha256"],
        "filename": row["filename"],
        "source_format": row["source_format"],
        "n_samples": row["n_samples"],
        "rms_m_s2": row["rms_m_s2"],
        "features": row["features_json"],
        "created_at": row["created_at"].isoformat(),
        "created_by": row["created_by"],
    }


def store_recording_retrying(
    session: Session, *args: Any, **kwargs: Any
) -> tuple[int, dict[str, Any]]:
    """:func:`store_recording` and commit; once more in a new transaction after an
    ``IntegrityError`` (a concurrent request committed the same unique key, recording,
    blob or Idempotency-Key, first): the retry answers as for a repeat (200, existing id,
    or the stored Idempotency-Key answer). A 201 is only returned for a committed row."""
    for attempt in (1, 2):
        try:
            result = store_recording(session, *args, **kwargs)
            session.commit()
            return result
        except IntegrityError:
            session.rollback()
            if attempt == 2:
                raise
        except BaseException:
            session.rollback()
            raise
    raise AssertionError("unreachable")  # pragma: no cover


def discard_new_blob(session_factory: Any, store: BlobStore, sha256: str) -> None:
    """Remove a raw file that no row refers to (a refused or replayed upload placed it).

    Under the write lock (an IMMEDIATE transaction), so a concurrent upload of
    the same bytes either committed its row first (the file stays) or finds the
    file gone in its own transaction and places it again.
    """
    from app.core.db import session_scope

    with session_scope(session_factory) as session:
        if session.get(Blob, sha256) is None:
            store.remove_new(sha256)


def list_recordings(session: Session, lot_code: str, serial: str) -> list[dict[str, Any]]:
    """Every recording of a bearing, by speed then repeat."""
    bearing = get_bearing(session, lot_code, serial)
    rows = session.scalars(
        select(Recording)
        .where(Recording.bearing_id == bearing.id)
        .order_by(Recording.speed_rpm, Recording.repeat)
    )
    return [recording_json(r, lot_code=lot_code, serial=serial) for r in rows]


# --- lot zips ------------------------------------------------------------------------


def check_lot_zip(path: Path) -> dict[str, Any]:
    """Refuse a zip that cannot be ingested as a whole, before any job or row exists.

    Not a zip, no manifest, a manifest line naming a missing file, an entry
    whose path leaves the lot (``..``): 422 listing every problem (file,
    manifest line, column). Unknown columns are only warnings. Problems inside
    a recording's bytes are found by the job, which ingests the others.
    """
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise Invalid(
            f"file: the body is not a zip file ({exc}); zip the folder holding manifest.csv "
            "and the recordings, and send the .zip as application/zip"
        ) from None
    with zf:
        try:
            rows, errors = formats.read_lot_manifest(zf)
        except formats.LotZipError as exc:
            where = ", ".join(
                p
                for p in (
                    exc.file,
                    f"line {exc.row}" if exc.row else None,
                    f"column {exc.column}" if exc.column else None,
                )
                if p
            )
            raise Invalid(f"{where or 'zip'}: {exc.message}") from None
    warnings = [e for e in errors if e.warning]
    fatal = [e for e in errors if e not in warnings]
    # The job creates missing bearings: their serials must be ones the API can address
    # (POST /lots/{code}/bearings refuses the others), e.g. no '/', at most 100 characters.
    fatal += [
        formats.LotError(
            row.file,
            row.row,
            "serial",
            f"The serial {row.serial[:120]!r} is not allowed; use 1-100 letters, digits, '.', "
            "'_' or '-' (it appears in URLs), starting with a letter or digit.",
        )
        for row in rows
        if not CODE_RE.match(row.serial)
    ]
    if fatal:
        shown = "; ".join(str(e).rstrip(". ") for e in fatal[:20])  # each ends a sentence
        more = f" (and {len(fatal) - 20} more)" if len(fatal) > 20 else ""
        raise Invalid(
            f"the lot zip has {len(fatal)} problem(s), nothing was stored: {shown}{more}. "
            "Fix manifest.csv or the zip and upload it again"
        )
    if not rows:
        raise Invalid("manifest.csv: it lists no recordings; add one line per recording")
    return {"recordings": len(rows), "warnings": [str(w) for w in warnings]}
