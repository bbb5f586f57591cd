"""The lot's reads that a lot of 10 000 bearings makes slow, kept per process where the
data cannot change: the latest screening without its JSON, a screening's verdicts (a
stored screening is never changed) and the counts of the lot's recordings (a stored
recording is never changed or removed, so the lot's highest recording id says whether
counts kept earlier still hold). The screening job stores the counts it saw with the
screening (:func:`counted_recordings`), so that the first view of a new screening in a
process need not count the lot's recordings again.

Each cache is per database engine (a weak key: a disposed engine takes its cache along)
and small (the lots viewed lately).
"""

from __future__ import annotations

import datetime as dt
import threading
import weakref
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Engine, func, select
from sqlalchemy.orm import Session, load_only

from app.core.errors import Conflict
from app.core.models import Bearing, Lot, Recording, Screening
from app.reports.bearing_table import TableQuery, table_page
from app.reports.table import bearing_rows, lot_view_data, view_rows

__all__ = [
    "RecordingStats",
    "counted_recordings",
    "forget_kept",
    "latest_screening_head",
    "recording_stats",
    "results_page",
    "screening_rows",
    "screening_verdicts",
    "unlisted_rows",
]


def latest_screening_head(session: Session, lot: Lot) -> Screening | None:
    """The lot's latest screening with only its id, job, time and author loaded: its JSON
    (megabytes for a lot of 10 000 bearings) is read when an attribute asks for it."""
    return session.scalar(
        select(Screening)
        .options(
            load_only(
                Screening.id,
                Screening.lot_id,
                Screening.job_id,
                Screening.created_at,
                Screening.created_by,
                Screening.recordings_json,  # a few hundred bytes
            )
        )
        .where(Screening.lot_id == lot.id)
        .order_by(Screening.id.desc())
        .limit(1)
    )


_VERDICTS: weakref.WeakKeyDictionary[Engine, OrderedDict[int, dict[str, tuple[Any, Any]]]] = (
    weakref.WeakKeyDictionary()
)
"""Per database, the verdicts of the screenings read lately, by screening id."""
_VERDICTS_KEPT = 8
_VERDICTS_LOCK = threading.Lock()


def screening_verdicts(
    session: Session, screening: Screening, result: dict[str, Any] | None = None
) -> dict[str, tuple[Any, Any]]:
    """serial -> (role, verdict) of every bearing a screening lists, as its JSON says.

    A stored screening never changes, so this is kept per screening id for the process's
    next requests: the JSON of a 10 000-bearing lot is 15 MB to read again.

    Parameters
    ----------
    session : Session
        A database session.
    screening : Screening
        The screening's row (its JSON is read only when the verdicts are not kept).
    result : dict, optional
        Its JSON, when the caller has read it already.

    Returns
    -------
    dict
        serial -> (role, verdict).
    """
    bind = session.get_bind()
    kept = None
    if isinstance(bind, Engine):
        with _VERDICTS_LOCK:
            kept = _VERDICTS.setdefault(bind, OrderedDict())
            if screening.id in kept:
                kept.move_to_end(screening.id)
                return kept[screening.id]
    bearings = (result if result is not None else screening.result_json).get("bearings", [])
    out = {b.get("serial"): (b.get("role"), b.get("verdict")) for b in bearings}
    if kept is not None:
        with _VERDICTS_LOCK:
            kept[screening.id] = out
            while len(kept) > _VERDICTS_KEPT:
                kept.popitem(last=False)
    return out


_ROWS: weakref.WeakKeyDictionary[Engine, OrderedDict[int, list[dict[str, Any]]]] = (
    weakref.WeakKeyDictionary()
)
"""Per database, the table rows of the screenings read lately, by screening id."""
_ROWS_KEPT = 4
_ROWS_LOCK = threading.Lock()


def screening_rows(
    session: Session, screening: Screening, view: dict[str, Any] | None = None
) -> list[dict[str, Any]]:
    """The per-bearing table of a screening (:func:`app.reports.table.bearing_rows`' rows),
    kept per screening id for the process's next requests (a stored screening never changes).

    Read from the compact form the screening stored (:func:`app.reports.table.lot_view_data`);
    for a screening stored before there was one, made from its whole JSON.

    Parameters
    ----------
    session : Session
        A database session.
    screening : Screening
        The screening's row (its stored forms are read only when the rows are not kept).
    view : dict, optional
        Its compact form, when the caller has read it already.

    Returns
    -------
    list of dict
        One row per bearing the screening lists, in its order (shared: not to be changed).
    """
    bind = session.get_bind()
    kept = None
    if isinstance(bind, Engine):
        with _ROWS_LOCK:
            kept = _ROWS.setdefault(bind, OrderedDict())
            if screening.id in kept:
                kept.move_to_end(screening.id)
                return kept[screening.id]
    if view is None:
        view = screening.view_json or lot_view_data(screening.result_json)
    rows = view_rows(view)
    if kept is not None:
        with _ROWS_LOCK:
            kept[screening.id] = rows
            while len(kept) > _ROWS_KEPT:
                kept.popitem(last=False)
    return rows


