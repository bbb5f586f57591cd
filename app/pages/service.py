"""What the lot pages show, gathered from the database as plain dicts: the lots
(``/lots``), one lot (``/lots/{code}``), the upload page and the recordings an ingest
job stored. The bearing page is :mod:`app.pages.bearing`, the design page
:mod:`app.pages.design`.

The router only checks who is asking and renders; everything a page needs is
built here, from the domain services (``app.lots``, ``app.recordings``,
``app.designs``) and the figures of ``app.reports``. Reads only: every write
the pages offer goes through the REST API (with the session's CSRF token).
"""

from __future__ import annotations

import datetime as dt
import threading
import weakref
from collections import OrderedDict
from typing import Any

from markupsafe import Markup
from sqlalchemy import Engine, func, select
from sqlalchemy.orm import Session, contains_eager, load_only

from app.core.errors import NotFound
from app.core.headers import with_nonce
from app.core.models import Bearing, Design, Job, Lot, Recording, Screening
from app.lots import reads
from app.lots import service as lots
from app.pages._parts import ACTIVE_JOB_STATUSES, figure_card, job_view
from app.pages.schemas import JobRecordingOut
from app.reports.aggregates import draw_lot_figures
from app.reports.bearing_table import TableQuery, table_page
from app.reports.service import lot_facts
from app.reports.table import lot_view_data, view_verdicts
from app.reports.wording import (
    BOX_RULE,
    VERDICT_WORDS,
    criterion_facts,
    iso_time,
    references_line,
    role_summary,
    with_role_summary,
)

__all__ = [
    "LOT_JOB_KINDS",
    "designs_overview",
    "forget_kept",
    "job_recordings",
    "lot_page",
    "lot_roles",
    "lot_speeds",
    "lots_overview",
    "screening_view",
    "upload_page",
]

LOT_JOB_KINDS = ("ingest_zip", "criterion", "screen")
"""Jobs the lot page follows (a design's simulation or calibration shows on the design page)."""


# --- /lots ---------------------------------------------------------------------------


def _latest_screenings(session: Session) -> dict[int, Screening]:
    """lot id -> its latest screening."""
    latest_ids = (select(func.max(Screening.id)).group_by(Screening.lot_id)).scalar_subquery()
    return {
        s.lot_id: s
        for s in session.scalars(
            select(Screening)
            .options(  # the summary only: a big lot's full JSON is megabytes
                load_only(
                    Screening.id, Screening.lot_id, Screening.summary_json, Screening.created_at
                )
            )
            .where(Screening.id.in_(latest_ids))
        )
    }


def _last_activity(*times: dt.datetime | None) -> str | None:
    """The latest of these times (ISO), None when there is none."""
    known = [t for t in times if t is not None]
    return max(iso_time(t) or "" for t in known) if known else None


def lots_overview(session: Session, query: str | None = None) -> list[dict[str, Any]]:
    """The lots table: newest first, filtered by ``query`` (code, design, notes; any case).

    Parameters
    ----------
    session : Session
        A database session.
    query : str, optional
        Text to look for in a lot's code, design, notes or status.

    Returns
    -------
    list of dict
        One row a lot: ``code``, ``design``, ``design_id``, ``status``, ``bearings``,
        ``counts`` per verdict and ``pass_rate`` (0-1) of the bearings to screen,
        ``to_screen`` (their number), ``references`` (``role_summary``'s), ``screened``,
        ``last_activity`` (ISO), ``notes``.
    """
    designs = {d.id: d.name for d in session.scalars(select(Design))}
    n_bearings = dict(
        session.execute(
            select(Bearing.lot_id, func.count(Bearing.id)).group_by(Bearing.lot_id)
        ).all()
    )
    screenings = _latest_screenings(session)
    needle = (query or "").strip().lower()
    rows = []
    for lot in session.scalars(select(Lot).order_by(Lot.created_at.desc(), Lot.id.desc())):
        design = designs.get(lot.design_id) if lot.design_id is not None else None
        haystack = " ".join([lot.code, design or "", lot.notes or "", lot.status]).lower()
        if needle and needle not in haystack:
            continue
        screening = screenings.get(lot.id)
        summary = screening.summary_json if screening else {}
        roles = role_summary(summary)
        rows.append(
            {
                "code": lot.code,
                "design": design,
                "design_id": lot.design_id,
                "status": lot.status,
                "bearings": int(n_bearings.get(lot.id, 0)),
                "counts": roles["to_screen"]["counts"],
                "to_screen": roles["to_screen"]["n"],
                "references": roles["references"],
                "screened": screening is not None,
                "pass_rate": roles["to_screen"]["pass_rate"],
                "last_activity": _last_activity(
                    lot.updated_at,
                    reads.recording_stats(session, lot).newest,  # kept: not a scan a lot
                    screening.created_at if screening else None,
                ),
                "notes": lot.notes or "",
            }
        )
    return rows


