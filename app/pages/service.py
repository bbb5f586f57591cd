"""What each dashboard page shows, gathered from the database as plain dicts.

The router only checks who is asking and renders; everything a page needs is
built here, from the domain services (``app.lots``, ``app.recordings``,
``app.designs``) and the figures of ``app.reports``. Reads only: every write
the pages offer goes through the REST API (with the session's CSRF token).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from markupsafe import Markup
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.core.models import Bearing, Design, ImpactTest, Job, Lot, Recording, Screening
from app.lots import service as lots
from app.reports import figures
from app.reports import service as reports
from engine import finite_or_none

ACTIVE_JOB_STATUSES = ("queued", "running")
DEFAULT_LINE_SPEED_RPM = 3815.0
"""The speed at which a design page lists characteristic frequencies in Hz (the paper's s_ref)."""


LOT_JOB_KINDS = ("ingest_zip", "criterion", "screen")
"""Jobs the lot page follows (a design's simulation or calibration shows on the design page)."""


def _div(fig: Any, div_id: str, height_px: int = 420, *, keep_title: bool = False) -> Markup:
    """A figure for a page card: the card's heading names it, so the plot's own title goes."""
    return Markup(figures.figure_div(fig, div_id, height_px=height_px, title=keep_title))


def _job_view(job: Job | None) -> dict[str, Any] | None:
    if job is None:
        return None
    return {
        "id": job.id,
        "kind": job.kind,
        "status": job.status,
        "progress": job.progress,
        "error": job.error,
        "url": f"/api/v1/jobs/{job.id}",
        "created_at": job.created_at.isoformat(),
        "created_by": job.created_by,
    }


# --- /lots ---------------------------------------------------------------------------


def lots_overview(session: Session, query: str | None = None) -> list[dict[str, Any]]:
    """The lots table: newest first, filtered by ``query`` (code, design, notes; any case)."""
    designs = {d.id: d.name for d in session.scalars(select(Design))}
    n_bearings = dict(
        session.execute(
            select(Bearing.lot_id, func.count(Bearing.id)).group_by(Bearing.lot_id)
        ).all()
    )
    last_recording = dict(
        session.execute(
            select(Bearing.lot_id, func.max(Recording.created_at))
            .join(Recording, Recording.bearing_id == Bearing.id)
            .group_by(Bearing.lot_id)
        ).all()
    )
    latest_ids = (select(func.max(Screening.id)).group_by(Screening.lot_id)).scalar_subquery()
    screenings = {
        s.lot_id: s for s in session.scalars(select(Screening).where(Screening.id.in_(latest_ids)))
    }
    needle = (query or "").strip().lower()
    rows = []
    for lot in session.scalars(select(Lot).order_by(Lot.created_at.desc(), Lot.id.desc())):
        design = designs.get(lot.design_id) if lot.design_id is not None else None
        if (
            needle
            and needle
            not in " ".join([lot.code, design or "", lot.notes or "", lot.status]).lower()
        ):
            continue
        screening = screenings.get(lot.id)
        summary = screening.summary_json if screening else {}
        counts = summary.get("counts") or {}
        times = [
            t
            for t in (
                lot.updated_at,
                last_recording.get(lot.id),
                screening.created_at if screening else None,
            )
            if t is not None
        ]
        last = max(reports._iso(t) or "" for t in times) if times else None
        rows.append(
            {
                "code": lot.code,
                "design": design,
                "design_id": lot.design_id,
                "status": lot.status,
                "bearings": int(n_bearings.get(lot.id, 0)),
                "counts": {v: int(counts.get(v, 0) or 0) for v in reports.VERDICT_ORDER},
                "screened": screening is not None,
                "pass_rate": finite_or_none(summary.get("pass_rate")),
                "last_activity": last,
                "notes": lot.notes or "",
            }
        )
    return rows


def designs_overview(session: Session) -> list[dict[str, Any]]:
    """Every design, for the lot forms and the navigation."""
    return [
        {"id": d.id, "name": d.name} for d in session.scalars(select(Design).order_by(Design.id))
    ]


# --- /lots/{code} -------------------------------------------------------------------


def lot_facts(session: Session, lot: Lot) -> reports.LotReportData:
    """Who measured what, who set the criterion and screened: the lot's provenance."""
    return reports.lot_facts(session, lot)


def lot_page(session: Session, code: str) -> dict[str, Any]:
    """Everything the lot page shows (404 for an unknown lot)."""
    lot = lots.get_lot(session, code)
    info = _lot_info(session, lot)
    facts = lot_facts(session, lot)
    criterion = lots.criterion_json(lot)
    screening = session.scalar(
        select(Screening).where(Screening.lot_id == lot.id).order_by(Screening.id.desc()).limit(1)
    )
    result = screening.result_json if screening is not None else None
    view: dict[str, Any] = {
        "lot": info,
        "facts": facts,
        "criterion": criterion,
        "criterion_facts": reports.criterion_facts(criterion) if criterion else [],
        "screened": result is not None,
        "figures": {},
        "rows": [],
        "summary": {},
        "box_rule": reports.BOX_RULE,
        "verdict_words": reports.VERDICT_WORDS,
        "speeds": lot_speeds(session, lot),
        "roles": lot_roles(session, lot),
        "active_job": _job_view(
            session.scalar(
                select(Job)
                .where(
                    Job.lot_id == lot.id,
                    Job.status.in_(ACTIVE_JOB_STATUSES),
                    Job.kind.in_(LOT_JOB_KINDS),
                )
                .order_by(Job.id.desc())
                .limit(1)
            )
        ),
        "failed_job": None,
    }
    last_job = session.scalar(
        select(Job)
        .where(Job.lot_id == lot.id, Job.kind.in_(LOT_JOB_KINDS))
        .order_by(Job.id.desc())
        .limit(1)
    )
    if last_job is not None and last_job.status == "failed":
        view["failed_job"] = _job_view(last_job)
    if result is not None:
        figs = reports.lot_figures(result)
        view["figures"] = {name: _div(fig, f"fig-{name}") for name, fig in figs.items()}
        view["rows"] = reports.bearing_rows(result)
        view["summary"] = result.get("summary") or {}
        view["result_criterion"] = result.get("criterion") or {}
        view["stale"] = _stale(session, lot, screening)
    return view


def _lot_info(session: Session, lot: Lot) -> dict[str, Any]:
    """The lot's own fields and counts (without loading its screenings' JSON)."""
    n_bearings, n_recordings = lots.lot_counts(session, lot)
    return {
        "code": lot.code,
        "design_id": lot.design_id,
        "notes": lot.notes or "",
        "status": lot.status,
        "bearings": n_bearings,
        "recordings": n_recordings,
        "created_at": lot.created_at.isoformat(),
        "created_by": lot.created_by,
    }


def lot_speeds(session: Session, lot: Lot) -> list[float]:
    """The speed set points the lot was measured at, ascending."""
    return [
        float(s)
        for s in session.scalars(
            select(Recording.speed_rpm)
            .join(Bearing)
            .where(Bearing.lot_id == lot.id)
            .distinct()
            .order_by(Recording.speed_rpm)
        )
    ]


def lot_roles(session: Session, lot: Lot) -> dict[str, int]:
    """Bearings per kind: nominal references, under-lubricated references, to screen."""
    out = {"nominal": 0, "under": 0, "unknown": 0}
    for role, grease in session.execute(
        select(Bearing.role, Bearing.grease_fraction).where(Bearing.lot_id == lot.id)
    ):
        if role == "reference" and grease is not None:
            out["nominal" if grease >= 1.0 else "under"] += 1
        else:
            out["unknown"] += 1
    return out


def _stale(session: Session, lot: Lot, screening: Screening | None) -> bool:
    """True when recordings arrived after the latest screening."""
    if screening is None:
        return False
    newest = session.scalar(
        select(func.max(Recording.created_at)).join(Bearing).where(Bearing.lot_id == lot.id)
    )
    return newest is not None and newest > screening.created_at


# --- /lots/{code}/bearings/{serial} ------------------------------------------------------


def _design_for(session: Session, lot: Lot) -> tuple[Any, str]:
    """The lot's design as an engine object, and how the page names it."""
    from engine.design import design_from_json

    if lot.design_id is not None:
        row = session.get(Design, lot.design_id)
        if row is not None:
            return design_from_json(row.design_json), row.name
    return design_from_json(None), "the default design (MODEL.md Table 1): the lot names none"


def bearing_page(
    session: Session, data_dir: Path, code: str, serial: str, recording_id: int | None
) -> dict[str, Any]:
    """The bearing page: recordings, rms against speed, and one recording's spectra."""
    bearing = lots.get_bearing(session, code, serial)
    lot = bearing.lot
    info = lots.bearing_json(session, bearing, code)
    recordings = info["recordings"]
    criterion = lots.criterion_json(lot)
    view: dict[str, Any] = {
        "lot": {"code": lot.code, "design_id": lot.design_id},
        "bearing": info,
        "criterion": criterion,
        "result": info.get("result"),
        "recordings": recordings,
        "rms_figure": _div(figures.bearing_rms_figure(recordings, criterion), "fig-rms", 360)
        if recordings
        else None,
        "selected": None,
        "spectra": None,
    }
    if not recordings:
        return view
    chosen = _choose_recording(recordings, criterion, recording_id)
    view["selected"] = chosen
    view["spectra"] = recording_spectra(session, data_dir, lot, chosen)
    return view


def _choose_recording(
    recordings: list[dict[str, Any]], criterion: dict[str, Any] | None, recording_id: int | None
) -> dict[str, Any]:
    if recording_id is not None:
        for r in recordings:
            if r["id"] == recording_id:
                return r
    s_ref = finite_or_none((criterion or {}).get("reference_speed_rpm"))
    if s_ref is not None:
        at_ref = [r for r in recordings if abs(float(r["speed_rpm"]) - s_ref) < 1e-6]
        if at_ref:
            return at_ref[0]
    return recordings[0]


def recording_spectra(
    session: Session, data_dir: Path, lot: Lot, rec: dict[str, Any]
) -> dict[str, Any]:
    """Spectrum and envelope spectrum of one stored recording, FTF/BPFO/BPFI/BSF marked."""
    from app.recordings import formats
    from app.recordings.store import BlobStore
    from engine.design import characteristic_frequencies
    from engine.signals import amplitude_spectrum, envelope_spectrum

    try:
        data = BlobStore(data_dir).read(rec["sha256"])
        parsed = formats.parse_recording(
            data,
            filename=rec.get("filename"),
            sample_rate_hz=rec["sample_rate_hz"],
            units=rec.get("units") or "m/s^2",
        )
    except (OSError, ValueError) as exc:
        return {"error": f"the raw file of this recording cannot be read: {exc}"}
    design, design_name = _design_for(session, lot)
    speed = finite_or_none(rec.get("measured_speed_rpm")) or float(rec["speed_rpm"])
    lines = {k: float(v) for k, v in characteristic_frequencies(design, speed).items()}
    shaft = speed / 60.0
    x = parsed.samples_m_s2
    fs = float(parsed.sample_rate_hz)
    f, a = amplitude_spectrum(x, fs)
    f_disp, a_disp = figures.reduce_for_display(f, a)
    spectrum = figures.spectrum_figure(
        f_disp,
        a_disp,
        {**lines, "shaft": shaft},
        harmonics=1,
        title=f"Spectrum at {rec['speed_rpm']:.0f} rpm (repeat {rec.get('repeat') or 1})",
        log_y=True,
    )
    try:
        ef, ea, band = envelope_spectrum(x, fs)
    except ValueError as exc:
        return {
            "spectrum": _div(spectrum, "fig-spectrum", 360, keep_title=True),
            "envelope": None,
            "envelope_error": str(exc),
            "lines": lines,
            "shaft_hz": shaft,
            "design_name": design_name,
            "speed_rpm": speed,
        }
    x_max = 4.0 * max(lines.values())
    ef_disp, ea_disp = figures.reduce_for_display(ef, ea, f_max_hz=x_max)
    envelope = figures.spectrum_figure(
        ef_disp,
        ea_disp,
        {**lines, "shaft": shaft},
        harmonics=2,
        title=f"Envelope spectrum (band {band[0]:.0f}-{band[1]:.0f} Hz)",
        x_max_hz=x_max,
    )
    return {
        "spectrum": _div(spectrum, "fig-spectrum", 360, keep_title=True),
        "envelope": _div(envelope, "fig-envelope", 360, keep_title=True),
        "band_hz": band,
        "lines": lines,
        "shaft_hz": shaft,
        "design_name": design_name,
        "speed_rpm": speed,
    }


# --- /upload ---------------------------------------------------------------------------


def upload_page(session: Session, lot_code: str | None) -> dict[str, Any]:
    """The lots to upload into (newest first) and the designs for a new lot."""
    codes = list(session.scalars(select(Lot.code).order_by(Lot.created_at.desc(), Lot.id.desc())))
    return {
        "lots": codes,
        "selected": lot_code if lot_code in codes else (codes[0] if codes else None),
        "designs": designs_overview(session),
    }


def job_recordings(session: Session, code: str, job_id: int) -> list[dict[str, Any]]:
    """The recordings an ingest job of this lot stored (created while it ran)."""
    from app.core.errors import NotFound

    lot = lots.get_lot(session, code)
    job = session.get(Job, job_id)
    if job is None or job.lot_id != lot.id:
        raise NotFound(f"job {job_id} is not a job of lot {code!r}")
    start = job.started_at or job.created_at
    query = (
        select(Recording, Bearing.serial)
        .join(Bearing)
        .where(
            Bearing.lot_id == lot.id,
            Recording.created_at >= start,
            Recording.created_by == job.created_by,
        )
    )
    if job.finished_at is not None:
        query = query.where(Recording.created_at <= job.finished_at)
    rows = session.execute(query.order_by(Bearing.serial, Recording.speed_rpm, Recording.repeat))
    return [
        {
            "id": r.id,
            "serial": serial,
            "speed_rpm": r.speed_rpm,
            "repeat": r.repeat,
            "rms_m_s2": r.rms_m_s2,
            "filename": r.filename,
            "url": f"/lots/{code}/bearings/{serial}?recording={r.id}",
        }
        for r, serial in rows
    ]


# --- /designs/{id} ------------------------------------------------------------------------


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


def design_page(session: Session, design_id: int, speed_rpm: float | None = None) -> dict[str, Any]:
    """The design page: geometry, k_b, characteristic frequencies, simulation, impact, calibration."""
    from app.designs import service as designs
    from engine.design import characteristic_frequencies, design_from_json

    row = designs.get_design(session, design_id)
    info = designs.design_json(session, row)
    design = design_from_json(row.design_json)
    speed = speed_rpm if speed_rpm and speed_rpm > 0 else DEFAULT_LINE_SPEED_RPM
    freqs = {k: float(v) for k, v in characteristic_frequencies(design, speed).items()}
    done, active, failed = _latest_jobs(session, design_id, "simulate")
    sweep = done.result_json if done is not None else None
    cal_done, cal_active, _ = _latest_jobs(session, design_id, "calibrate")
    calibration = (cal_done.result_json or {}).get("calibration") if cal_done else None
    impacts = list(
        session.scalars(
            select(ImpactTest)
            .where(ImpactTest.design_id == design_id)
            .order_by(ImpactTest.id.desc())
        )
    )
    lot_codes = list(
        session.scalars(select(Lot.code).where(Lot.design_id == design_id).order_by(Lot.id.desc()))
    )
    view: dict[str, Any] = {
        "design": info,
        "geometry": _geometry_rows(row.design_json),
        "freqs": freqs,
        "freq_speed_rpm": speed,
        "multiples": info.get("characteristic_multiples", {}),
        "sweep": sweep,
        "sweep_figure": _div(figures.sweep_figure(sweep), "fig-sweep", 420) if sweep else None,
        "sweep_peaks": _sweep_peaks(sweep) if sweep else [],
        "sim_job": _job_view(active),
        "sim_failed": _job_view(failed),
        "impacts": [
            {
                "id": i.id,
                "created_at": i.created_at.isoformat(),
                "created_by": i.created_by,
                **(i.result_json or {}),
            }
            for i in impacts
        ],
        "calibration": calibration,
        "calibration_lot": (cal_done.result_json or {}).get("lot") if cal_done else None,
        "calibration_figures": None,
        "cal_job": _job_view(cal_active),
        "lots": lot_codes,
    }
    if calibration:
        view["calibration_figures"] = {
            "factor": _div(figures.calibration_factor_figure(calibration), "fig-cal-factor", 380),
            "ratio": _div(figures.calibration_ratio_figure(calibration), "fig-cal-ratio", 380),
        }
    return view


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
