"""What the design page shows (``/designs/{id}``): geometry, k_b, the characteristic
frequencies, the simulated sweep, impact tests, the calibration (Figs. 8-9) and the
test-plan advice (:mod:`app.designs.advisor`)."""

from __future__ import annotations

from typing import Any

import plotly.graph_objects as go
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.models import ImpactTest, Job, Lot
from app.designs import advisor
from app.designs import service as designs
from app.pages._parts import ACTIVE_JOB_STATUSES, figure_card, job_view
from app.reports import figures
from engine.design import characteristic_frequencies

__all__ = ["DEFAULT_LINE_SPEED_RPM", "GEOMETRY_LABELS", "design_page"]

DEFAULT_LINE_SPEED_RPM = 3815.0
"""The speed at which a design page lists characteristic frequencies in Hz (the paper's s_ref)."""

GEOMETRY_LABELS = {
    "name": ("Name", ""),
    "ball_count": ("Balls", ""),
    "ball_diameter_mm": ("Ball diameter", "mm"),
    "pitch_diameter_mm": ("Pitch diameter", "mm"),
    "contact_angle_deg": ("Contact angle", "°"),
    "radial_clearance_um": ("Radial clearance", "µm"),
    "groove_conformity_inner": ("Groove conformity, inner", ""),
    "groove_conformity_outer": ("Groove conformity, outer", ""),
    "bearing_mass_g": ("Bearing mass", "g"),
    "rotor_mass_g": ("Rotor mass", "g"),
    "load_n": ("Radial load", "N"),
    "youngs_modulus_gpa": ("Young's modulus", "GPa"),
    "poisson_ratio": ("Poisson's ratio", ""),
    "contact_stiffness_n_per_m1_5": ("Contact stiffness given", "N/m^1.5"),
}
"""A design's JSON keys as the page labels them, with their units."""


def _latest_jobs(
    session: Session, design_id: int, kind: str
) -> tuple[Job | None, Job | None, Job | None]:
    """A design's newest finished job of ``kind`` with a result, its newest active one, and the
    newest one if it failed."""
    jobs = list(
        session.scalars(
            select(Job).where(Job.design_id == design_id, Job.kind == kind).order_by(Job.id.desc())
        )
    )
    done = next((j for j in jobs if j.status == "done" and j.result_json), None)
    active = next((j for j in jobs if j.status in ACTIVE_JOB_STATUSES), None)
    failed = jobs[0] if jobs and jobs[0].status == "failed" else None
    return done, active, failed


def _impact_tests(session: Session, design_id: int) -> list[dict[str, Any]]:
    """The design's impact tests, newest first: who, when, and the analysis."""
    return [
        {
            "id": i.id,
            "created_at": i.created_at.isoformat(),
            "created_by": i.created_by,
            **(i.result_json or {}),
        }
        for i in session.scalars(
            select(ImpactTest)
            .where(ImpactTest.design_id == design_id)
            .order_by(ImpactTest.id.desc())
        )
    ]


def _simulation_view(session: Session, design_id: int) -> dict[str, Any]:
    """The newest simulated sweep (figure, peaks) and the simulation job running or failed."""
    done, active, failed = _latest_jobs(session, design_id, "simulate")
    sweep = done.result_json if done is not None else None
    return {
        "sweep": sweep,
        "sweep_figure": figure_card(figures.sweep_figure(sweep), "fig-sweep", 420)
        if sweep
        else None,
        "sweep_peaks": _sweep_peaks(sweep) if sweep else [],
        "sim_job": job_view(active),
        "sim_failed": job_view(failed),
    }


def _calibration_view(session: Session, design_id: int) -> dict[str, Any]:
    """The newest calibration (its figures and lot) and the calibration job running."""
    done, active, _ = _latest_jobs(session, design_id, "calibrate")
    calibration = (done.result_json or {}).get("calibration") if done else None
    view: dict[str, Any] = {
        "calibration": calibration,
        "calibration_lot": (done.result_json or {}).get("lot") if done else None,
        "calibration_figures": None,
        "cal_job": job_view(active),
    }
    if calibration:
        view["calibration_figures"] = {
            "factor": figure_card(
                figures.calibration_factor_figure(calibration), "fig-cal-factor", 380
            ),
            "ratio": figure_card(
                figures.calibration_ratio_figure(calibration), "fig-cal-ratio", 380
            ),
        }
    return view


