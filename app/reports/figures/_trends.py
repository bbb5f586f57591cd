"""Control-chart figures of the lots across time, from one series of ``GET /api/v1/trends``
(:func:`app.trends.service.trends`): the trends page and the period report draw the same.

A chart puts the lots in time order on x (their codes; the date in the hover), the values,
the centre line and the control limits (steps where they vary with n, as a p-chart's do),
points beyond the limits in red and points that trip Western Electric rules 2-4 in amber
with the rule numbers written beside them. An I-MR series gets its moving-range chart
under the individuals chart.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import plotly.graph_objects as go

from app.reports.figures._builder import FigureBuilder, scatter
from app.reports.figures._style import house_style

__all__ = ["OUT_COLOUR", "RULE_COLOUR", "control_chart_figure"]

OUT_COLOUR = "#c62828"
"""Points beyond the 3-sigma limits (rule 1)."""
RULE_COLOUR = "#ef8f00"
"""Points that trip a run rule (Western Electric 2-4) inside the limits."""
_LINE = "#1f5fbf"
_LIMIT = {"color": "#c62828", "width": 1.2, "dash": "dash"}
_CENTRE = {"color": "#5a6270", "width": 1.2}

_Y_TITLES = {
    "fraction_failed": "fraction failed",
    "reference_ratio": "median R of nominal refs",
    "stiffness_factor": "median stiffness factor",
}


def _hover(p: Mapping[str, Any]) -> str:
    supplier = f" · {p['supplier']}" if p.get("supplier") else ""
    flags = f"<br>rules {', '.join(str(r) for r in p['flags'])}" if p.get("flags") else ""
    return f"{p['lot']}{supplier}<br>{str(p['date'])[:10]} · n = {p['n']}{flags}"


def _limits(fig: FigureBuilder, x: list[str], points: list[Mapping[str, Any]], axis: str) -> None:
    """UCL and LCL as steps (they vary with n on a p-chart)."""
    for key, name in (("ucl", "UCL"), ("lcl", "LCL")):
        y = [p.get(key) for p in points]
        if all(v is None for v in y):
            continue
        fig.add_trace(
            scatter(x=x, y=y, mode="lines", name=name, line={**_LIMIT, "shape": "hvh"},
                    hoverinfo="skip", yaxis=axis, legendgroup="limits", showlegend=key == "ucl")
        )  # fmt: skip


def _flag_traces(
    fig: FigureBuilder, x: list[str], y: list[float], points: list[Mapping[str, Any]]
) -> None:
    """Red markers beyond the limits, amber ones (labelled with the rules) for rules 2-4."""
    beyond = [i for i, p in enumerate(points) if 1 in p["flags"]]
    runs = [i for i, p in enumerate(points) if p["flags"] and 1 not in p["flags"]]
    for idx, colour, name in ((beyond, OUT_COLOUR, "beyond 3σ"), (runs, RULE_COLOUR, "rules 2-4")):
        if not idx:
            continue
        fig.add_trace(
            scatter(
                x=[x[i] for i in idx],
                y=[y[i] for i in idx],
                mode="markers+text",
                name=name,
                text=[" ".join(f"R{r}" for r in points[i]["flags"]) for i in idx],
                textposition="top center",
                textfont={"color": colour, "size": 11},
                marker={
                    "color": colour,
                    "size": 13,
                    "symbol": "circle-open",
                    "line": {"width": 2.5},
                },
                hoverinfo="skip",
            )
        )


def _moving_range(fig: FigureBuilder, x: list[str], series: Mapping[str, Any]) -> None:
    """The moving-range chart on a second y axis under the individuals chart."""
    points = series["points"]
    mr = [p.get("moving_range") for p in points]
    fig.add_trace(
        scatter(x=x, y=mr, mode="lines+markers", name="moving range", yaxis="y2",
                line={"color": "#7b3fa0", "width": 1.2}, marker={"size": 5},
                hovertemplate="MR = %{y:.4g}<extra></extra>")
    )  # fmt: skip
    if series.get("mr_ucl") is not None:
        fig.add_trace(
            scatter(x=x, y=[series["mr_ucl"]] * len(x), mode="lines", name="MR UCL",
                    yaxis="y2", line=_LIMIT, hoverinfo="skip", showlegend=False)
        )  # fmt: skip
    out = [i for i, p in enumerate(points) if p.get("moving_range_out")]
    if out:
        fig.add_trace(
            scatter(x=[x[i] for i in out], y=[mr[i] for i in out], mode="markers", yaxis="y2",
                    name="MR above UCL", marker={"color": OUT_COLOUR, "size": 11,
                                                 "symbol": "circle-open", "line": {"width": 2.5}})
        )  # fmt: skip
    fig.update_layout(
        xaxis={"anchor": "y2"},  # the lot codes once, under the moving ranges
        yaxis={"domain": [0.36, 1.0]},
        yaxis2={"domain": [0.0, 0.26], "anchor": "x", "title": {"text": "MR"},
                "gridcolor": "#e6e8ec", "rangemode": "tozero"},
    )  # fmt: skip


def control_chart_figure(name: str, series: Mapping[str, Any]) -> go.Figure:
    """One control chart of the lots across time.

    Parameters
    ----------
    name : str
        The series' key: ``fraction_failed``, ``reference_ratio`` or ``stiffness_factor``.
    series : dict
        The series as :func:`app.trends.service.trends` gives it (``kind``, ``title``,
        ``center``, ``points`` with ``lot``, ``date``, ``value``, ``n``, ``lcl``, ``ucl``,
        ``flags``; for ``individuals`` also ``moving_range`` and ``mr_ucl``).

    Returns
    -------
    go.Figure
    """
    points = list(series["points"])
    x = [p["lot"] for p in points]
    y = [float(p["value"]) for p in points]
    fig = FigureBuilder()
    fig.add_trace(
        scatter(x=x, y=y, mode="lines+markers", name=_Y_TITLES.get(name, name),
                line={"color": _LINE, "width": 1.5}, marker={"color": _LINE, "size": 7},
                text=[_hover(p) for p in points],
                hovertemplate="%{text}<br>%{y:.4g}<extra></extra>")
    )  # fmt: skip
    fig.add_trace(
        scatter(x=x, y=[series["center"]] * len(x), mode="lines", name="centre line",
                line=_CENTRE, hoverinfo="skip")
    )  # fmt: skip
    _limits(fig, x, points, "y")
    _flag_traces(fig, x, y, points)
    house_style(fig, series.get("title", name), "lot (oldest first)", _Y_TITLES.get(name, name))
    fig.update_xaxes(type="category", tickangle=-40)
    if name == "fraction_failed":
        fig.update_yaxes(rangemode="tozero", tickformat=".0%")
    if series.get("kind") == "individuals":
        _moving_range(fig, x, series)
    return fig.build()
