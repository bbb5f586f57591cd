"""Recordings: parse and measure at ingest, read them back, and accept lot zips.

Plain functions shared by the routers, the job worker (zip ingest) and the
CLI. Parsing is ``app.recordings.formats`` (the same code as the offline
``bearing-screen screen``); features are ``engine.signals.recording_features``,
computed once, here, and stored with the row. Writing one uploaded recording
(deduplicated, idempotent) is ``app.recordings.ingest``; the zip's job is
``app.recordings.tasks``; both write their rows with ``app.recordings.write``.
"""

from __future__ import annotations

import logging
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import Connection, bindparam, func, select
from sqlalchemy.orm import Session, sessionmaker

from app.auth.roles import may_add_reference
from app.core.bearing_roles import REFERENCE
from app.core.db import insert_or_ignore, session_scope
from app.core.errors import Conflict, Invalid, NotFound, TooLarge, UnsupportedMediaType
from app.core.models import Bearing, Blob, Job, Lot, Recording, utcnow
from app.core.settings import Settings
from app.jobs.service import enqueue
from app.lots.references import reference_refusal
from app.lots.service import CODE_RE, get_lot
from app.recordings import formats
from app.recordings.schemas import RecordingOut
from app.recordings.store import BlobStore, Upload
from engine import finite_json
from engine.signals import recording_features

RAW_CONTENT_TYPES = tuple(formats.CONTENT_TYPES)
log = logging.getLogger(__name__)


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
    features: dict[str, Any] = finite_json(recording_features(samples_m_s2, sample_rate_hz))
    return features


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


# Built once: building a select() costs more CPU than SQLite takes to run it.
_LOCK_BLOB = select(func.pg_advisory_xact_lock(bindparam("key")))
_LOCK_BEARING = (
    select(Bearing.id).where(Bearing.id == bindparam("id")).with_for_update(key_share=True)
)
_BLOB_ROW = select(Blob.sha256).where(Blob.sha256 == bindparam("sha256"))
_RECORDING_AT = (
    select(Recording, Bearing.serial, Lot.code)
    .join(Bearing, Recording.bearing_id == Bearing.id)
    .join(Lot, Bearing.lot_id == Lot.id)
)


def get_recording(session: Session, recording_id: int) -> Recording:
    """The recording row, or 404."""
    rec = session.get(Recording, recording_id)
    if rec is None:
        raise NotFound(f"recording {recording_id} does not exist")
    return rec


def recording_view(session: Session, recording_id: int) -> RecordingOut:
    """The API view of one recording, or 404."""
    row = session.execute(_RECORDING_AT.where(Recording.id == recording_id)).first()
    if row is None:
        raise NotFound(f"recording {recording_id} does not exist")
    rec, serial, code = row
    return RecordingOut.of(rec, lot=code, serial=serial)


def lock_blob(db: Session | Connection, sha256: str) -> None:
    """Hold the raw file of ``sha256`` for this transaction: placing it and referring to it
    (:func:`ensure_blob_row`) and removing an unreferenced one (:func:`discard_new_blob`)
    never overlap for the same bytes.

    PostgreSQL: a transaction advisory lock keyed by the digest's first 64 bits (released
    at commit or rollback). SQLite: nothing to do, a write transaction holds the one
    write lock already.
    """
    conn = db.connection() if isinstance(db, Session) else db
    if conn.dialect.name == "postgresql":
        key = int.from_bytes(bytes.fromhex(sha256[:16]), "big", signed=True)
        conn.execute(_LOCK_BLOB, {"key": key})


def lock_bearing(db: Session | Connection, bearing_id: int) -> None:
    """Hold a bearing for this transaction: repeat numbers and "the same bytes at this
    speed" are decided by one transaction at a time per bearing.

    PostgreSQL: ``SELECT ... FOR NO KEY UPDATE`` of the bearing's row (inserts that refer
    to the row still go on). SQLite: the write transaction holds the write lock already.
    """
    conn = db.connection() if isinstance(db, Session) else db
    if conn.dialect.name == "postgresql":
        conn.execute(_LOCK_BEARING, {"id": bearing_id})


def discard_new_blob(session_factory: Any, store: BlobStore, sha256: str) -> None:
    """Remove a raw file that no row refers to (a refused or replayed upload placed it).

    Under :func:`lock_blob`: a concurrent upload of the same bytes either committed its
    ``blobs`` row first (the file stays), or places the file again under the same lock
    after this removal (:meth:`BlobStore.ensure_placed`) before it refers to it.
    """
    with session_scope(session_factory) as session:
        lock_blob(session, sha256)
        if session.scalar(_BLOB_ROW, {"sha256": sha256}) is None:
            store.remove_new(sha256)


