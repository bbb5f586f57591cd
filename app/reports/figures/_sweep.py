"""The simulation's figure: the model's rms against shaft speed, per stiffness factor."""

from __future__ import annotations

from typing import Any

import plotly.graph_objects as go

from app.reports.figures._builder import FigureBuilder, scatter
from app.reports.figures._style import house_style

__all__ = ["FACTOR_COLOURS", "PAPER_PEAKS_RPM", "sweep_figure"]

PAPER_PEAKS_RPM = {"nominal (paper)": 3815.0, "under-lubricated (paper)": 3960.0}
"""The paper's measured speeds of maximum rms, drawn for reference."""

FACTOR_COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"]
"""One colour per stiffness factor of a sweep, in the sweep's order."""


def sweep_figure(
    sweep: dict[str, Any], title: str = "Simulated rms against shaft speed"
) -> go.Figure:
    """rms against speed per stiffness factor, peaks marked, the paper's peaks for reference.

    Parameters
    ----------
    sweep : dict
        The JSON form of a sweep (``engine.sweep.sweep_to_json``): ``speeds_rpm``,
        ``factors``, and per factor ``rms_m_s2`` [m/s²], ``peak_speed_rpm``,
        ``peak_rms_m_s2``.
    title : str
        The figure's title.

    Returns
    -------
    go.Figure
        The figure.
    """
    fig = FigureBuilder()
    speeds = sweep["speeds_rpm"]
    for i, (factor, rms, peak, peak_rms) in enumerate(
        zip(
            sweep["factors"],
            sweep["rms_m_s2"],
            sweep["peak_speed_rpm"],
            sweep["peak_rms_m_s2"],
            strict=True,
        )
    ):
        colour = FACTOR_COLOURS[i % len(FACTOR_COLOURS)]
        label = f"k_b x {factor:g}"
        fig.add_trace(
            scatter(
                x=speeds,
                y=rms,
                mode="lines+markers",
                name=label,
                line={"color": colour},
                marker={"size": 4},
            )
        )
        fig.add_trace(
            scatter(
                x=[peak],
                y=[peak_rms],
                mode="markers+text",
                name=f"peak {label}",
                marker={"color": colour, "size": 12, "symbol": "star"},
                text=[f"{peak:.0f} rpm"],
                textposition="top center",
                showlegend=False,
            )
        )
    for (label, rpm), side in zip(PAPER_PEAKS_RPM.items(), ("top left", "top right"), strict=False):
        fig.add_vline(
            x=rpm,
            line={"dash": "dot", "color": "#777"},
            annotation_text=f"{label}: {rpm:.0f}",
            annotation_position=side,
            annotation_font={"size": 10, "color": "#5b6375"},
        )
    house_style(fig, title, "shaft speed [rpm]", "rms acceleration [m/s²]")
    fig.update_layout(margin={"t": 60})
    return fig.build()