def unlisted_rows(
    session: Session, lot: Lot, listed: frozenset[str | None]
) -> list[dict[str, Any]]:
    """Table rows for the lot's bearings that the latest screening does not list and that
    have no recording (added since): incomplete, "no recordings".

    Parameters
    ----------
    session : Session
        A database session.
    lot : Lot
        The lot's row.
    listed : frozenset of str
        The serials the screening lists.

    Returns
    -------
    list of dict
        Rows as :func:`app.reports.table.bearing_rows` gives them, in the bearings' order.
    """
    n_bearings = session.scalar(select(func.count(Bearing.id)).where(Bearing.lot_id == lot.id))
    if (n_bearings or 0) <= len(listed):
        # A screening lists every bearing of the lot it screened and none is ever removed:
        # no bearing added since, and no look-up of every bearing's recordings.
        return []
    bare = session.execute(
        select(Bearing.serial, Bearing.role, Bearing.grease_fraction)
        .outerjoin(Recording, Recording.bearing_id == Bearing.id)
        .where(Bearing.lot_id == lot.id, Recording.id.is_(None))
        .order_by(Bearing.id)
    ).all()
    unlisted = [
        {"serial": serial, "role": role, "grease_fraction": grease, "note": "no recordings"}
        for serial, role, grease in bare
        if serial not in listed
    ]
    return bearing_rows({"bearings": unlisted})  # incomplete, every column of the table


def results_page(session: Session, lot: Lot, query: TableQuery) -> dict[str, Any]:
    """One page of the lot's per-bearing results, searched, filtered and sorted over the
    whole lot as the lot page's table is (409 before the lot is screened; 422 for a page
    past the last).

    Parameters
    ----------
    session : Session
        A database session.
    lot : Lot
        The lot's row.
    query : TableQuery
        Which page (:func:`app.reports.bearing_table.table_query`).

    Returns
    -------
    dict
        ``lot``, ``screening_id``, ``screened_at``, ``total``, ``matched``, ``page``,
        ``pages``, ``size`` and ``bearings`` (this page's rows).
    """
    screening = latest_screening_head(session, lot)
    if screening is None:
        raise Conflict(
            f"lot {lot.code!r} has not been screened yet; POST /api/v1/lots/{lot.code}/screen first"
        )
    rows = screening_rows(session, screening)
    rows = rows + unlisted_rows(session, lot, frozenset(r["serial"] for r in rows))
    table = table_page(rows, query)
    return {
        "lot": lot.code,
        "screening_id": screening.id,
        "screened_at": screening.created_at,
        **{k: table[k] for k in ("total", "matched", "page", "pages", "size")},
        "bearings": table["rows"],
    }


@dataclass(frozen=True)
class RecordingStats:
    """What the lot's pages and report count of its recordings (:func:`recording_stats`).

    Attributes
    ----------
    recordings : int
        How many.
    speeds_rpm : tuple of float
        The set points, ascending.
    newest : datetime or None
        When the newest was stored.
    groups : tuple of tuple
        Per (uploader, rig, operator), first measured: ``(who, rig, operator, recordings,
        bearings, first, last)``, the times of measurement (else of storage).
    """

    recordings: int
    speeds_rpm: tuple[float, ...]
    newest: dt.datetime | None
    groups: tuple[tuple[Any, ...], ...]


def _top_recording(session: Session, lot: Lot) -> int | None:
    """The lot's highest recording id (one index look-up per bearing), None without any."""
    newest_of_bearing = (
        select(func.max(Recording.id)).where(Recording.bearing_id == Bearing.id).scalar_subquery()
    )
    top = session.scalar(select(func.max(newest_of_bearing)).where(Bearing.lot_id == lot.id))
    return None if top is None else int(top)