def discard_placed(session_factory: Any, store: BlobStore, digests: list[str], what: str) -> int:
    """Remove at once the raw files a failed request or ingest batch placed (``digests``:
    only those it placed new), each with :func:`discard_new_blob`: a file a committed row
    refers to (the same bytes stored by another upload) stays. Returns how many were
    looked at; when the database cannot be asked (the fault that failed the request), the
    rest are left to the sweeper (``app.recordings.sweeper``) and the log says so.

    Parameters
    ----------
    session_factory : sessionmaker
        The service's sessions.
    store : BlobStore
        The raw files.
    digests : list of str
        The sha256 of each file the failed work placed.
    what : str
        What failed, for the log ("lot zip upload", "ingest batch").
    """
    for done, sha256 in enumerate(digests):
        try:
            discard_new_blob(session_factory, store, sha256)
        except Exception:  # noqa: BLE001 - logged; the sweeper removes them later
            log.warning(
                "%s failed: %d raw file(s) it placed are left to the sweeper",
                what,
                len(digests) - done,
                exc_info=True,
            )
            return done
    return len(digests)


def ensure_blob_row(session: Session, store: BlobStore, sha256: str, size: int) -> None:
    """Add the ``blobs`` row of a raw file placed in the store, unless it is there.

    Takes :func:`lock_blob` first; a concurrent transaction adding the same row makes
    no error (``INSERT ... ON CONFLICT DO NOTHING``).

    Parameters
    ----------
    session : Session
        The transaction that will refer to the blob (flushed here: foreign keys
        are checked at once).
    store : BlobStore
        Where the file lies (its path relative to the data dir goes in the row).
    sha256 : str
        The file's hex digest.
    size : int
        Its size [bytes].

    Raises
    ------
    Conflict
        The file is not in the store (removed by a concurrent clean-up before this
        transaction held it): nothing may refer to it; send the request again.
    """
    lock_blob(session, sha256)
    if not store.exists(sha256):
        raise Conflict(
            f"the raw file {sha256} was removed by a concurrent clean-up while it was being "
            "stored; nothing was stored, send the request again"
        )
    session.flush()
    insert_blob_row(session.connection(), store, sha256, size)


def insert_blob_row(conn: Connection, store: BlobStore, sha256: str, size: int) -> None:
    """The ``blobs`` row of a raw file in the store, unless it is there
    (``INSERT ... ON CONFLICT DO NOTHING``: a concurrent transaction adding it is no
    error). The caller holds the blob (:func:`lock_blob`) and saw the file placed."""
    conn.execute(
        insert_or_ignore(Blob.__table__, conn.dialect.name),
        {
            "sha256": sha256,
            "size_bytes": size,
            "path": store.relative_path(sha256),
            "created_at": utcnow(),
        },
    )


# --- lot zips ------------------------------------------------------------------------


def zip_limits_of(settings: Settings) -> formats.ZipLimits:
    """The lot-zip bounds the settings give (``BEARING_SCREEN_MAX_MEMBER_MIB`` ...)."""
    return formats.ZipLimits(
        max_member_bytes=int(settings.max_member_mib * 2**20),
        max_manifest_bytes=int(settings.max_manifest_mib * 2**20),
        max_manifest_lines=settings.max_manifest_lines,
        max_ratio=settings.max_zip_ratio,
        max_lot_bytes=int(settings.max_lot_mib * 2**20),
    )


def check_lot_zip(
    path: Path, limits: formats.ZipLimits | None = None, *, uploader_role: str | None = None
) -> dict[str, Any]:
    """Refuse a zip that cannot be ingested as a whole, before any job or row exists.

    Not a zip, no manifest, a manifest line naming a missing file, an entry
    whose path leaves the lot (``..``): 422 listing every problem (file,
    manifest line, column). Unknown columns are only warnings. Past ``limits``
    (manifest bytes or lines, a member's declared size or ratio, the lot's total):
    413 naming the limit and its setting. Problems inside a recording's bytes are
    found by the job, which ingests the others (counting what actually inflates).
    A line with role ``reference`` sent by an ``uploader_role`` other than qa or admin:
    403 (None: not checked, e.g. the demo's own zips).
    """
    limits = limits or formats.ZipLimits()
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise Invalid(
            f"file: the body is not a zip file ({exc}); zip the folder holding manifest.csv "
            "and the recordings, and send the .zip as application/zip"
        ) from None
    with zf:
        try:
            rows, errors = formats.read_lot_manifest(zf, limits)
            formats.check_named_members(zf, [row.member for row in rows], limits)
        except formats.ZipLimitError as exc:
            raise TooLarge(f"{exc.file or 'zip'}: {exc.message}; nothing was stored") from None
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
    references = [row for row in rows if row.role == REFERENCE]
    if references and uploader_role is not None and not may_add_reference(uploader_role):
        raise reference_refusal(uploader_role, f"manifest.csv line {references[0].row}")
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


