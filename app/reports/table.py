"""The per-bearing table of a screened lot, and the report CSV: that table as CSV, beside
the report (docs/INTERFACES.md sets it beside the verdicts' results CSV)."""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping
from typing import Any

from app.reports.aggregates import lot_figure_data
from app.reports.wording import BASIS_WORDS
from engine import finite_json, finite_or_none
from engine.screening import speed_key

__all__ = [
    "REPORT_CSV_COLUMNS",
    "bearing_rows",
    "build_report_csv",
    "lot_view_data",
    "view_rows",
    "view_verdicts",
]

REPORT_CSV_COLUMNS = (
    "serial",
    "role",
    "grease_fraction",
    "ratio",
    "ratio_uncertainty",
    "verdict",
    "recordings",
    "note",
    "ratio_verdict",
    "stiffness_factor",
    "stiffness_factor_interval",
    "stiffness_verdict",
    "verdict_basis",
)
"""The first columns of the report CSV (``GET /api/v1/lots/{code}/report.csv``, the lot
page's ``results.csv`` link), read by people beside the report; one
``rms_m_s2_at_<speed>_rpm`` column a speed follows. It is the report's table, so it has the
table's ``recordings`` and ``note``, which the verdicts' CSV
(:data:`engine.screening.RESULTS_CSV_COLUMNS`) has not.

``stiffness_factor_interval`` is ``[lo, hi]`` (docs/MODEL.md section 7)."""


def _criterion_key(criterion: Mapping[str, Any], key: str) -> str | None:
    """The JSON key of one of the criterion's speeds, None when it is not set."""
    if finite_or_none(criterion.get(key)) is None:
        return None
    return speed_key(float(criterion[key]))


def _interval(value: Any) -> tuple[float, float] | None:
    """``[lo, hi]`` of finite numbers as a tuple, else None."""
    if not isinstance(value, list | tuple) or len(value) != 2:
        return None
    lo, hi = (finite_or_none(v) for v in value)
    return None if lo is None or hi is None else (lo, hi)


def _basis(text: Any) -> str:
    """``"stiffness_factor"``, ``"sequential"`` or ``"ratio"``: which verdict ruled (the start of
    verdict_basis; a lot screened sequentially gives each bearing the rule's call)."""
    start = str(text or "").split(":", 1)[0]
    return start if start in ("stiffness_factor", "sequential") else "ratio"


def _disagreement(b: Mapping[str, Any]) -> str | None:
    """``"R says fail, k says pass: k rules"`` when R's and the factor's verdicts differ."""
    r, k = b.get("ratio_verdict"), b.get("stiffness_verdict")
    if not r or not k or r == k or r == "incomplete":
        return None
    rules = BASIS_WORDS[_basis(b.get("verdict_basis"))]
    return f"R says {r}, k says {k}: {rules} rules"