def _count_recordings(session: Session, lot: Lot) -> RecordingStats:
    """The lot's recordings counted by the database: two scans of them."""
    of_lot = select(Bearing.id).where(Bearing.lot_id == lot.id)
    when = func.coalesce(Recording.measured_at, Recording.created_at)
    groups = session.execute(
        select(
            Recording.created_by,
            Recording.rig,
            Recording.operator,
            func.count(Recording.id),
            func.count(func.distinct(Recording.bearing_id)),
            func.min(when),
            func.max(when),
            func.max(Recording.created_at),
        )
        .where(Recording.bearing_id.in_(of_lot))
        .group_by(Recording.created_by, Recording.rig, Recording.operator)
        .order_by(func.min(when))
    ).all()
    speeds = session.scalars(
        select(Recording.speed_rpm)
        .where(Recording.bearing_id.in_(of_lot))
        .distinct()
        .order_by(Recording.speed_rpm)
    )
    newest = [g[7] for g in groups if g[7] is not None]
    return RecordingStats(
        recordings=sum(int(g[3]) for g in groups),
        speeds_rpm=tuple(float(v) for v in speeds),
        newest=max(newest) if newest else None,
        groups=tuple(tuple(g[:7]) for g in groups),
    )


def _iso(value: dt.datetime | None) -> str | None:
    return None if value is None else value.isoformat()


def _time(text: str | None) -> dt.datetime | None:
    return None if text is None else dt.datetime.fromisoformat(text)


def counted_recordings(session: Session, lot: Lot) -> dict[str, Any]:
    """The lot's recordings counted now, as JSON, for the screening to store
    (``Screening.recordings_json``; :func:`recording_stats` reads it back while the lot's
    highest recording id is the one stored with it).

    The highest id is read first: a recording added while the counts are taken leaves the
    stored id below the lot's, so a view counts again (read after, the id could stand for
    counts that miss that recording).

    Parameters
    ----------
    session : Session
        A database session.
    lot : Lot
        The lot's row.

    Returns
    -------
    dict
        ``top`` (the highest recording id), ``recordings``, ``speeds_rpm``, ``newest``
        (ISO) and ``groups`` (lists, times ISO).
    """
    top = _top_recording(session, lot)
    stats = _count_recordings(session, lot)
    return {
        "top": top,
        "recordings": stats.recordings,
        "speeds_rpm": list(stats.speeds_rpm),
        "newest": _iso(stats.newest),
        "groups": [[*g[:5], _iso(g[5]), _iso(g[6])] for g in stats.groups],
    }


def _stored_stats(session: Session, lot: Lot, top: int | None) -> RecordingStats | None:
    """The counts stored with the lot's latest screening, if they are of its recordings now."""
    screening = latest_screening_head(session, lot)
    stored = screening.recordings_json if screening is not None else None
    if not stored or stored.get("top") != top:
        return None
    return RecordingStats(
        recordings=int(stored["recordings"]),
        speeds_rpm=tuple(float(v) for v in stored["speeds_rpm"]),
        newest=_time(stored["newest"]),
        groups=tuple((*g[:5], _time(g[5]), _time(g[6])) for g in stored["groups"]),
    )


_STATS: weakref.WeakKeyDictionary[Engine, OrderedDict[tuple[Any, ...], RecordingStats]] = (
    weakref.WeakKeyDictionary()
)
"""Per database, the stats of the lots viewed lately, by (lot, count, highest recording id)."""
_STATS_KEPT = 16
_STATS_LOCK = threading.Lock()  # the server's threads share it


def recording_stats(session: Session, lot: Lot) -> RecordingStats:
    """The lot's recordings counted: how many, at which speeds, the newest, who measured what.

    Counting 360 000 recordings takes the database most of a second. Nothing changes or
    removes a stored recording, so the lot's highest recording id (one index look-up per
    bearing) says whether counts kept from an earlier view in this process, or stored with
    the lot's latest screening (:func:`counted_recordings`), still hold.

    Parameters
    ----------
    session : Session
        A database session.
    lot : Lot
        The lot's row.

    Returns
    -------
    RecordingStats
        The counts.
    """
    top = _top_recording(session, lot)
    bind = session.get_bind()
    key = (lot.id, lot.created_at, top)
    with _STATS_LOCK:
        kept = _STATS.setdefault(bind, OrderedDict()) if isinstance(bind, Engine) else None
        if kept is not None and key in kept:
            kept.move_to_end(key)
            return kept[key]
    stats = _stored_stats(session, lot, top)
    if stats is None:
        stats = _count_recordings(session, lot)
    if kept is not None:
        with _STATS_LOCK:
            kept[key] = stats
            while len(kept) > _STATS_KEPT:
                kept.popitem(last=False)
    return stats


def forget_kept() -> None:
    """Drop what this process keeps (a benchmark's cold view, a test's fresh start)."""
    with _STATS_LOCK:
        _STATS.clear()
    with _VERDICTS_LOCK:
        _VERDICTS.clear()
    with _ROWS_LOCK:
        _ROWS.clear()
