"""A screened lot aggregated for its figures: groups, box statistics and medians per speed.

Everything starts from the JSON of ``bearing-screen screen --json`` (``criterion``,
``bearings``, ``summary``), so the service, the pages and the offline CLI draw the
same figures from the same data. A thousand bearings stay a few dozen boxes.

Groups: reference bearings by their known grease fraction; bearings to screen
by their verdict. Boxes: the 25th-75th percentile of the bearings' median rms
(median of their repeats) at each speed; whiskers: the most extreme bearing
within 1.5 IQR of the box (Tukey), as ``engine.screening.box_stats`` computes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import plotly.graph_objects as go

from app.reports import figures
from app.reports.wording import VERDICT_ORDER
from engine import finite_json, finite_or_none
from engine.screening import box_stats
from engine.sweep import refine_peak

__all__ = [
    "FIGURE_BEARING_KEYS",
    "MAX_FIGURE_POINTS",
    "NOMINAL_REFERENCE_COLOUR",
    "Pools",
    "UNDER_REFERENCE_COLOURS",
    "bearing_group",
    "draw_lot_figures",
    "group_colours",
    "group_labels",
    "lot_box_stats",
    "lot_figure_data",
    "lot_figures",
    "lot_group_medians",
    "value_boxes",
]

UNDER_REFERENCE_COLOURS = ("#7b3fa0", "#ad5fc6", "#4a2470")
"""Colours of the under-lubricated reference groups, in turn."""

NOMINAL_REFERENCE_COLOUR = "#1f5fbf"
"""The colour of the nominal reference group."""

MAX_FIGURE_POINTS = 2000
"""Up to this many bearings the R and k/k_b figures draw a marker per bearing; a bigger lot
gets one box per group instead (:func:`figures.per_bearing_box_figure`): ten thousand
markers hide each other, and their JSON and layout would make the page slow."""

Pools = dict[str, dict[float, list[float]]]
"""group -> speed [rpm] -> the bearings' median rms [m/s²]."""


def bearing_group(bearing: Mapping[str, Any]) -> str:
    """The group label of a bearing: references by grease, bearings to screen by verdict.

    Parameters
    ----------
    bearing : dict
        One bearing of the screening JSON (``role``, ``grease_fraction``, ``verdict``).

    Returns
    -------
    str
        E.g. ``"reference, grease 1 (nominal)"`` or ``"to screen: pass"``.
    """
    if bearing.get("role") == "reference":
        grease = finite_or_none(bearing.get("grease_fraction"))
        if grease is None:
            return "reference"
        kind = "nominal" if grease >= 1.0 else "under-lubricated"
        return f"reference, grease {grease:g} ({kind})"
    return f"to screen: {bearing.get('verdict') or 'not screened'}"


def group_colours(groups: Sequence[str]) -> dict[str, str]:
    """A colour per group that means something: nominal references blue, under-lubricated
    references purple, bearings to screen the colour of their verdict.

    Parameters
    ----------
    groups : sequence of str
        Group labels as :func:`bearing_group` writes them, in display order.

    Returns
    -------
    dict
        group -> CSS colour (groups of no known kind are left out).
    """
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


def _pools(result: Mapping[str, Any]) -> Pools:
    """group -> speed -> bearings' median rms, groups in display order."""
    pools: Pools = {}
    for b in result.get("bearings", []):
        group = bearing_group(b)
        for key, rms in (b.get("rms_by_speed_rpm") or {}).items():
            value = finite_or_none(rms)
            if value is not None:
                pools.setdefault(group, {}).setdefault(float(key), []).append(value)
    return {
        g: {s: pools[g][s] for s in sorted(pools[g])} for g in sorted(pools, key=_group_sort_key)
    }


def group_labels(result: Mapping[str, Any]) -> list[str]:
    """The groups of the lot figures, in display order.

    Parameters
    ----------
    result : dict
        The screening JSON.

    Returns
    -------
    list of str
        References by decreasing grease, then bearings to screen by verdict.
    """
    return list(_pools(result))


def lot_box_stats(result: Mapping[str, Any], pools: Pools | None = None) -> list[dict[str, Any]]:
    """Box statistics per group and speed (the entries :func:`figures.rms_box_figure` draws).

    Parameters
    ----------
    result : dict
        The screening JSON.
    pools : dict, optional
        Its bearings' rms by group and speed, when the caller has them already.

    Returns
    -------
    list of dict
        ``group``, ``speed_rpm``, ``n``, ``q1``, ``median``, ``q3``, ``lowerfence``,
        ``upperfence`` [m/s²].
    """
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
    result: Mapping[str, Any], pools: Pools | None = None
) -> dict[str, dict[str, Any]]:
    """Median rms per speed of each group, and its peak refined by a parabola (docs/MODEL.md s. 6).

    Parameters
    ----------
    result : dict
        The screening JSON.
    pools : dict, optional
        Its bearings' rms by group and speed, when the caller has them already.

    Returns
    -------
    dict
        group -> ``{"speeds_rpm", "median_rms_m_s2"}`` and, with 3 speeds or more,
        ``peak_speed_rpm``, ``peak_rms_m_s2`` and ``peak_at_edge``.
    """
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


FIGURE_BEARING_KEYS = (
    "serial",
    "role",
    "grease_fraction",
    "verdict",
    "ratio",
    "stiffness_factor",
    "stiffness_factor_interval",
    "verdict_basis",
)
"""What the per-bearing figures of a lot up to :data:`MAX_FIGURE_POINTS` bearings read of each."""


