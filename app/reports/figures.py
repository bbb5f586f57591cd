"""Every Plotly figure of the product, built once from plain engine results.

The pages, the HTML report and the CLI draw the same figures (DESIGN.md).
Functions take JSON-like dicts (the forms the engine's ``*_to_json`` give and
the service stores), so they work the same on fresh and stored results.
"""

from __future__ import annotations

from typing import Any

import plotly.graph_objects as go

__all__ = ["PAPER_PEAKS_RPM", "FACTOR_COLOURS", "sweep_figure"]

PAPER_PEAKS_RPM = {"nominal (paper)": 3815.0, "under-lubricated (paper)": 3960.0}
"""The paper's measured speeds of maximum rms, drawn for reference."""

FACTOR_COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"]


def sweep_figure(sweep: dict[str, Any], title: str = "Simulated rms against shaft speed") -> go.Figure:
    """rms against speed per stiffness factor, peaks marked, the paper's peaks for reference.

    Parameters
    ----------
    sweep : dict
        The JSON form of a sweep (``engine.sweep.sweep_to_json``).
    """
    fig = go.Figure()
    speeds = sweep["speeds_rpm"]
    for i, (factor, rms, peak, peak_rms) in enumerate(
        zip(sweep["factors"], sweep["rms_m_s2"], sweep["peak_speed_rpm"], sweep["peak_rms_m_s2"], strict=True)
    ):
        colour = FACTOR_COLOURS[i % len(FACTOR_COLOURS)]
        label = f"k_b x {factor:g}"
        fig.add_trace(go.Scatter(x=speeds, y=rms, mode="lines+markers", name=label,
                                 line={"color": colour}, marker={"size": 4}))
        fig.add_trace(go.Scatter(x=[peak], y=[peak_rms], mode="markers+text", name=f"peak {label}",
                                 marker={"color": colour, "size": 12, "symbol": "star"},
                                 text=[f"{peak:.0f} rpm"], textposition="top center",
                                 showlegend=False))
    for label, rpm in PAPER_PEAKS_RPM.items():
        fig.add_vline(x=rpm, line={"dash": "dot", "color": "#777"},
                      annotation_text=f"{label}: {rpm:.0f}", annotation_position="top left")
    fig.update_layout(title=title, xaxis_title="shaft speed [rpm]",
                      yaxis_title="rms acceleration [m/s²]", template="plotly_white",
                      legend={"orientation": "h", "y": -0.2}, margin={"t": 60})
    return fig
