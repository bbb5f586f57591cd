"""Lot reports (one self-contained HTML file, and CSV) and the aggregates the lot figures draw.

Everything here starts from the JSON of ``bearing-screen screen --json``
(``criterion``, ``bearings``, ``summary``), so the service, the pages and the
offline CLI build the same figures and the same report from the same data:

- :func:`lot_figures` aggregates a lot to box statistics and medians per
  group and speed (a thousand bearings stay a few dozen boxes) and builds the
  three lot figures (and the ROC curve when the lot has one);
- :func:`build_lot_report_html` writes the report: summary, criterion and its
  provenance, who measured when with which rig, the figures, the per-bearing
  table; plotly.js and the CSS are inlined, so it opens offline and prints on A4;
- :func:`build_results_csv` is the CSV beside it;
- :func:`lot_report_data` / :func:`lot_report_html` gather a stored lot's
  facts from the database for ``GET /api/v1/lots/{code}/report``.

Groups: reference bearings by their known grease fraction; bearings to screen
by their verdict. Boxes: the 25th-75th percentile of the bearings' median rms
(median of their repeats) at each speed; whiskers: the most extreme bearing
within 1.5 IQR of the box (Tukey), as ``engine.screening.box_stats`` computes.
"""

from __future__ import annotations

import csv
import datetime as dt
import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import plotly.graph_objects as go
from jinja2 import Environment, FileSystemLoader, select_autoescape
from markupsafe import Markup

from app.core.resources import plotly_js_path, static_dir, templates_dir
from app.reports import figures
from engine import finite_or_none

__all__ = [
    "BOX_RULE",
    "LotReportData",
    "bearing_rows",
    "build_lot_report_html",
    "build_results_csv",
    "lot_box_stats",
    "lot_figures",
    "lot_group_medians",
    "lot_report_data",
    "lot_report_html",
    "plotly_js",
    "plotly_js_path",
    "static_dir",
]

BOX_RULE = (
    "Boxes span the 25th to 75th percentile of the bearings' rms (each bearing: the median "
    "of its repeats) at each speed, the line is the median; whiskers reach the most extreme "
    "bearing within 1.5 × IQR of the box (Tukey)."
)

VERDICT_ORDER = ("pass", "marginal", "fail", "incomplete")
VERDICT_WORDS = {
    "pass": "pass",
    "fail": "fail (under-lubricated)",
    "marginal": "marginal",
    "incomplete": "incomplete",
}
SOURCE_WORDS = {
    "references": "derived from the lot's reference bearings of known grease",
    "model": "derived from the model (calibrated on the nominal bearings, k_b x 1.5, swept)",
    "manual": "given by hand",
}

_TEMPLATES = templates_dir("app.reports")


# --- small helpers --------------------------------------------------------------


def speed_key(speed_rpm: float) -> str:
    """The JSON key of a speed, as ``engine.screening.speed_key`` writes it."""
    from engine.screening import speed_key as _key

    return _key(speed_rpm)


@lru_cache(maxsize=1)
def plotly_js() -> str:
    """The plotly.js bundle that ships inside the plotly package (never a CDN)."""
    from plotly.offline import get_plotlyjs

    return get_plotlyjs()


def _script_safe(js: str) -> str:
    """JS text that cannot end the inline <script> element it is put in."""
    return js.replace("</script", "<\\/script").replace("</SCRIPT", "<\\/SCRIPT")


# --- groups, boxes, medians ---------------------------------------------------------


def bearing_group(bearing: Mapping[str, Any]) -> str:
    """The group label of a bearing: references by grease, bearings to screen by verdict."""
    if bearing.get("role") == "reference":
        grease = finite_or_none(bearing.get("grease_fraction"))
        if grease is None:
            return "reference"
        kind = "nominal" if grease >= 1.0 else "under-lubricated"
        return f"reference, grease {grease:g} ({kind})"
    return f"to screen: {bearing.get('verdict') or 'not screened'}"


UNDER_REFERENCE_COLOURS = ("#7b3fa0", "#ad5fc6", "#4a2470")
NOMINAL_REFERENCE_COLOUR = "#1f5fbf"


def group_colours(groups: Sequence[str]) -> dict[str, str]:
    """A colour per group that means something: nominal references blue, under-lubricated
    references purple, bearings to screen the colour of their verdict."""
    out: dict[str, str] = {}
    under = 0
    for g in groups:
        if g.startswith("reference, grease "):
            if "(nominal)" in g:
                out[g] = NOMINAL_REFERENCE_COLOUR
            else:
                out[g] = UNDER_REFERENCE_COLOURS[under % len(UNDER_REFERENCE_COLOURS)]
                under += 1
        elif g.startswith("to screen: "):
            out[g] = figures.VERDICT_COLOURS.get(g.removeprefix("to screen: "), "#5c6bc0")
    return out