def accept_lot_zip(
    session: Session,
    store: BlobStore,
    upload: Upload,
    *,
    lot_code: str,
    actor: str,
    limits: formats.ZipLimits | None = None,
    uploader_role: str | None = None,
) -> Job:
    """Check a received lot zip, keep it as a blob and queue its ingest (POST /uploads).

    Parameters
    ----------
    session : Session
        The request's transaction (the job runs once it commits).
    store : BlobStore
        The raw files; the zip is moved into it.
    upload : Upload
        The received zip.
    lot_code : str
        The lot it belongs to.
    actor : str
        Who sent it.
    limits : ZipLimits, optional
        The bounds checked now and carried in the job's payload for its worker.
    uploader_role : str, optional
        The sender's role: reference lines need qa or admin (403).

    Returns
    -------
    Job
        The queued ``ingest_zip`` job.

    Raises
    ------
    Invalid, TooLarge
        An empty body, or a zip :func:`check_lot_zip` refuses (nothing stored).
    NotFound
        No such lot.
    """
    if upload.size == 0:
        raise Invalid("file: the body is empty (0 bytes); send the lot's .zip as the body")
    limits = limits or formats.ZipLimits()
    summary = check_lot_zip(upload.path, limits, uploader_role=uploader_role)
    summary["limits"] = limits.as_payload()
    lot = get_lot(session, lot_code)
    lock_blob(session, upload.sha256)  # no clean-up removes it between placing and the row
    store.put_file(upload.path, upload.sha256)
    return queue_lot_zip(
        session,
        store,
        lot=lot,
        sha256=upload.sha256,
        size=upload.size,
        filename=upload.filename,
        summary=summary,
        actor=actor,
    )


def accept_lot_zip_committed(
    session_factory: sessionmaker[Session],
    session: Session,
    store: BlobStore,
    upload: Upload,
    **kwargs: Any,
) -> Job:
    """:func:`accept_lot_zip` and its commit (POST /uploads); when either fails, the zip it
    placed in the store is removed at once (:func:`discard_placed`), not left for the
    sweeper. A zip that was in the store before (the same bytes uploaded earlier) is never
    removed here. ``kwargs`` are :func:`accept_lot_zip`'s."""
    placed_before = store.exists(upload.sha256)
    try:
        job = accept_lot_zip(session, store, upload, **kwargs)
        session.commit()  # here, not by the request's session: its failure is ours to undo
    except BaseException:
        session.rollback()
        if not placed_before and store.exists(upload.sha256):
            discard_placed(session_factory, store, [upload.sha256], "lot zip upload")
        raise
    return job


def queue_lot_zip(
    session: Session,
    store: BlobStore,
    *,
    lot: Lot,
    sha256: str,
    size: int,
    filename: str | None,
    summary: dict[str, Any],
    actor: str,
) -> Job:
    """The ``blobs`` row of a lot zip placed in the store, and the job that ingests it.

    Parameters
    ----------
    session : Session
        The transaction (the job runs once it commits).
    store : BlobStore
        Where the zip was placed.
    lot : Lot
        The lot the zip belongs to.
    sha256, size : str, int
        The zip's hex digest and size [bytes].
    filename : str or None
        Its name as sent.
    summary : dict
        :func:`check_lot_zip`'s answer (``recordings``, ``warnings``).
    actor : str
        Who sent it.

    Returns
    -------
    Job
        The queued ``ingest_zip`` job (``app.recordings.tasks.ingest_zip``).
    """
    ensure_blob_row(session, store, sha256, size)
    return enqueue(
        session,
        "ingest_zip",
        {
            "lot": lot.code,
            "zip_sha256": sha256,
            "recordings": summary["recordings"],
            "warnings": summary["warnings"],
            "filename": filename,
            "limits": summary.get("limits"),
        },
        actor=actor,
        lot_id=lot.id,
    )
