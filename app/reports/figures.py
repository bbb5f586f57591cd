"""Every Plotly figure of the product, built once from plain engine results.

The pages, the HTML report and the CLI draw the same figures (DESIGN.md).
Functions take JSON-like dicts (the forms the engine's ``*_to_json`` give and
the service stores), so they work the same on fresh and stored results.

Figures aggregate: box plots are drawn from precomputed box statistics
(``go.Box`` with ``q1``/``median``/``q3``/``lowerfence``/``upperfence``), never
from every sample, and long spectra are reduced to their per-bin maxima
before they reach the browser (:func:`reduce_for_display`), so a lot of a
thousand bearings or a ten-second recording stays a small page.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import plotly.graph_objects as go
import plotly.io as pio

from engine import finite_or_none

__all__ = [
    "PAPER_PEAKS_RPM",
    "FACTOR_COLOURS",
    "GROUP_COLOURS",
    "VERDICT_COLOURS",
    "LINE_COLOURS",
    "bearing_rms_figure",
    "calibration_factor_figure",
    "calibration_ratio_figure",
    "fault_feature_figure",
    "figure_div",
    "group_colour",
    "reduce_for_display",
    "rms_box_figure",
    "roc_figure",
    "spectrum_figure",
    "speed_shift_figure",
    "sweep_figure",
]

PAPER_PEAKS_RPM = {"nominal (paper)": 3815.0, "under-lubricated (paper)": 3960.0}
"""The paper's measured speeds of maximum rms, drawn for reference."""

FACTOR_COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"]

VERDICT_COLOURS = {
    "pass": "#2e7d32",
    "fail": "#c62828",
    "marginal": "#ef8f00",
    "incomplete": "#8a8f98",
}
"""One colour per verdict, the same on every page, the report and the tables."""

GROUP_COLOURS = ["#1f5fbf", "#c62828", "#7b3fa0", "#00897b", "#ef8f00", "#6d4c41", "#5c6bc0"]
"""Colours of the grease / verdict groups, in the order the groups are listed."""

LINE_COLOURS = {
    "ftf": "#6d4c41",
    "bpfo": "#c62828",
    "bpfi": "#1f5fbf",
    "bsf": "#2e7d32",
    "shaft": "#8a8f98",
}
"""Colours of the characteristic-frequency markers."""

MAX_DISPLAY_POINTS = 4000
"""A spectrum is reduced to at most this many points before it is drawn."""

_FONT = "system-ui, -apple-system, 'Segoe UI', Roboto, sans-serif"
_AXIS = {
    "gridcolor": "#e6e8ec",
    "zerolinecolor": "#d0d4da",
    "linecolor": "#c6cbd4",
    "ticks": "outside",
    "tickcolor": "#c6cbd4",
    "automargin": True,
}


def _merge(into: dict[str, Any], new: Mapping[str, Any]) -> None:
    for key, value in new.items():
        if isinstance(value, Mapping) and isinstance(into.get(key), dict):
            _merge(into[key], value)
        else:
            into[key] = dict(value) if isinstance(value, Mapping) else value


