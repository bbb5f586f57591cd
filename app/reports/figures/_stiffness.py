"""The stiffness factor k/k_b per bearing with its confidence interval (docs/MODEL.md section 7).

Drawn beside R's figure (the paper's Fig. 5): the same bearings in the same order,
coloured by the verdict in force, each factor with its interval as an error bar and
the factor's threshold dashed, so a bearing where the factor overruled R shows at a
glance.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import plotly.graph_objects as go

from app.reports.figures._builder import FigureBuilder, scatter
from app.reports.figures._style import VERDICT_COLOURS, add_threshold, house_style
from engine import finite_or_none

__all__ = ["stiffness_factor_figure"]


def _interval(b: Mapping[str, Any]) -> tuple[float, float] | None:
    iv = b.get("stiffness_factor_interval")
    if not isinstance(iv, list | tuple) or len(iv) != 2:
        return None
    lo, hi = (finite_or_none(v) for v in iv)
    return None if lo is None or hi is None else (lo, hi)


def _hover(b: Mapping[str, Any]) -> str:
    text = str(b.get("serial", ""))
    if b.get("role") == "reference":
        grease = finite_or_none(b.get("grease_fraction"))
        text += " (reference" + (f", grease {grease:g})" if grease is not None else ")")
    basis = str(b.get("verdict_basis") or "")
    return text + (f"<br>{basis[:90]}" if basis else "")


def stiffness_factor_figure(
    bearings: Sequence[Mapping[str, Any]],
    threshold: float | None,
    *,
    title: str = "Stiffness factor k/k_b per bearing, from its whole rms-speed curve",
) -> go.Figure:
    """k/k_b per bearing with its interval, coloured by verdict, the threshold dashed.

    Parameters
    ----------
    bearings : sequence of dict
        ``serial``, ``stiffness_factor`` (None without a fit: left out),
        ``stiffness_factor_interval`` ([lo, hi]), ``verdict``, optionally ``role``,
        ``grease_fraction`` and ``verdict_basis``; in lot order (x is the position).
    threshold : float or None
        The factor above which a bearing fails.

    Returns
    -------
    go.Figure
    """
    fig = FigureBuilder()
    indexed = [(i + 1, b) for i, b in enumerate(bearings)]
    for verdict, colour in VERDICT_COLOURS.items():
        for reference in (False, True):
            points = [
                (i, b, _interval(b))
                for i, b in indexed
                if b.get("verdict") == verdict
                and finite_or_none(b.get("stiffness_factor")) is not None
                and (b.get("role") == "reference") == reference
            ]
            if not points:
                continue
            ys = [float(b["stiffness_factor"]) for _, b, _ in points]
            fig.add_trace(
                scatter(
                    x=[i for i, _, _ in points],
                    y=ys,
                    mode="markers",
                    name=f"{verdict}{', reference' if reference else ''} ({len(points)})",
                    legendgroup=verdict,
                    error_y={
                        "type": "data",
                        "symmetric": False,
                        "array": [
                            (iv[1] - y) if iv else 0.0
                            for (_, _, iv), y in zip(points, ys, strict=True)
                        ],
                        "arrayminus": [
                            (y - iv[0]) if iv else 0.0
                            for (_, _, iv), y in zip(points, ys, strict=True)
                        ],
                        "color": colour,
                        "thickness": 1.2,
                        "width": 0,
                    },
                    marker={
                        "color": colour,
                        "size": 8 if len(points) < 300 else 5,
                        "symbol": "diamond" if reference else "circle",
                        "line": {"color": "#ffffff", "width": 0.5},
                    },
                    text=[_hover(b) for _, b, _ in points],
                    hovertemplate="%{text}<br>k/k_b = %{y:.3f}<extra></extra>",
                )
            )
    if threshold is not None:
        add_threshold(fig, threshold, f"threshold {threshold:.3g}")
    house_style(fig, title, "bearing (in lot order; ◆ reference, ● to screen)", "k/k_b")
    return fig.build()
