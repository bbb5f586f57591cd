"""The house style every figure shares: colours, fonts, axes, and the criterion's speeds."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import plotly.io as pio

from app.reports.figures._builder import FigureBuilder
from engine import finite_or_none

__all__ = [
    "CRITERION_SPEEDS",
    "GROUP_COLOURS",
    "VERDICT_COLOURS",
    "criterion_speeds",
    "group_colour",
    "house_style",
    "tint",
]

VERDICT_COLOURS = {
    "pass": "#2e7d32",
    "fail": "#c62828",
    "marginal": "#ef8f00",
    "incomplete": "#8a8f98",
}
"""One colour per verdict, the same on every page, the report and the tables."""

GROUP_COLOURS = ["#1f5fbf", "#c62828", "#7b3fa0", "#00897b", "#ef8f00", "#6d4c41", "#5c6bc0"]
"""Colours of the grease / verdict groups, in the order the groups are listed."""

CRITERION_SPEEDS = (
    ("reference_speed_rpm", "s_ref", "#1f5fbf"),
    ("fault_speed_rpm", "s_fault", "#c62828"),
)
"""The criterion's two speeds: its key, the name drawn, the colour of the line."""

_FONT = "system-ui, -apple-system, 'Segoe UI', Roboto, sans-serif"
_AXIS = {
    "gridcolor": "#e6e8ec",
    "zerolinecolor": "#d0d4da",
    "linecolor": "#c6cbd4",
    "ticks": "outside",
    "tickcolor": "#c6cbd4",
    "automargin": True,
}


def add_threshold(fig: FigureBuilder, y: float, label: str) -> None:
    """The dashed line of a verdict threshold at ``y``, labelled ``label`` at its right end."""
    line = {"dash": "dash", "color": "#1d2330", "width": 1.2}
    fig.add_hline(y=y, line=line, annotation_text=label, annotation_position="top right")


def house_style(
    fig: FigureBuilder, title: str, x_title: str, y_title: str, **extra: Any
) -> FigureBuilder:
    """The calm house style shared by every figure (no heavy template in the JSON).

    Parameters
    ----------
    fig : FigureBuilder
        The figure, styled in place.
    title, x_title, y_title : str
        The figure's title and its axes' titles.
    **extra
        Further layout keys.

    Returns
    -------
    FigureBuilder
        ``fig``.
    """
    fig.update_layout(
        template=pio.templates["none"].to_plotly_json(),
        title={"text": title, "x": 0.0, "xanchor": "left", "font": {"size": 15}},
        font={"family": _FONT, "size": 12, "color": "#1d2330"},
        paper_bgcolor="#ffffff",
        plot_bgcolor="#ffffff",
        xaxis={"title": {"text": x_title}, **_AXIS},
        yaxis={"title": {"text": y_title}, **_AXIS},
        legend={"orientation": "h", "y": -0.3, "yanchor": "top", "x": 0.0},
        margin={"t": 50, "r": 20, "b": 40, "l": 60},
        hoverlabel={"font": {"family": _FONT}},
        **extra,
    )
    return fig


def group_colour(
    index: int, group: str | None = None, colours: Mapping[str, str] | None = None
) -> str:
    """The colour of a group: from ``colours`` when it names the group, else the index-th.

    Parameters
    ----------
    index : int
        The group's place in the list of groups.
    group : str, optional
        Its label.
    colours : dict, optional
        group -> colour, for the groups whose colour means something.

    Returns
    -------
    str
        A CSS colour.
    """
    if colours and group is not None and group in colours:
        return colours[group]
    return GROUP_COLOURS[index % len(GROUP_COLOURS)]


def tint(hex_colour: str, alpha: float = 0.25) -> str:
    """``#rrggbb`` as a translucent ``rgba(r,g,b,alpha)`` (a box's fill).

    Parameters
    ----------
    hex_colour : str
        ``#rrggbb``.
    alpha : float
        Opacity, 0-1.

    Returns
    -------
    str
        The CSS colour.
    """
    r, g, b = (int(hex_colour[i : i + 2], 16) for i in (1, 3, 5))
    return f"rgba({r},{g},{b},{alpha})"


def criterion_speeds(criterion: Mapping[str, Any] | None) -> list[tuple[str, float, str]]:
    """The criterion's speeds that are set, as ``(name, speed [rpm], colour)``.

    Parameters
    ----------
    criterion : dict, optional
        ``reference_speed_rpm`` and ``fault_speed_rpm`` (either may be missing).

    Returns
    -------
    list of tuple
        ``("s_ref", 3800.0, "#1f5fbf")`` and / or ``("s_fault", ...)``, in that order.
    """
    out = []
    for key, name, colour in CRITERION_SPEEDS:
        value = finite_or_none((criterion or {}).get(key))
        if value is not None:
            out.append((name, value, colour))
    return out
