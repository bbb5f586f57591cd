"""The one write path of recording rows, and its one retry.

Both ways a recording enters the database write it here: an upload over REST
(:func:`app.recordings.ingest.store_recording`, one recording per transaction) and
the lot-zip ingest job (:mod:`app.recordings.tasks`, a batch of recordings per
transaction of the job's attempt). :func:`write_recording` holds the bearing, looks
for the same bytes at the same bearing and speed, checks a given repeat number or
takes the next one, holds and places the raw file, refers to it (its ``blobs`` row,
``INSERT ... ON CONFLICT DO NOTHING``) and inserts the row; :func:`retrying` runs a
whole transaction again when a concurrent one took a unique key first.

Each caller words its own answers: an upload's same bytes are a 200 with the existing
id and a taken repeat a 409; a zip's are counted as duplicates and refused with the
manifest line. Bearings are each caller's too (an upload makes a new serial's bearing
with :func:`app.lots.service.create_bearing`, a zip with ``ON CONFLICT DO NOTHING``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

from sqlalchemy import Connection, bindparam, case, func, insert, select
from sqlalchemy.exc import IntegrityError

from app.core.models import AuditEntry, Recording, utcnow
from app.recordings.service import Analysis, insert_blob_row, lock_bearing, lock_blob
from app.recordings.store import BlobStore

T = TypeVar("T")

WRITE_ATTEMPTS = 4
"""Tries of a transaction that writes recordings, when a concurrent one took one of its
unique keys first (recording, repeat, bearing serial, Idempotency-Key)."""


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
    new_bearing: tuple[str, float | None] | None = None
    """(bearing role, grease_fraction) of the bearing to create, in the recording's
    transaction, when it does not exist yet; None: the bearing must exist (404)."""


@dataclass(frozen=True)
class Written:
    """What :func:`write_recording` did.

    ``outcome``: ``"created"`` (``recording_id`` is the new row, ``row`` its values),
    ``"duplicate"`` (the same bytes are stored at this bearing and speed as
    ``recording_id``; nothing written) or ``"repeat_taken"`` (the given repeat is
    ``recording_id``'s, other bytes; nothing written).
    """

    outcome: Literal["created", "duplicate", "repeat_taken"]
    recording_id: int
    row: dict[str, Any] | None = None


# The statements of every upload, built once: building a select() costs 0.3-0.5 ms of
# CPU, more than SQLite takes to run it (about 0.06 ms for these indexed look-ups).
_AT_SPEED = (
    Recording.bearing_id == bindparam("bearing_id"),
    Recording.speed_rpm == bindparam("speed_rpm"),
)
_REPEAT_TAKEN = select(Recording.id).where(*_AT_SPEED, Recording.repeat == bindparam("repeat"))
_MAX_REPEAT = select(func.max(Recording.repeat)).where(*_AT_SPEED)
# The same bytes and the top repeat at once: one statement of every upload fewer.
_SAME_AND_TOP = select(
    func.max(case((Recording.sha256 == bindparam("sha256"), Recording.id))),
    func.max(Recording.repeat),
).where(*_AT_SPEED)
_INSERT_RECORDING = insert(Recording)
_INSERT_AUDIT = insert(AuditEntry)


def next_repeat(conn: Connection, bearing_id: int, speed_rpm: float) -> int:
    """The repeat a new recording of this bearing at this speed gets: the largest + 1."""
    # MAX over the unique key's index (bearing_id, speed_rpm, ...); no repeat yet: 1.
    top = conn.scalar(_MAX_REPEAT, {"bearing_id": bearing_id, "speed_rpm": speed_rpm})
    return (top or 0) + 1


def same_recording_and_top_repeat(
    conn: Connection, bearing_id: int, speed_rpm: float, sha256: str
) -> tuple[int | None, int | None]:
    """The recording with these bytes at this bearing and speed (the unique key), if any,
    and the largest repeat there (None: none yet), in one statement."""
    same, top = conn.execute(
        _SAME_AND_TOP, {"bearing_id": bearing_id, "speed_rpm": speed_rpm, "sha256": sha256}
    ).one()
    return same, top


def write_recording(
    conn: Connection,
    store: BlobStore,
    *,
    bearing_id: int,
    sha256: str,
    size: int,
    analysis: Analysis,
    meta: RecordingMeta,
    actor: str,
    place: Callable[[], object],
    audit_target: str | None,
) -> Written:
    """Write one recording's row in the caller's transaction, unless its bytes are there.

    One transaction at a time decides for a bearing (:func:`lock_bearing`: the
    bearing's row ``FOR NO KEY UPDATE`` on PostgreSQL, the single writer on SQLite;
    a caller writing several bearings holds them first, in id order): "the same bytes
    at the same bearing and speed" (``uq_recordings_bearing_speed_sha``) and the repeat
    (``uq_recordings_bearing_speed_repeat``) are looked up, then inserted, with no other
    writer of that bearing in between. The unique keys stay the last word: an
    ``IntegrityError`` is for :func:`retrying` to handle.

    The raw file is held (:func:`lock_blob`) from before it is checked to be in the
    store until the commit, so no clean-up of an unreferenced file removes it meanwhile.

    Parameters
    ----------
    conn : Connection
        The write transaction's connection.
    store : BlobStore
        The raw files.
    bearing_id : int
        The recording's bearing.
    sha256, size : str, int
        The raw bytes' hex digest and size [bytes].
    analysis : Analysis
        What ingest measured in them.
    meta : RecordingMeta
        Speed, units, repeat (None: the next one), the client's other fields.
    actor : str
        Who writes.
    place : callable
        Puts the raw file in the store if it is not there (called holding the blob).
    audit_target : str or None
        The bearing's audit target (``lot:{code}/bearing:{serial}``): a
        ``recording.create`` audit row for this recording; None: the caller audits
        (e.g. once per batch).

    Returns
    -------
    Written
        Created, a duplicate of a stored recording, or refused for a taken repeat.
    """
    lock_bearing(conn, bearing_id)
    same, top = same_recording_and_top_repeat(conn, bearing_id, meta.speed_rpm, sha256)
    if same is not None:
        return Written("duplicate", same)
    if meta.repeat is not None:
        taken = conn.scalar(
            _REPEAT_TAKEN,
            {"bearing_id": bearing_id, "speed_rpm": meta.speed_rpm, "repeat": meta.repeat},
        )
        if taken is not None:
            return Written("repeat_taken", taken)
    lock_blob(conn, sha256)  # no clean-up removes the file from here to the commit
    place()
    insert_blob_row(conn, store, sha256, size)
    row = {
        "bearing_id": bearing_id,
        "speed_rpm": meta.speed_rpm,
        "measured_speed_rpm": meta.measured_speed_rpm,
        "repeat": meta.repeat or (top or 0) + 1,  # as next_repeat, under the bearing's hold
        "sample_rate_hz": analysis.sample_rate_hz,
        "units": meta.units,
        "axis": meta.axis,
        "rig": meta.rig,
        "operator": meta.operator,
        "measured_at": meta.measured_at,
        "sha256": sha256,
        "filename": meta.filename,
        "source_format": analysis.source_format,
        "n_samples": analysis.n_samples,
        "rms_m_s2": analysis.rms_m_s2,
        "features_json": analysis.features,
        "created_at": utcnow(),
        "created_by": actor,
    }
    key = conn.execute(_INSERT_RECORDING, row).inserted_primary_key
    assert key is not None  # an INSERT of one row
    rec_id = int(key[0])
    if audit_target is not None:
        conn.execute(
            _INSERT_AUDIT,
            {
                "at": row["created_at"],
                "actor": actor,
                "action": "recording.create",
                "target": f"{audit_target}/recording:{rec_id}",
                "detail_json": {"sha256": sha256, "speed_rpm": meta.speed_rpm},
            },
        )
    return Written("created", rec_id, row)


def retrying(transaction: Callable[[], T]) -> T:
    """Run ``transaction`` (a whole transaction: it commits, or rolls back and raises),
    again after an ``IntegrityError``, up to :data:`WRITE_ATTEMPTS` times.

    The error means a concurrent transaction committed one of the unique keys first (the
    same recording, repeat, new bearing or Idempotency-Key): the next try, in a new
    transaction, sees that row and answers from it (the same bytes stored, the next free
    repeat, the stored Idempotency-Key answer).
    """
    for attempt in range(1, WRITE_ATTEMPTS + 1):
        try:
            return transaction()
        except IntegrityError:
            if attempt == WRITE_ATTEMPTS:
                raise
    raise AssertionError("unreachable")  # pragma: no cover