class _Fig:
    """A figure assembled as plain dicts, wrapped into a ``go.Figure`` once at the end.

    plotly.py's incremental API (``add_trace``, ``update_layout``, ``add_vline``) walks
    its property tree at every call; on a 1000-bearing lot that cost most of a second.
    Built as dicts and wrapped once without validation (``_validate=False``), the same
    figure takes a few milliseconds. The keys are plotly.js's; the browser tests check
    that plotly.js draws them.
    """

    def __init__(self) -> None:
        self.data: list[dict[str, Any]] = []
        self.layout: dict[str, Any] = {"shapes": [], "annotations": []}

    def add_trace(self, trace: dict[str, Any]) -> None:
        self.data.append({k: v for k, v in trace.items() if v is not None})

    def update_layout(self, layout: Mapping[str, Any] | None = None, **kwargs: Any) -> None:
        _merge(self.layout, {**(layout or {}), **kwargs})

    def update_xaxes(self, **kwargs: Any) -> None:
        _merge(self.layout, {"xaxis": kwargs})

    def update_yaxes(self, **kwargs: Any) -> None:
        _merge(self.layout, {"yaxis": kwargs})

    def _line(
        self,
        axis: str,
        value: float,
        line: Mapping[str, Any],
        text: str | None,
        position: str,
        font: Mapping[str, Any] | None,
    ) -> None:
        other = "y" if axis == "x" else "x"
        self.layout["shapes"].append(
            {
                "type": "line",
                "xref": "x" if axis == "x" else "paper",
                "yref": "y" if axis == "y" else "paper",
                f"{axis}0": value,
                f"{axis}1": value,
                f"{other}0": 0,
                f"{other}1": 1,
                "line": dict(line),
            }
        )
        if text:
            vertical, side = (position.split() + ["right"])[:2]
            annotation: dict[str, Any] = {
                "text": text,
                "showarrow": False,
                "font": dict(font or {}),
            }
            if axis == "x":
                annotation.update(
                    x=value,
                    xref="x",
                    y=1.0 if vertical == "top" else 0.0,
                    yref="paper",
                    yanchor="bottom" if vertical == "top" else "top",
                    xanchor="right" if side == "left" else "left",
                )
            else:
                annotation.update(
                    y=value,
                    yref="y",
                    x=1.0 if side == "right" else 0.0,
                    xref="paper",
                    xanchor="right" if side == "right" else "left",
                    yanchor="bottom" if vertical == "top" else "top",
                )
            self.layout["annotations"].append(annotation)

    def add_vline(
        self,
        x: float,
        line: Mapping[str, Any],
        annotation_text: str | None = None,
        annotation_position: str = "top right",
        annotation_font: Mapping[str, Any] | None = None,
    ) -> None:
        self._line("x", x, line, annotation_text, annotation_position, annotation_font)

    def add_hline(
        self,
        y: float,
        line: Mapping[str, Any],
        annotation_text: str | None = None,
        annotation_position: str = "top right",
        annotation_font: Mapping[str, Any] | None = None,
    ) -> None:
        self._line("y", y, line, annotation_text, annotation_position, annotation_font)

    def build(self) -> go.Figure:
        return go.Figure({"data": self.data, "layout": self.layout}, _validate=False)


def _figure() -> _Fig:
    return _Fig()


def _scatter(**kwargs: Any) -> dict[str, Any]:
    return {"type": "scatter", **kwargs}


def _box(**kwargs: Any) -> dict[str, Any]:
    return {"type": "box", **kwargs}


def _layout(fig: _Fig, title: str, x_title: str, y_title: str, **extra: Any) -> _Fig:
    """The calm house style shared by every figure (no heavy template in the JSON)."""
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


def figure_div(fig: go.Figure, div_id: str, *, height_px: int = 420, title: bool = True) -> str:
    """HTML of one figure: a div and the script that draws it with the page's plotly.js.

    plotly.js itself is not included (the page loads it once, or the report
    inlines it once). The JSON is escaped by plotly (``<`` as ``\\u003c``),
    so serial numbers or notes can never close the script. ``title=False``
    drops the figure's own title (a page card's heading names it).
    """
    data = fig.to_dict()
    if not title:
        layout = data.setdefault("layout", {})
        layout.pop("title", None)
        layout.setdefault("margin", {})["t"] = 30
    return pio.to_html(
        data,
        validate=False,
        full_html=False,
        include_plotlyjs=False,
        div_id=div_id,
        default_height=f"{height_px}px",
        default_width="100%",
        config={
            "responsive": True,
            "displaylogo": False,
            "modeBarButtonsToRemove": ["lasso2d", "select2d"],
        },
    )


def group_colour(
    index: int, group: str | None = None, colours: Mapping[str, str] | None = None
) -> str:
    """The colour of a group: from ``colours`` when it names the group, else the index-th."""
    if colours and group in colours:
        return colours[group]
    return GROUP_COLOURS[index % len(GROUP_COLOURS)]


# --- simulation --------------------------------------------------------------