def _group_sort_key(label: str) -> tuple[int, float, int]:
    if label.startswith("reference, grease "):
        grease = finite_or_none(label.split()[2]) or 0.0
        return (0, -grease, 0)
    if label.startswith("to screen: "):
        verdict = label.removeprefix("to screen: ")
        rank = VERDICT_ORDER.index(verdict) if verdict in VERDICT_ORDER else len(VERDICT_ORDER)
        return (1, 0.0, rank)
    return (2, 0.0, 0)


def _pools(result: Mapping[str, Any]) -> dict[str, dict[float, list[float]]]:
    """group -> speed -> bearings' median rms, groups in display order."""
    pools: dict[str, dict[float, list[float]]] = {}
    for b in result.get("bearings", []):
        group = bearing_group(b)
        for key, rms in (b.get("rms_by_speed_rpm") or {}).items():
            value = finite_or_none(rms)
            if value is not None:
                pools.setdefault(group, {}).setdefault(float(key), []).append(value)
    return {
        g: {s: pools[g][s] for s in sorted(pools[g])} for g in sorted(pools, key=_group_sort_key)
    }


def lot_box_stats(
    result: Mapping[str, Any], pools: dict[str, dict[float, list[float]]] | None = None
) -> list[dict[str, Any]]:
    """Box statistics per group and speed (the entries :func:`figures.rms_box_figure` draws)."""
    from engine.screening import box_stats

    out: list[dict[str, Any]] = []
    for group, by_speed in (pools if pools is not None else _pools(result)).items():
        for speed, values in by_speed.items():
            s = box_stats(values)
            out.append(
                {
                    "group": group,
                    "speed_rpm": speed,
                    "n": s.n,
                    "q1": s.q1,
                    "median": s.median,
                    "q3": s.q3,
                    "lowerfence": s.whisker_low,
                    "upperfence": s.whisker_high,
                }
            )
    return out


def lot_group_medians(
    result: Mapping[str, Any], pools: dict[str, dict[float, list[float]]] | None = None
) -> dict[str, dict[str, Any]]:
    """Median rms per speed of each group, and its peak refined by a parabola (MODEL.md s. 6)."""
    import numpy as np

    from engine.sweep import refine_peak

    out: dict[str, dict[str, Any]] = {}
    for group, by_speed in (pools if pools is not None else _pools(result)).items():
        speeds = list(by_speed)
        medians = [float(np.median(by_speed[s])) for s in speeds]
        series: dict[str, Any] = {"speeds_rpm": speeds, "median_rms_m_s2": medians}
        if len(speeds) >= 3:
            peak, peak_rms, at_edge = refine_peak(np.asarray(speeds), np.asarray(medians))
            series.update(peak_speed_rpm=peak, peak_rms_m_s2=peak_rms, peak_at_edge=at_edge)
        out[group] = series
    return out


def lot_figures(result: Mapping[str, Any]) -> dict[str, go.Figure]:
    """The lot's figures: ``box`` (Fig. 4), ``shift``, ``feature`` (Fig. 5), and ``roc`` if any."""
    criterion = result.get("criterion") or {}
    threshold = finite_or_none(criterion.get("threshold")) or 1.0
    pools = _pools(result)
    medians = lot_group_medians(result, pools)
    colours = group_colours(list(medians))
    out = {
        "box": figures.rms_box_figure(lot_box_stats(result, pools), criterion, colours=colours),
        "shift": figures.speed_shift_figure(
            medians,
            criterion,
            colours=colours,
            label_peaks=[g for g in medians if g.startswith("reference")] or None,
        ),
        "feature": figures.fault_feature_figure(result.get("bearings", []), threshold),
    }
    roc = (result.get("summary") or {}).get("roc")
    if roc:
        out["roc"] = figures.roc_figure(_roc_points(roc))
    return out


def _roc_points(roc: Mapping[str, Any]) -> dict[str, Any]:
    """The engine's ROC JSON with the best threshold's point located on the curve."""
    out = dict(roc)
    thresholds = list(roc.get("thresholds") or [])
    best = finite_or_none(roc.get("best_threshold"))
    if best is not None and thresholds:
        i = min(
            range(len(thresholds)), key=lambda k: abs((finite_or_none(thresholds[k]) or 0.0) - best)
        )
        out["best_false_positive_rate"] = roc["fpr"][i]
        out["best_true_positive_rate"] = roc["tpr"][i]
    return out