def _plan_figure(advice: dict[str, Any]) -> go.Figure:
    """False-accept and false-reject rate [%] against rig time per bearing [min], one point a plan."""
    rows = advice["plans"]
    x = [r["rig_time_s"] / 60 for r in rows]
    text = [
        f"{r['n_speeds']} speeds x {r['repeats']} repeats x {r['record_s']:g} s ({r['rule']})"
        for r in rows
    ]
    fig = go.Figure()
    for key, name, colour in (
        ("false_accept_rate", "false accept (under-lubricated passed)", "#c62828"),
        ("false_reject_rate", "false reject (nominal failed)", "#1f5fbf"),
        ("marginal_rate", "marginal (re-test)", "#ef8f00"),
    ):
        fig.add_trace(
            go.Scatter(
                x=x, y=[100 * r[key] for r in rows], mode="markers", name=name, text=text,
                marker={"color": colour, "size": 9},
                hovertemplate="%{text}<br>%{x:.1f} min: %{y:.1f} %<extra></extra>",
            )
        )  # fmt: skip
    fig.update_layout(
        title="Error rates against rig time",
        xaxis_title="rig time per bearing [min]",
        yaxis_title="rate [%]",
        legend={"orientation": "h", "y": -0.25},
        margin={"l": 60, "r": 20, "t": 40, "b": 40},
    )
    return fig


def _plan_view(session: Session, design_id: int) -> dict[str, Any]:
    """The test-plan advice (:func:`app.designs.advisor.design_advice`) and its figure."""
    plan = advisor.design_advice(session, design_id)
    advice = plan["advice"]
    figure = figure_card(_plan_figure(advice), "fig-plan", 380) if advice else None
    return {"plan": plan, "plan_figure": figure}


def design_page(session: Session, design_id: int, speed_rpm: float | None = None) -> dict[str, Any]:
    """The design page: geometry, k_b, characteristic frequencies, simulation, impact, calibration.

    Parameters
    ----------
    session : Session
        A database session.
    design_id : int
        The design (404 for an unknown one).
    speed_rpm : float, optional
        The shaft speed [rpm] of the characteristic frequencies listed (default
        :data:`DEFAULT_LINE_SPEED_RPM`).

    Returns
    -------
    dict
        The template's context.
    """
    row = designs.get_design(session, design_id)
    info = designs.design_json(session, row)
    design, _params = designs.design_objects(row)
    speed = speed_rpm if speed_rpm and speed_rpm > 0 else DEFAULT_LINE_SPEED_RPM
    freqs = {k: float(v) for k, v in characteristic_frequencies(design, speed).items()}
    lot_codes = list(
        session.scalars(select(Lot.code).where(Lot.design_id == design_id).order_by(Lot.id.desc()))
    )
    return {
        "design": info,
        "geometry": _geometry_rows(row.design_json),
        "freqs": freqs,
        "freq_speed_rpm": speed,
        "multiples": info.get("characteristic_multiples", {}),
        **_simulation_view(session, design_id),
        "impacts": _impact_tests(session, design_id),
        **_calibration_view(session, design_id),
        **_plan_view(session, design_id),
        "lots": lot_codes,
    }


def _geometry_rows(design_json: dict[str, Any]) -> list[tuple[str, str]]:
    rows = []
    for key, (label, unit) in GEOMETRY_LABELS.items():
        value = design_json.get(key)
        if value is None:
            continue
        text = f"{value:g}" if isinstance(value, float) else str(value)
        rows.append((label, f"{text} {unit}".strip()))
    return rows


def _sweep_peaks(sweep: dict[str, Any]) -> list[dict[str, Any]]:
    return [
        {"factor": f, "peak_speed_rpm": p, "peak_rms_m_s2": r, "at_edge": e}
        for f, p, r, e in zip(
            sweep.get("factors", []),
            sweep.get("peak_speed_rpm", []),
            sweep.get("peak_rms_m_s2", []),
            sweep.get("peak_at_edge", []),
            strict=False,
        )
    ]
