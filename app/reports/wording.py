"""How the reports and the pages say things to people: verdicts, numbers, times, the
criterion's provenance, a lot's summary line and the report's file name."""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping
from typing import Any

from engine import finite_or_none

__all__ = [
    "BOX_RULE",
    "SOURCE_WORDS",
    "VERDICT_ORDER",
    "VERDICT_WORDS",
    "criterion_facts",
    "format_number",
    "format_time",
    "iso_time",
    "report_filename",
    "summary_line",
    "verdict_counts",
]

BOX_RULE = (
    "Boxes span the 25th to 75th percentile of the bearings' rms (each bearing: the median "
    "of its repeats) at each speed, the line is the median; whiskers reach the most extreme "
    "bearing within 1.5 × IQR of the box (Tukey)."
)
"""What the boxes of the lot figure show, said under the figure."""

VERDICT_ORDER = ("pass", "marginal", "fail", "incomplete")
"""The verdicts in the order tables, counts and groups list them."""

VERDICT_WORDS = {
    "pass": "pass",
    "fail": "fail (under-lubricated)",
    "marginal": "marginal",
    "incomplete": "incomplete",
}
"""Each verdict as the report and the pages write it out."""

SOURCE_WORDS = {
    "references": "derived from the lot's reference bearings of known grease",
    "model": "derived from the model (calibrated on the nominal bearings, k_b x 1.5, swept)",
    "manual": "given by hand",
}
"""Where a criterion came from (its ``source``), for people."""


def format_number(value: Any, digits: int = 4) -> str:
    """A number for people: 4 significant digits, '–' for none.

    Parameters
    ----------
    value : Any
        A number (or None, NaN, anything else: '–').
    digits : int
        Significant digits.

    Returns
    -------
    str
        The number as text.
    """
    v = finite_or_none(value)
    if v is None:
        return "–"
    return f"{v:.{digits}g}"


def format_time(value: Any) -> str:
    """An ISO time as 'YYYY-MM-DD HH:MM UTC', '–' for none.

    Parameters
    ----------
    value : datetime or str or None
        A time, or its ISO text (a text that is no ISO time is returned as it is).

    Returns
    -------
    str
        The time in UTC, to the minute.
    """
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


def iso_time(value: Any) -> str | None:
    """A database time as ISO text (a time without a zone is UTC), None for none.

    Parameters
    ----------
    value : datetime or Any
        A time as SQL gives it (aggregates such as ``max`` may give it as text).

    Returns
    -------
    str or None
        ISO 8601 text, with its zone.
    """
    if value is None:
        return None
    if isinstance(value, dt.datetime):
        if value.tzinfo is None:
            value = value.replace(tzinfo=dt.UTC)
        return value.isoformat()
    return str(value)


def _rpm_facts(values: Mapping[str, Any], labels: Mapping[str, str]) -> list[tuple[str, str]]:
    """``(label, "3815 rpm")`` for each key of ``labels`` whose value is a number."""
    facts = []
    for key, label in labels.items():
        v = finite_or_none(values.get(key))
        if v is not None:
            facts.append((label, f"{v:.0f} rpm"))
    return facts


def _model_facts(details: Mapping[str, Any]) -> list[tuple[str, str]]:
    """The facts of a criterion derived from the model: what it was calibrated on, and how."""
    facts: list[tuple[str, str]] = []
    if details.get("calibrated_on"):
        facts.append(("Calibrated on", str(details["calibrated_on"])))
    f = finite_or_none(details.get("calibration_factor"))
    if f is not None:
        facts.append(("Calibrated stiffness factor", f"{f:.3f} × k_b (Hertz)"))
    u = finite_or_none(details.get("under_lubrication_factor"))
    if u is not None:
        facts.append(("Under-lubrication factor", f"{u:g} × k_b"))
    facts += _rpm_facts(
        details,
        {
            "model_nominal_peak_rpm": "Model: nominal peak",
            "model_fault_peak_rpm": "Model: under-lubricated peak",
        },
    )
    return facts


def criterion_facts(criterion: Mapping[str, Any]) -> list[tuple[str, str]]:
    """The criterion's provenance as (label, value) lines for people.

    Parameters
    ----------
    criterion : dict
        A criterion's JSON: ``source``, optionally the refined peaks [rpm] and ``details``.

    Returns
    -------
    list of (str, str)
        Where it came from first, then what it rests on.
    """
    facts: list[tuple[str, str]] = []
    source = criterion.get("source") or "manual"
    facts.append(("Where it came from", SOURCE_WORDS.get(source, str(source))))
    facts += _rpm_facts(
        criterion,
        {
            "reference_peak_rpm": "Refined nominal peak",
            "fault_peak_rpm": "Refined under-lubricated peak",
        },
    )
    details = criterion.get("details") or {}
    if source == "references":
        n_nom, n_under = (
            details.get("nominal_references"),
            details.get("under_lubricated_references"),
        )
        if n_nom is not None and n_under is not None:
            facts.append(("Reference recordings", f"{n_nom} nominal, {n_under} under-lubricated"))
    if source == "model":
        facts += _model_facts(details)
    return facts


def verdict_counts(counts: Mapping[str, Any] | None) -> dict[str, int]:
    """Bearings per verdict, every verdict of :data:`VERDICT_ORDER` counted (0 if missing).

    Parameters
    ----------
    counts : dict, optional
        A screening summary's ``counts`` (verdict -> number, some may be missing or None).

    Returns
    -------
    dict
        verdict -> int, in :data:`VERDICT_ORDER`.
    """
    counts = counts or {}
    return {v: int(counts.get(v, 0) or 0) for v in VERDICT_ORDER}


def summary_line(summary: Mapping[str, Any]) -> str:
    """'36 bearings: 20 pass, 10 fail, 2 marginal, 4 incomplete; pass rate 62.5 %'.

    Parameters
    ----------
    summary : dict
        A screening's summary: ``n_bearings``, ``counts`` per verdict, ``pass_rate`` (0-1).

    Returns
    -------
    str
        One line.
    """
    parts = ", ".join(f"{n} {v}" for v, n in verdict_counts(summary.get("counts")).items())
    rate = finite_or_none(summary.get("pass_rate"))
    tail = f"; pass rate {100 * rate:.1f} %" if rate is not None else ""
    return f"{summary.get('n_bearings', '?')} bearings: {parts}{tail}"


def report_filename(code: str, ext: str = "html") -> str:
    """``<code>-report.html`` with only safe characters.

    Parameters
    ----------
    code : str
        The lot code.
    ext : str
        The extension (``"html"``, ``"csv"``).

    Returns
    -------
    str
        The file name: characters other than letters, digits and ``._-`` become ``_``.
    """
    safe = "".join(c if c.isalnum() or c in "._-" else "_" for c in code)
    return f"{safe}-report.{ext}"