def designs_overview(session: Session) -> list[dict[str, Any]]:
    """Every design, for the lot forms and the navigation.

    Parameters
    ----------
    session : Session
        A database session.

    Returns
    -------
    list of dict
        ``{"id", "name"}`` a design, by id.
    """
    return [
        {"id": d.id, "name": d.name} for d in session.scalars(select(Design).order_by(Design.id))
    ]


# --- /lots/{code} -------------------------------------------------------------------


def _lot_jobs(session: Session, lot: Lot) -> tuple[Job | None, Job | None]:
    """The lot's newest job still running or queued, and its newest job if that failed."""
    active = session.scalar(
        select(Job)
        .where(
            Job.lot_id == lot.id,
            Job.status.in_(ACTIVE_JOB_STATUSES),
            Job.kind.in_(LOT_JOB_KINDS),
        )
        .order_by(Job.id.desc())
        .limit(1)
    )
    last = session.scalar(
        select(Job)
        .where(Job.lot_id == lot.id, Job.kind.in_(LOT_JOB_KINDS))
        .order_by(Job.id.desc())
        .limit(1)
    )
    return active, last if last is not None and last.status == "failed" else None


def lot_page(session: Session, code: str, table: TableQuery | None = None) -> dict[str, Any]:
    """Everything the lot page shows (404 for an unknown lot).

    Parameters
    ----------
    session : Session
        A database session.
    code : str
        The lot code.
    table : TableQuery, optional
        Which page of the bearing table, searched, filtered and sorted how (default the
        first page in the screening's order); a page past the last is a 422.

    Returns
    -------
    dict
        The template's context: the lot, its provenance and criterion, and, once it is
        screened, its figures, summary and one page of the per-bearing table (``table``,
        :func:`app.reports.bearing_table.table_page`; ``rows`` are that page's rows).
    """
    lot = lots.get_lot(session, code)
    criterion = lots.criterion_json(lot)
    screening = reads.latest_screening_head(session, lot)
    stats = reads.recording_stats(session, lot)
    active, failed = _lot_jobs(session, lot)
    view: dict[str, Any] = {
        "lot": _lot_info(session, lot, stats),
        "facts": lot_facts(session, lot, stats),
        "criterion": criterion,
        "criterion_facts": criterion_facts(criterion) if criterion else [],
        "screened": screening is not None,
        "figures": {},
        "figures_per_group": False,
        "rows": [],
        "table": None,
        "summary": {},
        "box_rule": BOX_RULE,
        "verdict_words": VERDICT_WORDS,
        "speeds": list(stats.speeds_rpm),
        "roles": lot_roles(session, lot),
        "active_job": job_view(active),
        "failed_job": job_view(failed),
    }
    if screening is not None:
        shown = screening_view(session, screening)
        rows = shown["rows"] + reads.unlisted_rows(session, lot, shown["serials"])
        view.update({k: v for k, v in shown.items() if k not in ("rows", "serials", "figures")})
        view["figures"] = {k: Markup(with_nonce(str(v))) for k, v in shown["figures"].items()}
        view["table"] = table_page(rows, table or TableQuery())
        view["rows"] = view["table"]["rows"]
        view["stale"] = stats.newest is not None and stats.newest > screening.created_at
    return view


_VIEWS: weakref.WeakKeyDictionary[Engine, OrderedDict[int, dict[str, Any]]] = (
    weakref.WeakKeyDictionary()
)
"""Per database, what the lot page shows of the screenings viewed lately, by screening id."""
_VIEWS_KEPT = 4
_VIEWS_LOCK = threading.Lock()


def screening_view(session: Session, screening: Screening) -> dict[str, Any]:
    """What the lot page draws of a screening: figures, table rows, summary.

    Drawn from the compact form the screening stored (:func:`app.reports.table.lot_view_data`;
    for a screening stored before there was one, made from its whole JSON). A screening is
    never changed once stored, so this is kept per screening id for the process's next
    views; the table's search, filter, sort and page are made per request.

    Parameters
    ----------
    session : Session
        A database session.
    screening : Screening
        The screening's row (its JSON is loaded only when not kept).

    Returns
    -------
    dict
        ``figures`` (name -> the card's HTML without the request's CSP nonce), ``figures_per_group`` (True when the R and
        k/k_b figures draw groups, :data:`app.reports.aggregates.MAX_FIGURE_POINTS`),
        ``rows`` (:func:`bearing_rows`), ``serials`` (the set of the bearings listed),
        ``summary``, ``references_line``, ``result_criterion``.
    """
    bind = session.get_bind()
    kept = None
    if isinstance(bind, Engine):
        with _VIEWS_LOCK:
            kept = _VIEWS.setdefault(bind, OrderedDict())
            if screening.id in kept:
                kept.move_to_end(screening.id)
                return kept[screening.id]
    # The compact form the screening stored; an older screening's from its whole JSON.
    data = screening.view_json or lot_view_data(screening.result_json)
    reads.screening_verdicts(session, screening, view_verdicts(data))  # the disposition card's
    summary = with_role_summary(data["summary"]) or {}
    rows = reads.screening_rows(session, screening, data)
    view = {
        "figures": {
            name: figure_card(fig, f"fig-{name}", nonce=False)
            for name, fig in draw_lot_figures(data["figures"]).items()
        },
        "figures_per_group": bool(data["figures"]["per_group"]),
        "rows": rows,
        "serials": frozenset(r["serial"] for r in rows),
        "summary": summary,
        "references_line": references_line(summary["references"]),
        "result_criterion": data["criterion"],
    }
    if kept is not None:
        with _VIEWS_LOCK:
            kept[screening.id] = view
            while len(kept) > _VIEWS_KEPT:
                kept.popitem(last=False)
    return view


