"""The lot report as HTML: one self-contained file, from the JSON of a screening alone.

Everything starts from the JSON of ``bearing-screen screen --json``
(``criterion``, ``bearings``, ``summary``) and plain facts (:class:`LotReportData`),
so the service and the offline CLI write the same report from the same data;
nothing here needs a database (a stored lot's facts are gathered by
:mod:`app.reports.service`).

:func:`build_lot_report_html` writes the report: summary, criterion and its
provenance, who measured when with which rig, the figures
(:func:`app.reports.aggregates.lot_figures`), the per-bearing table
(:mod:`app.reports.table`); plotly.js and the CSS are inlined, so it opens
offline and prints on A4.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from markupsafe import Markup, escape

from app.reports import figures
from app.reports.aggregates import MAX_FIGURE_POINTS, lot_figures
from app.reports.table import bearing_rows
from app.reports.templating import render_report
from app.reports.wording import (
    BASIS_WORDS,
    BOX_RULE,
    VERDICT_WORDS,
    criterion_facts,
    format_number,
    format_time,
    references_line,
    role_summary,
    role_word,
    verdict_counts,
    verdict_rule,
)
from engine import finite_or_none

__all__ = ["LotReportData", "build_lot_report_html"]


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


PRINT_WIDTH_PX = 680
"""The report's figures are drawn this wide on screen and on paper: A4 less the report's
12 mm page margins is 186 mm = 703 CSS px (96 px per inch), whatever the window."""

PRINT_SIZES_PX = {"roc": (440, 400), "oc": (PRINT_WIDTH_PX, 320)}
"""(width, height) of the figures that are not :data:`PRINT_WIDTH_PX` x 380 px: the ROC
is about square (its two axes are both rates 0-1); the OC curve opens the report, lower."""


def _legend_rows(fig: Any, width_px: int) -> int:
    """How many rows the figure's horizontal legend takes at this width (7 px a character)."""
    names = [t.name for t in fig.data if t.showlegend is not False and t.name]
    if not names:
        return 0
    rows, used = 1, 0
    for name in names:
        item = 40 + 7 * len(name)
        if used and used + item > width_px - 60:
            rows, used = rows + 1, 0
        used += item
    return rows


def _print_figure(fig: Any, name: str) -> Markup:
    """A report figure at a fixed size that fits the printed page (:data:`PRINT_WIDTH_PX`),
    its legend under the x axis's title in a margin made for it, not over it."""
    width, height = PRINT_SIZES_PX.get(name, (PRINT_WIDTH_PX, 380))
    rows = _legend_rows(fig, width)
    fig.update_layout(
        width=width,
        height=height + 20 * rows,
        autosize=False,
        legend={"yref": "container", "y": 0.0, "yanchor": "bottom", "x": 0.0},
        margin={"b": 60 + 20 * rows},
    )
    return Markup(figures.figure_div(fig, f"report-{name}", height_px=height + 20 * rows))


def bearing_rows_html(rows: Sequence[Mapping[str, Any]]) -> Markup:
    """The report table's rows (``<tr>`` elements) as the template's loop wrote them, built
    in Python: Jinja spends about a millisecond a row, ten seconds for 10 000 bearings.

    Parameters
    ----------
    rows : sequence of dict
        :func:`app.reports.table.bearing_rows`.

    Returns
    -------
    Markup
        The rows, every value escaped.
    """

    def e(value: Any) -> str:  # escaped, as a plain str (a Markup would escape what is added)
        return str(escape(value))

    # format_number writes digits, signs, "e", "." or "–": nothing to escape.
    out = []
    for r in rows:
        role = e(role_word(r.get("role")))
        if r.get("grease_fraction") is not None:
            role += f" ({format_number(r['grease_fraction'])})"
        k = "–"
        if r.get("stiffness_factor") is not None:
            k = format_number(r["stiffness_factor"], 3)
            iv = r.get("stiffness_factor_interval")
            if iv:
                k += f" [{format_number(iv[0], 3)}, {format_number(iv[1], 3)}]"
        note = str(r.get("note") or "")
        if r.get("disagreement"):
            note += ("; " if r.get("note") else "") + str(r["disagreement"])
        verdict = e(r.get("verdict"))
        by = BASIS_WORDS.get(str(r.get("basis")), "R")
        out.append(
            f'<tr><td class="serial">{e(r.get("serial"))}</td><td>{role}</td>'
            f'<td class="num">{format_number(r.get("ratio"))}</td>'
            f'<td class="num">{format_number(r.get("ratio_uncertainty"), 2)}</td>'
            f'<td>{e(r.get("ratio_verdict") or "–")}</td><td class="num">{k}</td>'
            f"<td>{e(r.get('stiffness_verdict') or '–')}</td>"
            f'<td title="{e(r.get("verdict_basis"))}"><span class="verdict '
            f'verdict-{verdict}">{verdict}</span> <span class="small muted">by {by}</span></td>'
            f'<td class="num">{format_number(r.get("rms_ref"))}</td>'
            f'<td class="num">{format_number(r.get("rms_fault"))}</td>'
            f'<td class="num">{e(r.get("recordings"))}</td>'
            f'<td class="small">{e(note)}</td></tr>'
        )
    return Markup("\n".join(out))


def build_lot_report_html(
    result: Mapping[str, Any],
    data: LotReportData | None = None,
    *,
    generated_at: dt.datetime | None = None,
    quality: Mapping[str, Any] | None = None,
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
    quality : dict, optional
        The lot's disposition (``GET /api/v1/lots/{code}/disposition``): the report then
        opens with the decision, the plan, the counts and the OC curve.

    Returns
    -------
    str
        The HTML document.
    """
    data = data or LotReportData(code="lot")
    summary = result.get("summary") or {}
    criterion = result.get("criterion") or {}
    figs = lot_figures(result)
    roles = role_summary(summary)
    fig_html = {name: _print_figure(fig, name) for name, fig in figs.items()}
    oc_html = None
    if quality is not None and quality.get("oc_curve") is not None:
        oc_html = _print_figure(figures.oc_figure(quality["oc_curve"], quality["plan"]), "oc")
    return render_report(
        "report.html",
        quality=quality,
        oc_figure=oc_html,
        data=data,
        criterion=criterion,
        criterion_facts=criterion_facts(criterion),
        summary=summary,
        counts=verdict_counts(summary.get("counts")),
        to_screen=roles["to_screen"],
        references_line=references_line(roles["references"]),
        criterion_rule=verdict_rule(finite_or_none(criterion.get("threshold"))),
        verdict_words=VERDICT_WORDS,
        verdict_colours=figures.VERDICT_COLOURS,
        rows_html=bearing_rows_html(bearing_rows(result)),
        figures=fig_html,
        figures_per_group=len(result.get("bearings", [])) > MAX_FIGURE_POINTS,
        box_rule=BOX_RULE,
        generated_at=format_time((generated_at or dt.datetime.now(dt.UTC)).isoformat()),
    )
