"""How the reports and the pages say things to people: verdicts, numbers, times, the
criterion's provenance, a lot's summary line and the report's file name."""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping
from typing import Any

from engine import finite_or_none
from engine.screening import MARGINAL_K

__all__ = [
    "BASIS_WORDS",
    "BOX_RULE",
    "ROLE_WORDS",
    "SOURCE_WORDS",
    "VERDICT_EXPLANATION",
    "VERDICT_ORDER",
    "VERDICT_WORDS",
    "criterion_facts",
    "format_number",
    "format_time",
    "iso_time",
    "references_line",
    "report_filename",
    "role_summary",
    "role_word",
    "summary_line",
    "verdict_counts",
    "verdict_rule",
    "with_role_summary",
]

BASIS_WORDS = {"stiffness_factor": "k", "ratio": "R", "sequential": "the sequential rule"}
"""Which verdict ruled, as the tables say it ("by k"): the start of a bearing's verdict_basis."""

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
        t: dt.datetime = value if value.tzinfo is not None else value.replace(tzinfo=dt.UTC)
        return t.isoformat()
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


VERDICT_EXPLANATION = (
    "R = rms(s_ref) / rms(s_fault), each rms the median of the bearing's repeats at that "
    "speed. u_R is R's standard uncertainty from the scatter of those repeats: at each speed "
    "u = sqrt(pi/2) s / (sqrt(n) median) (the standard error of a median of n repeats, s "
    "their standard deviation), and u_R = R sqrt(u_ref^2 + u_fault^2) (GUM eq. 12 for a "
    "ratio). A bearing whose R lies within k u_R of the threshold cannot be told from it by "
    "these measurements: it is marginal, to be measured again. Outside that band it passes "
    "above the threshold and fails below. A bearing with a single repeat at either speed "
    "has no u_R and is never marginal; one without a recording at s_ref or s_fault is "
    "incomplete (docs/MODEL.md section 6)."
)
"""The verdict rule in full, where the pages explain "marginal"."""


def verdict_rule(threshold: float | None, k: float = MARGINAL_K) -> str:
    """The verdict rule in one line, with the threshold, the uncertainty u_R and k.

    Parameters
    ----------
    threshold : float or None
        The criterion's threshold on R (1.0 when None).
    k : float
        The coverage factor of the marginal band (``engine.screening.MARGINAL_K``).

    Returns
    -------
    str
        E.g. 'pass when R > 1 by at least 2 u_R; fail when R < 1 by at least 2 u_R;
        marginal when |R - 1| < 2 u_R (u_R: the uncertainty of R from the repeats, k = 2)'.
    """
    t = format_number(threshold if threshold is not None else 1.0)
    kk = format_number(k)
    return (
        f"pass when R > {t} by at least {kk} u_R; fail when R < {t} by at least {kk} u_R; "
        f"marginal when |R - {t}| < {kk} u_R (u_R: the uncertainty of R from the scatter of "
        f"the repeats, k = {kk})"
    )


ROLE_WORDS = {"unknown": "to screen", "reference": "reference"}
"""What a reader calls each role: ``unknown`` (the API's and the CSV's word) is "to screen"."""


def role_word(role: str | None) -> str:
    """A bearing's role as people read it: "to screen" for ``unknown``.

    Parameters
    ----------
    role : str or None
        ``unknown`` or ``reference`` (as the API and the CSV write it).

    Returns
    -------
    str
        The word the pages, the report and the CLI show.
    """
    return ROLE_WORDS.get(role or "unknown", role or "to screen")


def role_summary(summary: Mapping[str, Any] | None) -> dict[str, dict[str, Any]]:
    """The headline numbers of a screening, per role: the bearings to screen, and the
    reference bearings (nominal or under-lubricated on purpose, so not counted in the
    pass rate), from the engine's ``by_role`` and ``reference_agreement``.

    Parameters
    ----------
    summary : dict, optional
        A screening's summary (``engine.screening.screen``).

    Returns
    -------
    dict
        ``{"to_screen": {"n", "counts", "pass_rate"}, "references": {"n", "counts",
        "decided", "agree", "agreement"}}``: ``counts`` per verdict
        (:data:`VERDICT_ORDER`), ``pass_rate`` = pass / bearings to screen whose verdict
        is not incomplete (0-1, None when none), ``decided`` = references that pass or
        fail, ``agree`` = those whose verdict matches their grease (nominal pass,
        under-lubricated fail), ``agreement`` = agree / decided.
    """
    summary = summary or {}
    by_role = summary.get("by_role")
    if by_role is None:  # a summary without roles: every bearing was one to screen
        by_role = {"unknown": {"n": summary.get("n_bearings"), **summary}}
    unknown, ref = by_role.get("unknown") or {}, by_role.get("reference") or {}
    ref_counts = verdict_counts(ref.get("counts"))
    decided = ref_counts["pass"] + ref_counts["fail"]
    agreement = finite_or_none(summary.get("reference_agreement")) if decided else None
    return {
        "to_screen": {
            "n": int(unknown.get("n") or 0),
            "counts": verdict_counts(unknown.get("counts")),
            "pass_rate": finite_or_none(unknown.get("pass_rate")),
        },
        "references": {
            "n": int(ref.get("n") or 0),
            "counts": ref_counts,
            "decided": decided,
            "agree": round(agreement * decided) if agreement is not None else None,
            "agreement": agreement,
        },
    }


def with_role_summary(summary: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """A screening's summary with :func:`role_summary`'s ``to_screen`` and ``references``.

    Parameters
    ----------
    summary : dict, optional
        A screening's summary.

    Returns
    -------
    dict or None
        The summary (None stays None) with the two keys added.
    """
    return None if summary is None else {**summary, **role_summary(summary)}


def references_line(references: Mapping[str, Any]) -> str | None:
    """'references agree with their grease: 12/12' (and the undecided ones), or None.

    Parameters
    ----------
    references : dict
        :func:`role_summary`'s ``references``.

    Returns
    -------
    str or None
        One line; None for a lot without reference bearings.
    """
    if not references.get("n"):
        return None
    counts = references.get("counts") or {}
    rest = [f"{counts[v]} {v}" for v in ("marginal", "incomplete") if counts.get(v)]
    line = f"references agree with their grease: {references.get('agree') or 0}/{references['decided']}"
    return line + (f" ({', '.join(rest)})" if rest else "")


def summary_line(summary: Mapping[str, Any]) -> str:
    """'25 bearings to screen: 16 pass, 8 fail, 1 marginal, 0 incomplete; pass rate 66.7 %;
    references agree with their grease: 12/12'.

    Parameters
    ----------
    summary : dict
        A screening's summary (``by_role``, ``reference_agreement``; :func:`role_summary`).

    Returns
    -------
    str
        One line about the bearings to screen, then the references'.
    """
    roles = role_summary(summary)
    to_screen = roles["to_screen"]
    parts = ", ".join(f"{n} {v}" for v, n in to_screen["counts"].items())
    rate = to_screen["pass_rate"]
    tail = f"; pass rate {100 * rate:.1f} %" if rate is not None else ""
    refs = references_line(roles["references"])
    return f"{to_screen['n']} bearings to screen: {parts}{tail}" + (f"; {refs}" if refs else "")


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
    safe = "".join(c if c.isascii() and c.isalnum() or c in "._-" else "_" for c in code)
    return f"{safe}-report.{ext}"