# --- the per-bearing table -------------------------------------------------------------


def bearing_rows(result: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One row per bearing: serial, role, grease, R (+- u_R), verdict, rms at s_ref and s_fault,
    recordings, note."""
    criterion = result.get("criterion") or {}
    ref_key = fault_key = None
    if finite_or_none(criterion.get("reference_speed_rpm")) is not None:
        ref_key = speed_key(float(criterion["reference_speed_rpm"]))
    if finite_or_none(criterion.get("fault_speed_rpm")) is not None:
        fault_key = speed_key(float(criterion["fault_speed_rpm"]))
    rows = []
    for b in result.get("bearings", []):
        rms = b.get("rms_by_speed_rpm") or {}
        repeats = b.get("repeats_by_speed_rpm") or {}
        rows.append(
            {
                "serial": b.get("serial"),
                "role": b.get("role"),
                "grease_fraction": finite_or_none(b.get("grease_fraction")),
                "ratio": finite_or_none(b.get("ratio")),
                "ratio_uncertainty": finite_or_none(b.get("ratio_uncertainty")),
                "verdict": b.get("verdict") or "incomplete",
                "rms_ref": finite_or_none(rms.get(ref_key)) if ref_key else None,
                "rms_fault": finite_or_none(rms.get(fault_key)) if fault_key else None,
                "recordings": int(sum(int(n) for n in repeats.values())) if repeats else len(rms),
                "speeds": len(rms),
                "note": b.get("note"),
            }
        )
    return rows


def build_results_csv(result: Mapping[str, Any]) -> str:
    """The CSV beside the report: one row per bearing, then the rms at every speed."""
    speeds = sorted(
        {float(k) for b in result.get("bearings", []) for k in (b.get("rms_by_speed_rpm") or {})}
    )
    keys = [speed_key(s) for s in speeds]
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(
        [
            "serial",
            "role",
            "grease_fraction",
            "ratio",
            "ratio_uncertainty",
            "verdict",
            "recordings",
            "note",
            *[f"rms_m_s2_at_{k}_rpm" for k in keys],
        ]
    )

    def cell(v: Any) -> str:
        n = finite_or_none(v) if not isinstance(v, str) else None
        if isinstance(v, bool) or v is None:
            return "" if v is None else str(v)
        if n is not None:
            return repr(n) if isinstance(v, float) else str(v)
        return str(v) if isinstance(v, str) else ""

    for b, row in zip(result.get("bearings", []), bearing_rows(result), strict=True):
        rms = b.get("rms_by_speed_rpm") or {}
        writer.writerow(
            [
                cell(row["serial"]),
                cell(row["role"]),
                cell(row["grease_fraction"]),
                cell(row["ratio"]),
                cell(row["ratio_uncertainty"]),
                cell(row["verdict"]),
                row["recordings"],
                cell(row["note"]),
                *[cell(finite_or_none(rms.get(k))) for k in keys],
            ]
        )
    return out.getvalue()


# --- the report ----------------------------------------------------------------------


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


def format_number(value: Any, digits: int = 4) -> str:
    """A number for people: 4 significant digits, '–' for none."""
    v = finite_or_none(value)
    if v is None:
        return "–"
    return f"{v:.{digits}g}"


def format_time(value: Any) -> str:
    """An ISO time as 'YYYY-MM-DD HH:MM UTC', '–' for none."""
    if not value:
        return "–"
    if isinstance(value, dt.datetime):
        t = value
    else:
        try:
            t = dt.datetime.fromisoformat(str(value))
        except ValueError:
            return str(value)
    if t.tzinfo is not None:
        t = t.astimezone(dt.UTC)
    return t.strftime("%Y-%m-%d %H:%M UTC")


def criterion_facts(criterion: Mapping[str, Any]) -> list[tuple[str, str]]:
    """The criterion's provenance as (label, value) lines for people."""
    facts: list[tuple[str, str]] = []
    source = criterion.get("source") or "manual"
    facts.append(("Where it came from", SOURCE_WORDS.get(source, str(source))))
    for key, label in (
        ("reference_peak_rpm", "Refined nominal peak"),
        ("fault_peak_rpm", "Refined under-lubricated peak"),
    ):
        v = finite_or_none(criterion.get(key))
        if v is not None:
            facts.append((label, f"{v:.0f} rpm"))
    details = criterion.get("details") or {}
    if source == "references":
        n_nom, n_under = (
            details.get("nominal_references"),
            details.get("under_lubricated_references"),
        )
        if n_nom is not None and n_under is not None:
            facts.append(("Reference recordings", f"{n_nom} nominal, {n_under} under-lubricated"))
    if source == "model":
        if details.get("calibrated_on"):
            facts.append(("Calibrated on", str(details["calibrated_on"])))
        f = finite_or_none(details.get("calibration_factor"))
        if f is not None:
            facts.append(("Calibrated stiffness factor", f"{f:.3f} × k_b (Hertz)"))
        u = finite_or_none(details.get("under_lubrication_factor"))
        if u is not None:
            facts.append(("Under-lubrication factor", f"{u:g} × k_b"))
        for key, label in (
            ("model_nominal_peak_rpm", "Model: nominal peak"),
            ("model_fault_peak_rpm", "Model: under-lubricated peak"),
        ):
            v = finite_or_none(details.get(key))
            if v is not None:
                facts.append((label, f"{v:.0f} rpm"))
    return facts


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
    """
    data = data or LotReportData(code="lot")
    summary = result.get("summary") or {}
    criterion = result.get("criterion") or {}
    figs = lot_figures(result)
    fig_html = {
        name: Markup(figures.figure_div(fig, f"report-{name}", height_px=380))
        for name, fig in figs.items()
    }
    counts = summary.get("counts") or {}
    template = _environment().get_template("report.html")
    return template.render(
        data=data,
        criterion=criterion,
        criterion_facts=criterion_facts(criterion),
        summary=summary,
        counts={v: int(counts.get(v, 0) or 0) for v in VERDICT_ORDER},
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


def lot_report_data(session: Any, code: str) -> tuple[dict[str, Any], LotReportData]:
    """The latest screening of a stored lot and its facts (404 / 409 as ``lots.service``)."""
    from app.lots import service as lots

    lot = lots.get_lot(session, code)
    result = lots.results(session, code)
    return result, lot_facts(session, lot)


def lot_facts(session: Any, lot: Any) -> LotReportData:
    """A stored lot's provenance: design, who set the criterion and screened, who measured what."""
    from sqlalchemy import func, select

    from app.core.models import AuditEntry, Bearing, Design, Recording, Screening

    design = session.get(Design, lot.design_id) if lot.design_id is not None else None
    set_entry = session.scalar(
        select(AuditEntry)
        .where(AuditEntry.action == "criterion.set", AuditEntry.target == f"lot:{lot.code}")
        .order_by(AuditEntry.id.desc())
        .limit(1)
    )
    screening = session.execute(
        select(Screening.created_by, Screening.created_at)
        .where(Screening.lot_id == lot.id)
        .order_by(Screening.id.desc())
        .limit(1)
    ).first()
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
    measurements = [
        {
            "who": who,
            "rig": rig,
            "operator": operator,
            "recordings": n,
            "bearings": nb,
            "first": _iso(first),
            "last": _iso(last),
        }
        for who, rig, operator, n, nb, first, last in rows
    ]
    return LotReportData(
        code=lot.code,
        design=design.name if design is not None else None,
        notes=lot.notes or "",
        criterion_set_by=set_entry.actor if set_entry else None,
        criterion_set_at=set_entry.at.isoformat() if set_entry else None,
        screened_by=screening.created_by if screening else None,
        screened_at=screening.created_at.isoformat() if screening else None,
        measurements=measurements,
    )


def _iso(value: Any) -> str | None:
    if value is None:
        return None
    if isinstance(value, dt.datetime):
        if value.tzinfo is None:
            value = value.replace(tzinfo=dt.UTC)
        return value.isoformat()
    return str(value)


def lot_report_html(session: Any, code: str) -> str:
    """The report of a stored lot (``GET /api/v1/lots/{code}/report``)."""
    result, data = lot_report_data(session, code)
    return build_lot_report_html(result, data)


def report_filename(code: str, ext: str = "html") -> str:
    """``<code>-report.html`` with only safe characters."""
    safe = "".join(c if c.isalnum() or c in "._-" else "_" for c in code)
    return f"{safe}-report.{ext}"


def summary_line(summary: Mapping[str, Any]) -> str:
    """'36 bearings: 20 pass, 10 fail, 2 marginal, 4 incomplete; pass rate 62.5 %'."""
    counts = summary.get("counts") or {}
    parts = ", ".join(f"{int(counts.get(v, 0) or 0)} {v}" for v in VERDICT_ORDER)
    rate = finite_or_none(summary.get("pass_rate"))
    tail = f"; pass rate {100 * rate:.1f} %" if rate is not None else ""
    return f"{summary.get('n_bearings', '?')} bearings: {parts}{tail}"


def group_labels(result: Mapping[str, Any]) -> Sequence[str]:
    """The groups of the lot figures, in display order."""
    return list(_pools(result))