def sweep_figure(
    sweep: dict[str, Any], title: str = "Simulated rms against shaft speed"
) -> go.Figure:
    """rms against speed per stiffness factor, peaks marked, the paper's peaks for reference.

    Parameters
    ----------
    sweep : dict
        The JSON form of a sweep (``engine.sweep.sweep_to_json``).
    """
    fig = _figure()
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
            _scatter(
                x=speeds,
                y=rms,
                mode="lines+markers",
                name=label,
                line={"color": colour},
                marker={"size": 4},
            )
        )
        fig.add_trace(
            _scatter(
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
    _layout(fig, title, "shaft speed [rpm]", "rms acceleration [m/s²]")
    fig.update_layout(margin={"t": 60})
    return fig.build()


# --- a lot ---------------------------------------------------------------------


def _criterion_marks(criterion: Mapping[str, Any] | None) -> dict[str, str]:
    """speed label -> "s_ref" / "s_fault" for the criterion's two speeds."""
    marks: dict[str, str] = {}
    for key, name in (("reference_speed_rpm", "s_ref"), ("fault_speed_rpm", "s_fault")):
        value = finite_or_none((criterion or {}).get(key))
        if value is not None:
            marks[f"{value:.0f}"] = name
    return marks


def _speed_label(speed_rpm: float, marks: Mapping[str, str] | None = None) -> str:
    """A speed as a category label, with its criterion role when it has one ("3800 · s_ref")."""
    label = f"{float(speed_rpm):.0f}"
    if marks and label in marks:
        return f"{label} · {marks[label]}"
    return label


def rms_box_figure(
    box_stats: Sequence[Mapping[str, Any]],
    criterion: Mapping[str, Any] | None = None,
    *,
    colours: Mapping[str, str] | None = None,
    title: str = "rms per speed and group",
) -> go.Figure:
    """Box plots of rms per speed, one box per group at each speed (the paper's Fig. 4).

    Parameters
    ----------
    box_stats : sequence of dict
        One entry per (group, speed): ``group`` (label), ``speed_rpm``, ``n``,
        ``q1``, ``median``, ``q3``, ``lowerfence``, ``upperfence`` [m/s²]
        (whiskers as the caller computed them), optionally ``mean``.
        Groups keep the order of their first appearance.
    criterion : dict, optional
        ``reference_speed_rpm`` and ``fault_speed_rpm``: their speeds are
        labelled on the axis ("3800 · s_ref").
    colours : dict, optional
        group -> colour.
    """
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for entry in box_stats:
        groups.setdefault(str(entry["group"]), []).append(entry)
    speeds = sorted({float(e["speed_rpm"]) for e in box_stats})
    marks = _criterion_marks(criterion)
    fig = _figure()
    for i, (group, entries) in enumerate(groups.items()):
        entries = sorted(entries, key=lambda e: float(e["speed_rpm"]))
        colour = group_colour(i, group, colours)
        fig.add_trace(
            _box(
                name=group,
                x=[_speed_label(e["speed_rpm"], marks) for e in entries],
                q1=[e["q1"] for e in entries],
                median=[e["median"] for e in entries],
                q3=[e["q3"] for e in entries],
                lowerfence=[e["lowerfence"] for e in entries],
                upperfence=[e["upperfence"] for e in entries],
                marker={"color": colour},
                line={"color": colour, "width": 1.5},
                fillcolor=_tint(colour),
                text=[f"n = {e.get('n', '?')}" for e in entries],
                hoverinfo="y+name+text",
                offsetgroup=group,
            )
        )
    _layout(
        fig,
        title,
        "shaft speed set point [rpm]",
        "rms acceleration [m/s²]",
        boxmode="group",
        boxgap=0.25,
        boxgroupgap=0.1,
    )
    fig.update_xaxes(
        type="category",
        categoryorder="array",
        categoryarray=[_speed_label(s, marks) for s in speeds],
    )
    return fig.build()


def _tint(hex_colour: str, alpha: float = 0.25) -> str:
    r, g, b = (int(hex_colour[i : i + 2], 16) for i in (1, 3, 5))
    return f"rgba({r},{g},{b},{alpha})"


def speed_shift_figure(
    medians: Mapping[str, Mapping[str, Any]],
    criterion: Mapping[str, Any] | None = None,
    *,
    colours: Mapping[str, str] | None = None,
    label_peaks: Sequence[str] | None = None,
    title: str = "Median rms against speed: the speed shift",
) -> go.Figure:
    """Median rms against speed per group, each group's peak marked, s_ref and s_fault drawn.

    Parameters
    ----------
    medians : dict
        group label -> ``{"speeds_rpm": [...], "median_rms_m_s2": [...],
        "peak_speed_rpm"?: float, "peak_rms_m_s2"?: float}``.
    criterion : dict, optional
        ``reference_speed_rpm``, ``fault_speed_rpm`` (the set points used) and
        optionally ``reference_peak_rpm`` / ``fault_peak_rpm`` (refined peaks).
    colours : dict, optional
        group -> colour.
    label_peaks : sequence of str, optional
        The groups whose peak speed is written next to its star (default all);
        the others show it on hover only, so that close peaks do not overlap.
    """
    fig = _figure()
    for i, (group, series) in enumerate(medians.items()):
        colour = group_colour(i, group, colours)
        fig.add_trace(
            _scatter(
                x=series["speeds_rpm"],
                y=series["median_rms_m_s2"],
                mode="lines+markers",
                name=group,
                line={"color": colour, "width": 2},
                marker={"size": 6},
            )
        )
        peak = finite_or_none(series.get("peak_speed_rpm"))
        peak_rms = finite_or_none(series.get("peak_rms_m_s2"))
        if peak is not None and peak_rms is not None:
            labelled = label_peaks is None or group in label_peaks
            fig.add_trace(
                _scatter(
                    x=[peak],
                    y=[peak_rms],
                    mode="markers+text" if labelled else "markers",
                    name=f"peak of {group}",
                    marker={
                        "color": colour,
                        "size": 13,
                        "symbol": "star",
                        "line": {"color": "#ffffff", "width": 1},
                    },
                    text=[f"{peak:.0f} rpm"],
                    textposition="top center",
                    textfont={"color": colour},
                    showlegend=False,
                    hovertemplate=f"peak of {group}: %{{x:.0f}} rpm<extra></extra>",
                )
            )
    _layout(fig, title, "shaft speed [rpm]", "median rms acceleration [m/s²]")
    if criterion:
        for key, name, colour in (
            ("reference_speed_rpm", "s_ref", "#1f5fbf"),
            ("fault_speed_rpm", "s_fault", "#c62828"),
        ):
            value = finite_or_none(criterion.get(key))
            if value is None:
                continue
            fig.add_vline(
                x=value,
                line={"dash": "dash", "color": colour, "width": 1.5},
                annotation_text=f"{name} = {value:.0f} rpm",
                annotation_position="top left" if name == "s_ref" else "top right",
                annotation_font={"color": colour, "size": 11},
            )
    fig.update_layout(margin={"t": 70})
    return fig.build()


def fault_feature_figure(
    bearings: Sequence[Mapping[str, Any]],
    threshold: float = 1.0,
    *,
    title: str = "Fault feature R = rms(s_ref) / rms(s_fault) per bearing",
) -> go.Figure:
    """R per bearing, coloured by verdict, the threshold drawn (the paper's Fig. 5).

    Parameters
    ----------
    bearings : sequence of dict
        ``serial``, ``ratio`` (None when incomplete), ``verdict``, optionally
        ``role`` and ``grease_fraction``. Bearings without a ratio are left out
        (they are counted in the table).
    threshold : float
        The pass threshold on R.
    """
    fig = _figure()
    indexed = [(i + 1, b) for i, b in enumerate(bearings)]
    for verdict, colour in VERDICT_COLOURS.items():
        for reference in (False, True):
            points = [
                (i, b)
                for i, b in indexed
                if b.get("verdict") == verdict
                and finite_or_none(b.get("ratio")) is not None
                and (b.get("role") == "reference") == reference
            ]
            if not points:
                continue
            fig.add_trace(
                _scatter(
                    x=[i for i, _ in points],
                    y=[float(b["ratio"]) for _, b in points],
                    mode="markers",
                    name=f"{verdict}{', reference' if reference else ''} ({len(points)})",
                    legendgroup=verdict,
                    marker={
                        "color": colour,
                        "size": 8 if len(points) < 300 else 5,
                        "symbol": "diamond" if reference else "circle",
                        "line": {"color": "#ffffff", "width": 0.5},
                    },
                    text=[_bearing_hover(b) for _, b in points],
                    hovertemplate="%{text}<br>R = %{y:.3f}<extra></extra>",
                )
            )
    fig.add_hline(
        y=threshold,
        line={"dash": "dash", "color": "#1d2330", "width": 1.2},
        annotation_text=f"threshold {threshold:g}",
        annotation_position="top right",
    )
    _layout(fig, title, "bearing (in lot order; ◆ reference, ● to screen)", "R")
    return fig.build()


def _bearing_hover(b: Mapping[str, Any]) -> str:
    text = str(b.get("serial", ""))
    if b.get("role") == "reference":
        grease = finite_or_none(b.get("grease_fraction"))
        text += " (reference" + (f", grease {grease:g})" if grease is not None else ")")
    return text


def roc_figure(
    roc: Mapping[str, Any], *, title: str = "ROC of R on the reference bearings"
) -> go.Figure:
    """The ROC curve of R separating nominal from under-lubricated references.

    Parameters
    ----------
    roc : dict
        ``false_positive_rate`` and ``true_positive_rate`` (lists), optionally
        ``thresholds``, ``auc``, ``best_threshold`` and the best point's
        ``best_false_positive_rate`` / ``best_true_positive_rate``. The keys
        ``fpr`` / ``tpr`` are accepted too.
    """
    fpr = list(roc.get("false_positive_rate", roc.get("fpr", [])))
    tpr = list(roc.get("true_positive_rate", roc.get("tpr", [])))
    thresholds = roc.get("thresholds")
    fig = _figure()
    fig.add_trace(
        _scatter(
            x=[0, 1],
            y=[0, 1],
            mode="lines",
            name="chance",
            line={"dash": "dot", "color": "#b0b5bd"},
            hoverinfo="skip",
        )
    )
    auc = finite_or_none(roc.get("auc"))
    fig.add_trace(
        _scatter(
            x=fpr,
            y=tpr,
            mode="lines+markers",
            name="R" + (f" (AUC {auc:.3f})" if auc is not None else ""),
            line={"color": "#1f5fbf", "shape": "hv"},
            marker={"size": 5},
            text=[f"threshold {t:.3f}" for t in thresholds] if thresholds else None,
        )
    )
    best = finite_or_none(roc.get("best_threshold"))
    bx, by = (
        finite_or_none(roc.get("best_false_positive_rate")),
        finite_or_none(roc.get("best_true_positive_rate")),
    )
    if best is not None and bx is not None and by is not None:
        fig.add_trace(
            _scatter(
                x=[bx],
                y=[by],
                mode="markers+text",
                name="best (Youden's J)",
                marker={"color": "#c62828", "size": 12, "symbol": "star"},
                text=[f"R > {best:.3f}"],
                textposition="bottom right",
            )
        )
    _layout(fig, title, "false positive rate (nominal bearings failed)", "true positive rate")
    fig.update_xaxes(range=[-0.02, 1.02])
    fig.update_yaxes(range=[-0.02, 1.05])
    return fig.build()


# --- a bearing ----------------------------------------------------------------


def bearing_rms_figure(
    recordings: Sequence[Mapping[str, Any]],
    criterion: Mapping[str, Any] | None = None,
    *,
    title: str = "rms against speed",
) -> go.Figure:
    """One bearing's rms against speed: every repeat, and the median per speed.

    Parameters
    ----------
    recordings : sequence of dict
        ``speed_rpm``, ``rms_m_s2``, optionally ``repeat`` and ``id``.
    criterion : dict, optional
        ``reference_speed_rpm`` and ``fault_speed_rpm`` are drawn.
    """
    by_speed: dict[float, list[float]] = {}
    for r in recordings:
        by_speed.setdefault(float(r["speed_rpm"]), []).append(float(r["rms_m_s2"]))
    speeds = sorted(by_speed)
    fig = _figure()
    fig.add_trace(
        _scatter(
            x=[float(r["speed_rpm"]) for r in recordings],
            y=[float(r["rms_m_s2"]) for r in recordings],
            mode="markers",
            name="each recording",
            marker={"color": "#8a8f98", "size": 7, "opacity": 0.8},
            text=[
                f"repeat {r.get('repeat')}" if r.get("repeat") is not None else ""
                for r in recordings
            ],
            hovertemplate="%{x:.0f} rpm: %{y:.4g} m/s² %{text}<extra></extra>",
        )
    )
    fig.add_trace(
        _scatter(
            x=speeds,
            y=[float(np.median(by_speed[s])) for s in speeds],
            mode="lines+markers",
            name="median of repeats",
            line={"color": "#1f5fbf", "width": 2},
            marker={"size": 6},
        )
    )
    _layout(fig, title, "shaft speed set point [rpm]", "rms acceleration [m/s²]")
    if criterion:
        for key, name, colour in (
            ("reference_speed_rpm", "s_ref", "#1f5fbf"),
            ("fault_speed_rpm", "s_fault", "#c62828"),
        ):
            value = finite_or_none(criterion.get(key))
            if value is not None:
                fig.add_vline(
                    x=value,
                    line={"dash": "dash", "color": colour, "width": 1.2},
                    annotation_text=name,
                    annotation_font={"color": colour},
                )
    return fig.build()


def reduce_for_display(
    freq_hz: Sequence[float] | np.ndarray,
    amplitude: Sequence[float] | np.ndarray,
    max_points: int = MAX_DISPLAY_POINTS,
    f_max_hz: float | None = None,
) -> tuple[list[float], list[float]]:
    """A spectrum cut at ``f_max_hz`` and reduced to at most ``max_points`` points.

    Each kept point is the largest line of its run of bins (peaks survive;
    the noise floor thins out), so the drawn spectrum looks like the full one.
    """
    f = np.asarray(freq_hz, dtype=float)
    a = np.asarray(amplitude, dtype=float)
    if f_max_hz is not None:
        keep = f <= f_max_hz
        f, a = f[keep], a[keep]
    n = f.size
    if n <= max_points:
        return f.tolist(), a.tolist()
    step = math.ceil(n / max_points)
    m = (n // step) * step
    blocks = a[:m].reshape(-1, step)
    idx = blocks.argmax(axis=1) + np.arange(0, m, step)
    if m < n:
        idx = np.append(idx, m + int(np.argmax(a[m:])))
    return f[idx].tolist(), a[idx].tolist()


def spectrum_figure(
    freq_hz: Sequence[float],
    amplitude: Sequence[float],
    lines_hz: Mapping[str, float] | None = None,
    *,
    harmonics: int = 1,
    title: str = "Spectrum",
    y_title: str = "amplitude [m/s²]",
    x_max_hz: float | None = None,
    log_y: bool = False,
) -> go.Figure:
    """An (envelope) spectrum with the characteristic frequencies marked.

    Parameters
    ----------
    freq_hz, amplitude : sequence of float
        The spectrum (reduce long ones with :func:`reduce_for_display` first).
    lines_hz : dict, optional
        name -> frequency [Hz], e.g. ``{"ftf", "bpfo", "bpfi", "bsf", "shaft"}``;
        each is drawn at 1x and up to ``harmonics`` x.
    """
    fig = _figure()
    fig.add_trace(
        _scatter(
            x=list(freq_hz),
            y=list(amplitude),
            mode="lines",
            name="spectrum",
            line={"color": "#1d2330", "width": 1},
            showlegend=False,
            hovertemplate="%{x:.1f} Hz: %{y:.3g}<extra></extra>",
        )
    )
    top = max((float(v) for v in amplitude), default=1.0)
    span = x_max_hz if x_max_hz is not None else (float(freq_hz[-1]) if len(freq_hz) else 1.0)
    for name, f0 in (lines_hz or {}).items():
        f0v = finite_or_none(f0)
        if f0v is None or f0v <= 0:
            continue
        colour = LINE_COLOURS.get(name, "#5c6bc0")
        xs: list[float | None] = []
        ys: list[float | None] = []
        for h in range(1, harmonics + 1):
            if h * f0v > span:
                break
            xs += [h * f0v, h * f0v, None]
            ys += [0.0, top * 1.05, None]
        if not xs:
            continue
        fig.add_trace(
            _scatter(
                x=xs,
                y=ys,
                mode="lines",
                name=f"{name.upper()} {f0v:.1f} Hz",
                line={"color": colour, "dash": "dash", "width": 1.2},
                hoverinfo="name",
            )
        )
    _layout(fig, title, "frequency [Hz]", y_title)
    if x_max_hz is not None:
        fig.update_xaxes(range=[0, x_max_hz])
    if log_y:
        fig.update_yaxes(type="log")
    return fig.build()


# --- calibration ----------------------------------------------------------------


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
    """
    fig = _figure()
    for i, (group, data) in enumerate(_calibration_groups(calibration)):
        speeds = data.get("speeds_rpm", calibration.get("speeds_rpm"))
        fig.add_trace(
            _scatter(
                x=speeds,
                y=data["factor"],
                mode="lines+markers",
                name=_group_name(group),
                line={"color": group_colour(i)},
                marker={"size": 7},
            )
        )
    _layout(fig, title, "shaft speed [rpm]", "stiffness factor k_b / k_b,Hertz")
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
    """
    groups = _calibration_groups(calibration)
    fig = _figure()
    if not groups:
        return _layout(fig, title, "shaft speed [rpm]", "factor / nominal factor").build()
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
            _scatter(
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
    _layout(fig, title, "shaft speed [rpm]", "factor / nominal factor")
    return fig.build()
