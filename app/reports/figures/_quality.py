"""The OC curve of a lot's sampling plan, from ``GET /api/v1/lots/{code}/disposition``'s
``oc_curve`` (:func:`app.quality.service.oc_points`): the lot page and the lot report draw
the same figure.

Probability of acceptance against the fraction nonconforming (in percent on the axis),
the AQL marked as a dashed line, the lot's observed fraction (nonconforming / inspected)
as a point on the curve with its Pa.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import plotly.graph_objects as go

from app.reports.figures._builder import FigureBuilder, scatter
from app.reports.figures._style import house_style

__all__ = ["OBSERVED_COLOUR", "oc_figure"]

OBSERVED_COLOUR = "#c62828"
"""The lot's observed fraction nonconforming on the curve."""
_CURVE = "#1f5fbf"
_AQL_LINE = {"color": "#5a6270", "width": 1.2, "dash": "dash"}


def oc_figure(oc: Mapping[str, Any], plan: Mapping[str, Any]) -> go.Figure:
    """The OC curve of a single sampling plan, the lot's observed fraction marked.

    Parameters
    ----------
    oc : dict
        ``fraction_nonconforming``, ``probability_of_acceptance`` (lists),
        ``observed_fraction``, ``observed_probability`` (or None).
    plan : dict
        The plan: ``sample_size``, ``accept``, ``reject``, ``code_letter``, ``aql``,
        ``severity``.

    Returns
    -------
    go.Figure
    """
    p = [100.0 * float(x) for x in oc["fraction_nonconforming"]]
    pa = [float(x) for x in oc["probability_of_acceptance"]]
    fig = FigureBuilder()
    label = f"n = {plan['sample_size']}, Ac = {plan['accept']}, Re = {plan['reject']}"
    fig.add_trace(
        scatter(x=p, y=pa, mode="lines", name=f"OC curve ({label})",
                line={"color": _CURVE, "width": 2},
                hovertemplate="p = %{x:.3g} %<br>Pa = %{y:.3f}<extra></extra>")
    )  # fmt: skip
    observed = oc.get("observed_fraction")
    if observed is not None and oc.get("observed_probability") is not None:
        fig.add_trace(
            scatter(x=[100.0 * float(observed)], y=[float(oc["observed_probability"])],
                    mode="markers+text", name="this lot (observed)",
                    text=[f"this lot: {100 * float(observed):.3g} %"], textposition="top right",
                    textfont={"color": OBSERVED_COLOUR},
                    marker={"color": OBSERVED_COLOUR, "size": 12, "symbol": "diamond"},
                    hovertemplate="observed p = %{x:.3g} %<br>Pa = %{y:.3f}<extra></extra>")
        )  # fmt: skip
    if plan.get("aql") is not None and float(plan["aql"]) <= max(p, default=0.0):
        fig.add_vline(float(plan["aql"]), _AQL_LINE, f"AQL {plan['aql']:g} %", "top right")
    title = (
        f"OC curve, {plan.get('severity') or 'normal'} inspection, "
        f"code letter {plan.get('code_letter')}"
    )
    house_style(fig, title, "fraction nonconforming p [%]", "probability of acceptance Pa")
    fig.update_yaxes(range=[0, 1.05])
    fig.update_xaxes(rangemode="tozero")
    return fig.build()
