"""The lot report: one self-contained HTML file, for a screening JSON or a stored lot.

Everything starts from the JSON of ``bearing-screen screen --json``
(``criterion``, ``bearings``, ``summary``), so the service and the offline CLI
write the same report from the same data:

- :func:`build_lot_report_html` writes the report: summary, criterion and its
  provenance, who measured when with which rig, the figures
  (:func:`app.reports.aggregates.lot_figures`), the per-bearing table
  (:mod:`app.reports.table`); plotly.js and the CSS are inlined, so it opens
  offline and prints on A4;
- :func:`lot_report_data` / :func:`lot_report_html` gather a stored lot's
  facts from the database for ``GET /api/v1/lots/{code}/report``.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

from jinja2 import Environment, FileSystemLoader, select_autoescape
from markupsafe import Markup
from plotly.offline import get_plotlyjs
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.core.models import AuditEntry, Bearing, Design, Lot, Recording, Screening
from app.core.resources import static_dir, templates_dir
from app.lots import service as lots
from app.reports import figures
from app.reports.aggregates import lot_figures
from app.reports.table import bearing_rows
from app.reports.wording import (
    BOX_RULE,
    VERDICT_WORDS,
    criterion_facts,
    format_number,
    format_time,
    iso_time,
    verdict_counts,
)

__all__ = [
    "LotReportData",
    "build_lot_report_html",
    "lot_facts",
    "lot_report_data",
    "lot_report_html",
    "plotly_js",
]

_TEMPLATES = templates_dir("app.reports")


@lru_cache(maxsize=1)
def plotly_js() -> str:
    """The plotly.js bundle that ships inside the plotly package (never a CDN).

    Returns
    -------
    str
        The minified JavaScript (read once, then cached).
    """
    return get_plotlyjs()


def _script_safe(js: str) -> str:
    """JS text that cannot end the inline <script> element it is put in."""
    return js.replace("</script", "<\\/script").replace("</SCRIPT", "<\\/SCRIPT")


@dataclass
class LotReportData:
    """What the report says beyond the screening JSON (all optional, all plain data).

    Attributes
    ----------
    code : str
        The lot code (or the zip's name for an offline report).
    design : str or None
        The design's name.
    notes : str
    criterion_set_by, criterion_set_at : str or None
        Who put the criterion in force, and when (ISO time).
    screened_by, screened_at : str or None
    measurements : list of dict
        Who measured what: ``{"who", "rig", "operator", "recordings", "bearings",
        "first", "last"}`` (times ISO).
    source_note : str or None
        Where the data came from (e.g. ``LOT.zip``, offline).
    """

    code: str
    design: str | None = None
    notes: str = ""
    criterion_set_by: str | None = None
    criterion_set_at: str | None = None
    screened_by: str | None = None
    screened_at: str | None = None
    measurements: list[dict[str, Any]] = field(default_factory=list)
    source_note: str | None = None


@lru_cache(maxsize=1)
def _environment() -> Environment:
    env = Environment(
        loader=FileSystemLoader(str(_TEMPLATES)),
        autoescape=select_autoescape(["html"]),
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["num"] = format_number
    env.filters["when"] = format_time
    return env


def build_lot_report_html(
    result: Mapping[str, Any],
    data: LotReportData | None = None,
    *,
    generated_at: dt.datetime | None = None,
) -> str:
    """The lot report: one self-contained HTML file (plotly.js and CSS inlined) for A4.

    Parameters
    ----------
    result : dict
        The JSON of ``bearing-screen screen --json`` (``criterion``, ``bearings``, ``summary``).
    data : LotReportData, optional
        Lot facts beyond the screening (code, design, who measured what).
    generated_at : datetime, optional
        The report's time stamp (default now, UTC).

    Returns
    -------
    str
        The HTML document.
    """
    data = data or LotReportData(code="lot")
    summary = result.get("summary") or {}
    criterion = result.get("criterion") or {}
    figs = lot_figures(result)
    fig_html = {
        name: Markup(figures.figure_div(fig, f"report-{name}", height_px=380))
        for name, fig in figs.items()
    }
    template = _environment().get_template("report.html")
    return template.render(
        data=data,
        criterion=criterion,
        criterion_facts=criterion_facts(criterion),
        summary=summary,
        counts=verdict_counts(summary.get("counts")),
        verdict_words=VERDICT_WORDS,
        verdict_colours=figures.VERDICT_COLOURS,
        rows=bearing_rows(result),
        figures=fig_html,
        box_rule=BOX_RULE,
        generated_at=format_time((generated_at or dt.datetime.now(dt.UTC)).isoformat()),
        css=Markup(_script_safe((static_dir() / "report.css").read_text())),
        plotly_js=Markup(_script_safe(plotly_js())),
    )


# --- a stored lot ----------------------------------------------------------------------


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


def _latest_screening(session: Session, lot: Lot) -> Any:
    """Who screened the lot last, and when: a ``(created_by, created_at)`` row or None."""
    return session.execute(
        select(Screening.created_by, Screening.created_at)
        .where(Screening.lot_id == lot.id)
        .order_by(Screening.id.desc())
        .limit(1)
    ).first()


def _measurements(session: Session, lot: Lot) -> list[dict[str, Any]]:
    """Who measured the lot's recordings, on which rig: counts and first and last times."""
    when = func.coalesce(Recording.measured_at, Recording.created_at)
    rows = session.execute(
        select(
            Recording.created_by,
            Recording.rig,
            Recording.operator,
            func.count(Recording.id),
            func.count(func.distinct(Recording.bearing_id)),
            func.min(when),
            func.max(when),
        )
        .join(Bearing, Recording.bearing_id == Bearing.id)
        .where(Bearing.lot_id == lot.id)
        .group_by(Recording.created_by, Recording.rig, Recording.operator)
        .order_by(func.min(when))
    )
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
        for who, rig, operator, n, nb, first, last in rows
    ]


def lot_facts(session: Session, lot: Lot) -> LotReportData:
    """A stored lot's provenance: design, who set the criterion and screened, who measured what.

    Parameters
    ----------
    session : Session
        A database session.
    lot : Lot
        The lot's row.

    Returns
    -------
    LotReportData
        Its facts (times ISO).
    """
    design = session.get(Design, lot.design_id) if lot.design_id is not None else None
    set_entry = _criterion_entry(session, lot)
    screening = _latest_screening(session, lot)
    return LotReportData(
        code=lot.code,
        design=design.name if design is not None else None,
        notes=lot.notes or "",
        criterion_set_by=set_entry.actor if set_entry else None,
        criterion_set_at=set_entry.at.isoformat() if set_entry else None,
        screened_by=screening.created_by if screening else None,
        screened_at=screening.created_at.isoformat() if screening else None,
        measurements=_measurements(session, lot),
    )


def lot_report_html(session: Session, code: str) -> str:
    """The report of a stored lot (``GET /api/v1/lots/{code}/report``).

    Parameters
    ----------
    session : Session
        A database session.
    code : str
        The lot code.

    Returns
    -------
    str
        The HTML document (:func:`build_lot_report_html`).
    """
    result, data = lot_report_data(session, code)
    return build_lot_report_html(result, data)