def bearing_rows(result: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One row per bearing: serial, role, grease, R (+- u_R) and R's verdict, the stiffness
    factor with its interval and its verdict, the verdict and which ruled, rms at s_ref and
    s_fault, recordings, note.

    Parameters
    ----------
    result : dict
        The JSON of ``bearing-screen screen --json`` (``criterion``, ``bearings``).

    Returns
    -------
    list of dict
        ``serial``, ``role``, ``grease_fraction``, ``ratio``, ``ratio_uncertainty``,
        ``verdict``, ``rms_ref``, ``rms_fault`` [m/s²], ``recordings``, ``speeds``,
        ``note``, ``ratio_verdict``, ``stiffness_factor``, ``stiffness_factor_interval``
        ((lo, hi) or None), ``stiffness_verdict``, ``verdict_basis`` (the text),
        ``basis`` (``"stiffness_factor"``, ``"ratio"`` or ``"sequential"``) and ``disagreement`` (a short text
        when R's and the factor's verdicts differ, else None); numbers that are not finite
        are None.
    """
    criterion = result.get("criterion") or {}
    ref_key = _criterion_key(criterion, "reference_speed_rpm")
    fault_key = _criterion_key(criterion, "fault_speed_rpm")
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
                "ratio_verdict": b.get("ratio_verdict"),
                "stiffness_factor": finite_or_none(b.get("stiffness_factor")),
                "stiffness_factor_interval": _interval(b.get("stiffness_factor_interval")),
                "stiffness_verdict": b.get("stiffness_verdict"),
                "verdict_basis": b.get("verdict_basis") or "",
                "basis": _basis(b.get("verdict_basis")),
                "disagreement": _disagreement(b),
            }
        )
    return rows


def _cell(v: Any) -> str:
    """A CSV cell: numbers as Python writes them (floats round-trip), '' for none."""
    n = finite_or_none(v) if not isinstance(v, str) else None
    if isinstance(v, bool) or v is None:
        return "" if v is None else str(v)
    if n is not None:
        return repr(n) if isinstance(v, float) else str(v)
    return str(v) if isinstance(v, str) else ""


def _interval_cell(iv: tuple[float, float] | None) -> str:
    """``[lo, hi]`` with each number as Python writes it, '' for none."""
    return "" if iv is None else f"[{iv[0]!r}, {iv[1]!r}]"


def lot_view_data(result: Mapping[str, Any]) -> dict[str, Any]:
    """What the lot page shows of a screening, JSON-safe and compact: the screening stores
    it, so that the page's first view neither reads the whole screening (15 MB for 10 000
    bearings) nor walks its bearings. :func:`view_rows` and :func:`view_verdicts` read it.

    Parameters
    ----------
    result : dict
        The JSON of ``bearing-screen screen --json``.

    Returns
    -------
    dict
        ``rows`` (:func:`bearing_rows` as columns: key -> one value per bearing),
        ``verdicts`` (each bearing's verdict as the screening gives it, None included),
        ``figures`` (:func:`app.reports.aggregates.lot_figure_data`), ``summary`` and
        ``criterion``.
    """
    rows = bearing_rows(result)
    keys = list(rows[0]) if rows else []
    view = {
        "rows": {k: [r[k] for r in rows] for k in keys},
        "verdicts": [b.get("verdict") for b in result.get("bearings", [])],
        "figures": lot_figure_data(result),
        "summary": result.get("summary") or {},
        "criterion": result.get("criterion") or {},
    }
    return finite_json(view)


def view_rows(view: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The table rows of :func:`lot_view_data` (as :func:`bearing_rows` gives them).

    Parameters
    ----------
    view : dict
        :func:`lot_view_data` of the screening.

    Returns
    -------
    list of dict
        One row per bearing.
    """
    columns = view["rows"]
    keys = list(columns)
    rows = [dict(zip(keys, values, strict=True)) for values in zip(*columns.values(), strict=True)]
    for row in rows:  # JSON has no tuples
        iv = row.get("stiffness_factor_interval")
        if iv is not None:
            row["stiffness_factor_interval"] = (iv[0], iv[1])
    return rows


def view_verdicts(view: Mapping[str, Any]) -> dict[str, Any]:
    """The bearings of :func:`lot_view_data` with only serial, role and verdict, as the
    screening lists them (``{"bearings": [...]}``, what
    :func:`app.lots.reads.screening_verdicts` reads).

    Parameters
    ----------
    view : dict
        :func:`lot_view_data` of the screening.

    Returns
    -------
    dict
        ``{"bearings": [{"serial", "role", "verdict"}, ...]}``.
    """
    columns = view["rows"]
    return {
        "bearings": [
            {"serial": serial, "role": role, "verdict": verdict}
            for serial, role, verdict in zip(
                columns.get("serial", []), columns.get("role", []), view["verdicts"], strict=True
            )
        ]
    }


def build_report_csv(result: Mapping[str, Any]) -> str:
    """The report CSV: one row per bearing of the report's table, then the rms at every speed.

    Parameters
    ----------
    result : dict
        The JSON of ``bearing-screen screen --json``.

    Returns
    -------
    str
        The CSV text: :data:`REPORT_CSV_COLUMNS`, then ``rms_m_s2_at_<speed>_rpm`` [m/s²] for
        every speed any bearing was measured at, ascending.
    """
    speeds = sorted(
        {float(k) for b in result.get("bearings", []) for k in (b.get("rms_by_speed_rpm") or {})}
    )
    keys = [speed_key(s) for s in speeds]
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow([*REPORT_CSV_COLUMNS, *[f"rms_m_s2_at_{k}_rpm" for k in keys]])
    for b, row in zip(result.get("bearings", []), bearing_rows(result), strict=True):
        rms = b.get("rms_by_speed_rpm") or {}
        writer.writerow(
            [
                *[_cell(row[c]) for c in REPORT_CSV_COLUMNS[:6]],
                row["recordings"],  # a count, always there
                _cell(row["note"]),
                _cell(row["ratio_verdict"]),
                _cell(row["stiffness_factor"]),
                _interval_cell(row["stiffness_factor_interval"]),
                _cell(row["stiffness_verdict"]),
                _cell(row["verdict_basis"]),
                *[_cell(finite_or_none(rms.get(k))) for k in keys],
            ]
        )
    return out.getvalue()