def forget_kept() -> None:
    """Drop the screening views and the lot reads this process keeps (a benchmark's cold
    view, a test's fresh start)."""
    with _VIEWS_LOCK:
        _VIEWS.clear()
    reads.forget_kept()


def _lot_info(session: Session, lot: Lot, stats: reads.RecordingStats) -> dict[str, Any]:
    """The lot's own fields and counts (without loading its screenings' JSON)."""
    n_bearings = session.scalar(select(func.count(Bearing.id)).where(Bearing.lot_id == lot.id))
    n_recordings = stats.recordings
    return {
        "code": lot.code,
        "design_id": lot.design_id,
        "notes": lot.notes or "",
        "supplier": lot.supplier,
        "batch": lot.batch,
        "date_code": lot.date_code,
        "status": lot.status,
        "bearings": n_bearings,
        "recordings": n_recordings,
        "created_at": lot.created_at.isoformat(),
        "created_by": lot.created_by,
    }


def lot_speeds(session: Session, lot: Lot) -> list[float]:
    """The speed set points the lot was measured at, ascending.

    Parameters
    ----------
    session : Session
        A database session.
    lot : Lot
        The lot's row.

    Returns
    -------
    list of float
        Speeds [rpm].
    """
    return list(reads.recording_stats(session, lot).speeds_rpm)


def lot_roles(session: Session, lot: Lot) -> dict[str, int]:
    """Bearings per kind: nominal references, under-lubricated references, to screen.

    Parameters
    ----------
    session : Session
        A database session.
    lot : Lot
        The lot's row.

    Returns
    -------
    dict
        ``{"nominal", "under", "unknown"}`` -> number of bearings.
    """
    out = {"nominal": 0, "under": 0, "unknown": 0}
    for role, grease, n in session.execute(  # counted by the database: a few rows
        select(Bearing.role, Bearing.grease_fraction, func.count(Bearing.id))
        .where(Bearing.lot_id == lot.id)
        .group_by(Bearing.role, Bearing.grease_fraction)
    ):
        if role == "reference" and grease is not None:
            out["nominal" if grease >= 1.0 else "under"] += n
        else:
            out["unknown"] += n
    return out


# --- /upload ---------------------------------------------------------------------------


def upload_page(session: Session, lot_code: str | None) -> dict[str, Any]:
    """The lots to upload into (newest first) and the designs for a new lot.

    Parameters
    ----------
    session : Session
        A database session.
    lot_code : str, optional
        The lot to select (default the newest).

    Returns
    -------
    dict
        The template's context: ``lots``, ``selected``, ``designs``.
    """
    codes = list(session.scalars(select(Lot.code).order_by(Lot.created_at.desc(), Lot.id.desc())))
    return {
        "lots": codes,
        "selected": lot_code if lot_code in codes else (codes[0] if codes else None),
        "designs": designs_overview(session),
    }


def job_recordings(session: Session, code: str, job_id: int) -> list[JobRecordingOut]:
    """The recordings an ingest job of this lot stored (created while it ran).

    Parameters
    ----------
    session : Session
        A database session.
    code : str
        The lot code.
    job_id : int
        The job (404 unless it is a job of this lot).

    Returns
    -------
    list of JobRecordingOut
        By serial, speed and repeat.
    """
    lot = lots.get_lot(session, code)
    job = session.get(Job, job_id)
    if job is None or job.lot_id != lot.id:
        raise NotFound(f"job {job_id} is not a job of lot {code!r}")
    start = job.started_at or job.created_at
    query = (
        select(Recording)
        .join(Recording.bearing)
        .options(contains_eager(Recording.bearing))
        .where(
            Bearing.lot_id == lot.id,
            Recording.created_at >= start,
            Recording.created_by == job.created_by,
        )
    )
    if job.finished_at is not None:
        query = query.where(Recording.created_at <= job.finished_at)
    rows = session.scalars(query.order_by(Bearing.serial, Recording.speed_rpm, Recording.repeat))
    return [JobRecordingOut.model_validate(r) for r in rows]
