"""The lot report of a stored lot: its screening and facts gathered from the database.

:func:`lot_report_data` / :func:`lot_report_html` serve ``GET /api/v1/lots/{code}/report``,
:func:`report_csv_response` the report CSV (the API's ``report.csv``, the pages' ``results.csv``);
the HTML itself is written by :func:`app.reports.html.build_lot_report_html`, which needs
no database (the offline CLI writes the same report).
"""

from __future__ import annotations

import threading
import weakref
from collections import OrderedDict
from typing import Any

from sqlalchemy import Engine, select
from sqlalchemy.orm import Session

from app.core.models import AuditEntry, Design, Lot
from app.core.negotiation import CSVResponse
from app.core.settings import Settings
from app.lots import reads
from app.lots import service as lots
from app.quality.service import disposition_view
from app.reports.html import LotReportData, build_lot_report_html
from app.reports.table import build_report_csv
from app.reports.wording import iso_time, report_filename

__all__ = ["report_csv_response", "lot_facts", "lot_report_data", "lot_report_html"]


def lot_report_data(session: Session, code: str) -> tuple[dict[str, Any], LotReportData]:
    """The latest screening of a stored lot and its facts (404 / 409 as ``lots.service``).

    Parameters
    ----------
    session : Session
        A database session.
    code : str
        The lot code.

    Returns
    -------
    result : dict
        The screening JSON (as ``bearing-screen screen --json`` writes it).
    data : LotReportData
        The lot's provenance (:func:`lot_facts`).
    """
    lot = lots.get_lot(session, code)
    result = lots.results(session, code)
    return result, lot_facts(session, lot)


def _criterion_entry(session: Session, lot: Lot) -> AuditEntry | None:
    """The audit entry of the lot's latest ``criterion.set``."""
    return session.scalar(
        select(AuditEntry)
        .where(AuditEntry.action == "criterion.set", AuditEntry.target == f"lot:{lot.code}")
        .order_by(AuditEntry.id.desc())
        .limit(1)
    )


def _measurements(
    session: Session, lot: Lot, stats: reads.RecordingStats | None = None
) -> list[dict[str, Any]]:
    """Who measured the lot's recordings, on which rig: counts and first and last times."""
    stats = stats if stats is not None else reads.recording_stats(session, lot)
    return [
        {
            "who": who,
            "rig": rig,
            "operator": operator,
            "recordings": n,
            "bearings": nb,
            "first": iso_time(first),
            "last": iso_time(last),
        }
        for who, rig, operator, n, nb, first, last in stats.groups
    ]


def lot_facts(
    session: Session, lot: Lot, stats: reads.RecordingStats | None = None
) -> LotReportData:
    """A stored lot's provenance: design, who set the criterion and screened, who measured what.

    Parameters
    ----------
    session : Session
        A database session.
    lot : Lot
        The lot's row.
    stats : RecordingStats, optional
        Its recordings counted (:func:`app.lots.reads.recording_stats`), when the caller
        has them already.

    Returns
    -------
    LotReportData
        Its facts (times ISO).
    """
    design = session.get(Design, lot.design_id) if lot.design_id is not None else None
    set_entry = _criterion_entry(session, lot)
    screening = reads.latest_screening_head(session, lot)
    return LotReportData(
        code=lot.code,
        design=design.name if design is not None else None,
        notes=lot.notes or "",
        criterion_set_by=set_entry.actor if set_entry else None,
        criterion_set_at=set_entry.at.isoformat() if set_entry else None,
        screened_by=screening.created_by if screening else None,
        screened_at=screening.created_at.isoformat() if screening else None,
        measurements=_measurements(session, lot, stats),
    )


def lot_report_html(session: Session, code: str, settings: Settings | None = None) -> str:
    """The report of a stored lot (``GET /api/v1/lots/{code}/report``).

    Parameters
    ----------
    session : Session
        A database session.
    code : str
        The lot code.
    settings : Settings, optional
        The service's settings: with them the report opens with the lot's disposition
        (:func:`app.quality.service.disposition_view`).

    Returns
    -------
    str
        The HTML document (:func:`build_lot_report_html`).
    """
    result, data = lot_report_data(session, code)
    quality = None
    if settings is not None:
        quality = disposition_view(session, code, settings).model_dump()
    return build_lot_report_html(result, data, quality=quality)


_CSVS: weakref.WeakKeyDictionary[Engine, OrderedDict[int, str]] = weakref.WeakKeyDictionary()
"""Per database, the report CSVs of the screenings asked for lately, by screening id."""
_CSVS_KEPT = 4
_CSVS_LOCK = threading.Lock()


def _report_csv(session: Session, code: str) -> str:
    """The report CSV of the lot's latest screening, kept per screening id for the process's
    next requests (a stored screening never changes; a 10 000-bearing one is 15 MB to read)."""
    screening = reads.latest_screening_head(session, lots.get_lot(session, code))
    if screening is None:
        screening = lots.latest_screening(session, code)  # the 409 that says what to do
    bind = session.get_bind()
    kept = None
    if isinstance(bind, Engine):
        with _CSVS_LOCK:
            kept = _CSVS.setdefault(bind, OrderedDict())
            if screening.id in kept:
                kept.move_to_end(screening.id)
                return kept[screening.id]
    text = build_report_csv(screening.result_json)
    if kept is not None:
        with _CSVS_LOCK:
            kept[screening.id] = text
            while len(kept) > _CSVS_KEPT:
                kept.popitem(last=False)
    return text


def report_csv_response(session: Session, code: str) -> CSVResponse:
    """The report CSV of a stored lot as a download (one row per bearing of the report's table).

    Parameters
    ----------
    session : Session
        A database session.
    code : str
        The lot code (404 / 409 as :func:`lot_report_data`).

    Returns
    -------
    CSVResponse
        ``text/csv`` (:func:`app.reports.table.build_report_csv`), as an attachment
        named by :func:`app.reports.wording.report_filename`.
    """
    return CSVResponse(
        _report_csv(session, code),
        headers={"Content-Disposition": f'attachment; filename="{report_filename(code, "csv")}"'},
    )
