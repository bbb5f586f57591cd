"""The calibration's figures: the stiffness factor per speed and group (the paper's Fig. 8)
and each group's factor relative to the nominal group's (Fig. 9)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import plotly.graph_objects as go

from app.reports.figures._builder import FigureBuilder, scatter
from app.reports.figures._style import group_colour, house_style
from engine import finite_or_none

__all__ = ["calibration_factor_figure", "calibration_ratio_figure"]


def _calibration_groups(calibration: Mapping[str, Any]) -> list[tuple[str, Mapping[str, Any]]]:
    groups = calibration.get("groups", {})
    if isinstance(groups, Mapping):
        return [(str(k), v) for k, v in groups.items()]
    return [(str(g.get("group", g.get("name", i))), g) for i, g in enumerate(groups)]


def _group_name(group: str) -> str:
    """A calibration group for people: a grease fraction ("0.5") reads "grease 0.5"."""
    return f"grease {group}" if finite_or_none(group) is not None else group


def calibration_factor_figure(
    calibration: Mapping[str, Any], *, title: str = "Calibrated stiffness factor per speed"
) -> go.Figure:
    """The stiffness factor per speed for each group (the paper's Fig. 8).

    Parameters
    ----------
    calibration : dict
        ``speeds_rpm`` and ``groups``: group -> ``{"factor": [...],
        "residual"?: [...]}`` (a list of ``{"group", "factor", ...}`` works too;
        a group may carry its own ``speeds_rpm``).

    Returns
    -------
    go.Figure
        The figure.
    """
    fig = FigureBuilder()
    for i, (group, data) in enumerate(_calibration_groups(calibration)):
        speeds = data.get("speeds_rpm", calibration.get("speeds_rpm"))
        fig.add_trace(
            scatter(
                x=speeds,
                y=data["factor"],
                mode="lines+markers",
                name=_group_name(group),
                line={"color": group_colour(i)},
                marker={"size": 7},
            )
        )
    house_style(fig, title, "shaft speed [rpm]", "stiffness factor k_b / k_b,Hertz")
    return fig.build()


def calibration_ratio_figure(
    calibration: Mapping[str, Any],
    *,
    nominal_group: str | None = None,
    title: str = "Stiffness factor relative to the nominal group",
) -> go.Figure:
    """Each group's factor divided by the nominal group's at each speed (the paper's Fig. 9).

    Uses ``ratio_to_nominal`` per group when the calibration carries it,
    else divides by the group named ``nominal_group`` (or the first group).

    Parameters
    ----------
    calibration : dict
        As :func:`calibration_factor_figure` takes it, optionally with
        ``nominal_group`` and per group ``ratio_to_nominal``.
    nominal_group : str, optional
        The group the others are divided by.
    title : str
        The figure's title.

    Returns
    -------
    go.Figure
        The figure.
    """
    groups = _calibration_groups(calibration)
    fig = FigureBuilder()
    if not groups:
        return house_style(fig, title, "shaft speed [rpm]", "factor / nominal factor").build()
    names = [g for g, _ in groups]
    nominal = (
        nominal_group if nominal_group in names else str(calibration.get("nominal_group", names[0]))
    )
    base = dict(groups).get(nominal, groups[0][1])
    for i, (group, data) in enumerate(groups):
        if group == nominal:
            continue
        speeds = data.get("speeds_rpm", calibration.get("speeds_rpm"))
        ratio = data.get("ratio_to_nominal")
        if ratio is None:
            ratio = [
                (finite_or_none(a) or math.nan) / (finite_or_none(b) or math.nan)
                for a, b in zip(data["factor"], base["factor"], strict=False)
            ]
        fig.add_trace(
            scatter(
                x=speeds,
                y=ratio,
                mode="lines+markers",
                name=f"{_group_name(group)} / {_group_name(nominal)}",
                line={"color": group_colour(i)},
                marker={"size": 7},
            )
        )
    fig.add_hline(
        y=1.5,
        line={"dash": "dot", "color": "#8a8f98"},
        annotation_text="1.5 (the model's under-lubrication factor)",
    )
    house_style(fig, title, "shaft speed [rpm]", "factor / nominal factor")
    return fig.build()