def lot_figure_data(result: Mapping[str, Any]) -> dict[str, Any]:
    """What the lot's figures are drawn from, aggregated and JSON-safe
    (:func:`draw_lot_figures` draws them; the screening stores it for the lot page).

    Parameters
    ----------
    result : dict
        The screening JSON (``criterion``, ``bearings``, ``summary``).

    Returns
    -------
    dict
        ``criterion``, ``threshold``, ``box`` (:func:`lot_box_stats`), ``medians``
        (:func:`lot_group_medians`), ``per_group`` (True above :data:`MAX_FIGURE_POINTS`
        bearings), ``feature`` and ``stiffness`` (boxes per group, :func:`value_boxes`, or
        the bearings' :data:`FIGURE_BEARING_KEYS`; ``stiffness`` None when no factor was
        fitted), ``stiffness_threshold`` and ``roc`` (None without one).
    """
    criterion = result.get("criterion") or {}
    pools = _pools(result)
    bearings = result.get("bearings", [])
    big = len(bearings) > MAX_FIGURE_POINTS
    fitted = any(finite_or_none(b.get("stiffness_factor")) is not None for b in bearings)
    slim = None if big else [{k: b.get(k) for k in FIGURE_BEARING_KEYS} for b in bearings]
    summary = result.get("summary") or {}
    st = (summary.get("stiffness") or {}).get("threshold") or {}
    roc = summary.get("roc")
    data = {
        "criterion": criterion,
        "threshold": finite_or_none(criterion.get("threshold")) or 1.0,
        "box": lot_box_stats(result, pools),
        "medians": lot_group_medians(result, pools),
        "per_group": big,
        "feature": value_boxes(bearings, "ratio") if big else slim,
        "stiffness": (value_boxes(bearings, "stiffness_factor") if big else slim)
        if fitted
        else None,
        "stiffness_threshold": finite_or_none(st.get("value")),
        "roc": _roc_points(roc) if roc else None,
    }
    return finite_json(data)


def draw_lot_figures(data: Mapping[str, Any]) -> dict[str, go.Figure]:
    """The lot's figures: ``box`` (Fig. 4), ``shift``, ``feature`` (Fig. 5), ``stiffness`` (the
    factor k/k_b per bearing, when fitted) and ``roc`` if any.

    Parameters
    ----------
    data : dict
        :func:`lot_figure_data` of the screening.

    Returns
    -------
    dict
        name -> figure, in the order the report and the lot page show them.
    """
    criterion = data["criterion"]
    medians = data["medians"]
    colours = group_colours(list(medians))
    out = {
        "box": figures.rms_box_figure(data["box"], criterion, colours=colours),
        "shift": figures.speed_shift_figure(
            medians,
            criterion,
            colours=colours,
            label_peaks=[g for g in medians if g.startswith("reference")] or None,
        ),
    }
    if data["per_group"]:
        out["feature"] = figures.per_bearing_box_figure(
            data["feature"],
            data["threshold"],
            title="Fault feature R = rms(s_ref) / rms(s_fault) per group",
            y_title="R",
        )
    else:
        out["feature"] = figures.fault_feature_figure(data["feature"], data["threshold"])
    if data["stiffness"] is not None:
        if data["per_group"]:
            out["stiffness"] = figures.per_bearing_box_figure(
                data["stiffness"],
                data["stiffness_threshold"],
                title="Stiffness factor k/k_b per group, from each bearing's rms-speed curve",
                y_title="k/k_b",
            )
        else:
            out["stiffness"] = figures.stiffness_factor_figure(
                data["stiffness"], data["stiffness_threshold"]
            )
    if data["roc"]:
        out["roc"] = figures.roc_figure(data["roc"])
    return out


def lot_figures(result: Mapping[str, Any]) -> dict[str, go.Figure]:
    """The lot's figures (:func:`draw_lot_figures` of :func:`lot_figure_data`).

    Parameters
    ----------
    result : dict
        The screening JSON (``criterion``, ``bearings``, ``summary``).

    Returns
    -------
    dict
        name -> figure, in the order the report and the lot page show them.
    """
    return draw_lot_figures(lot_figure_data(result))


def value_boxes(bearings: Sequence[Mapping[str, Any]], key: str) -> list[dict[str, Any]]:
    """Box statistics of one per-bearing value per group (references by grease, bearings to
    screen by verdict), for :func:`figures.per_bearing_box_figure`.

    Parameters
    ----------
    bearings : sequence of dict
        The screening JSON's bearings.
    key : str
        The value: ``"ratio"`` or ``"stiffness_factor"`` (bearings without it are left out).

    Returns
    -------
    list of dict
        In display order: ``name``, ``colour``, ``n``, ``q1``, ``median``, ``q3``,
        ``lowerfence``, ``upperfence``.
    """
    pooled: dict[str, list[float]] = {}
    for b in bearings:
        value = finite_or_none(b.get(key))
        if value is not None:
            pooled.setdefault(bearing_group(b), []).append(value)
    names = sorted(pooled, key=_group_sort_key)
    colours = group_colours(names)
    out = []
    for i, name in enumerate(names):
        s = box_stats(pooled[name])
        out.append(
            {
                "name": name,
                "colour": colours.get(name) or figures.group_colour(i, name, None),
                "n": s.n,
                "q1": s.q1,
                "median": s.median,
                "q3": s.q3,
                "lowerfence": s.whisker_low,
                "upperfence": s.whisker_high,
            }
        )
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
