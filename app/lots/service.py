"""Lots, bearings, the criterion, screening and results: plain functions (routers, jobs, CLI).

The screening itself is ``engine.screening`` on the rms values stored at
ingest (or, for a criterion from a model whose params set a measurement band,
on the rms in that band taken again from the stored raw files by the same
``engine.screening.measurement_rms``), so the service's verdicts are those of
the offline ``bearing-screen screen`` on the same files.
"""

from __future__ import annotations

import re
import statistics
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.core import audit
from app.core.bearing_roles import REFERENCE
from app.core.deps import CODE_PATTERN, RowWith
from app.core.errors import Conflict, Invalid, NotFound
from app.core.models import Bearing, Design, Job, Lot, Recording, Screening, SwitchingEvent
from app.jobs.service import enqueue
from app.lots.bands import band_measurements
from app.lots.schemas import BearingOut, LotOut
from app.recordings.schemas import check_speed, recording_json
from app.recordings.store import BlobStore
from app.reports.wording import with_role_summary
from engine.advisor import NoiseModel, fit_noise_model
from engine.screening import Criterion, Measurement

CODE_RE = re.compile(CODE_PATTERN)
CRITERION_SOURCES = ("references", "model")


def _check_code(value: str, field: str) -> str:
    if not CODE_RE.match(value):
        raise Invalid(
            f"{field}: {value!r} is not allowed; use 1-100 letters, digits, '.', '_' or '-' "
            "(it appears in URLs), starting with a letter or digit"
        )
    return value


def get_lot(session: Session, code: str) -> Lot:
    """The lot, or 404 naming it."""
    lot = session.scalar(select(Lot).where(Lot.code == code))
    if lot is None:
        raise NotFound(f"lot {code!r} does not exist; create it with POST /api/v1/lots")
    return lot


def get_bearing(session: Session, code: str, serial: str) -> Bearing:
    """The bearing of a lot, or 404 naming what is missing."""
    lot = get_lot(session, code)
    bearing = session.scalar(
        select(Bearing).where(Bearing.lot_id == lot.id, Bearing.serial == serial)
    )
    if bearing is None:
        raise NotFound(
            f"bearing {serial!r} does not exist in lot {code!r}; create it with "
            f"POST /api/v1/lots/{code}/bearings"
        )
    return bearing


def create_lot(
    session: Session,
    *,
    code: str,
    design_id: int | None,
    notes: str | None,
    actor: str,
    supplier: str | None = None,
    batch: str | None = None,
    date_code: str | None = None,
) -> Lot:
    """A new lot (409 if the code is taken, 404 for an unknown design).

    ``supplier``, ``batch`` and ``date_code`` (optional) say where the lot came from;
    lots are followed across time per supplier and design.
    """
    _check_code(code, "code")
    if session.scalar(select(Lot.id).where(Lot.code == code)) is not None:
        raise Conflict(f"code: a lot {code!r} already exists; choose another code or use that lot")
    if design_id is not None and session.get(Design, design_id) is None:
        raise NotFound(
            f"design_id: design {design_id} does not exist; create it with POST /api/v1/designs"
        )
    lot = Lot(
        code=code,
        design_id=design_id,
        notes=notes or "",
        supplier=supplier,
        batch=batch,
        date_code=date_code,
        created_by=actor,
    )
    session.add(lot)
    session.flush()
    audit.record(
        session, actor, "lot.create", f"lot:{code}", design_id=design_id, supplier=supplier
    )
    return lot


def update_lot(
    session: Session, code: str, changes: dict[str, Any], *, clear_criterion: bool, actor: str
) -> Lot:
    """Change a lot's design, notes, supplier, batch or date code (``PATCH /lots/{code}``;
    only the keys in ``changes``), audited with the old and new values.

    A criterion from the model was derived with the lot's design (its calibration and
    sweep, and the measurement band of its params), so the design cannot change under
    it: 409, unless ``clear_criterion`` (the criterion is then cleared, to be derived
    again). A criterion by hand or from the references does not depend on the design
    and stays. 409 too while a criterion or screen job of the lot is queued or running
    (it would finish with the old design, or find its criterion gone). Past screenings stay as they were.
    """
    lot = get_lot(session, code)
    audit_detail: dict[str, Any] = {}
    if "design_id" in changes and changes["design_id"] != lot.design_id:
        design_id = changes["design_id"]
        if design_id is not None and session.get(Design, design_id) is None:
            raise NotFound(
                f"design_id: design {design_id} does not exist; create it with POST /api/v1/designs "
                "(GET /api/v1/designs/{id} shows one)"
            )
        busy = session.execute(
            select(Job.id, Job.kind)
            .where(
                Job.lot_id == lot.id,
                Job.kind.in_(("criterion", "screen")),
                Job.status.in_(("queued", "running")),
            )
            .limit(1)
        ).first()
        if busy is not None:
            raise Conflict(
                f"design_id: a {busy.kind} job of lot {code!r} is queued or running (GET "
                f"/api/v1/jobs/{busy.id}); change the design once it is done or failed"
            )
        if lot.criterion_source == "model":
            if not clear_criterion:
                raise Conflict(
                    f"design_id: lot {code!r} has a criterion from the model of design "
                    f"{lot.design_id}; with another design it must be derived again. Send "
                    '"clear_criterion": true with the design_id to clear it, then PUT '
                    f'/api/v1/lots/{code}/criterion {{"source": "model"}}'
                )
            lot.reference_speed_rpm = lot.fault_speed_rpm = None
            lot.criterion_source = None
            lot.criterion_json = None
            audit_detail["criterion_cleared"] = True
        audit_detail["design_id"] = [lot.design_id, design_id]
        lot.design_id = design_id
    if "notes" in changes and (changes["notes"] or "") != lot.notes:
        lot.notes = changes["notes"] or ""
        audit_detail["notes"] = True
    if "supplier" in changes and changes["supplier"] != lot.supplier:
        counted = session.scalar(
            select(SwitchingEvent.id).where(SwitchingEvent.lot_id == lot.id).limit(1)
        )
        if counted is not None:
            raise Conflict(
                f"supplier: a decision of lot {code!r} counts in the ISO 2859-1 switching history "
                f"of supplier {lot.supplier or '(none)'!r} (GET /api/v1/lots/{code}/switching); "
                "the history keeps the lot where it was inspected, so the supplier stays. Fix "
                "the name on lots not decided yet"
            )
    for key in ("supplier", "batch", "date_code"):
        if key in changes and changes[key] != getattr(lot, key):
            audit_detail[key] = [getattr(lot, key), changes[key]]
            setattr(lot, key, changes[key])
    if audit_detail:
        session.flush()
        audit.record(session, actor, "lot.update", f"lot:{code}", **audit_detail)
    return lot


def criterion_json(lot: Lot) -> dict[str, Any] | None:
    """The criterion in force, as in ``bearing-screen screen --json``, or None."""
    if lot.reference_speed_rpm is None or lot.fault_speed_rpm is None:
        return None
    out = dict(lot.criterion_json or {})
    out.setdefault("band_hz", None)  # by hand, from references, or stored before bands: plain rms
    out.update(
        reference_speed_rpm=lot.reference_speed_rpm,
        fault_speed_rpm=lot.fault_speed_rpm,
        threshold=lot.threshold,
        source=lot.criterion_source,
    )
    return out


def lot_criterion(lot: Lot) -> Criterion:
    """The lot's criterion in force as an ``engine.screening.Criterion`` (peaks and details kept)."""
    stored = lot.criterion_json or {}
    return Criterion(
        reference_speed_rpm=lot.reference_speed_rpm,  # type: ignore[arg-type]
        fault_speed_rpm=lot.fault_speed_rpm,  # type: ignore[arg-type]
        threshold=lot.threshold,
        source=lot.criterion_source or "manual",
        reference_peak_rpm=stored.get("reference_peak_rpm"),
        fault_peak_rpm=stored.get("fault_peak_rpm"),
        details=stored.get("details") or {},
        band_hz=stored.get("band_hz"),  # None for one stored before bands were kept: plain rms
    )


def latest_screening_of(session: Session, lot: Lot) -> Screening | None:
    """The lot's latest screening (the highest id), or None when it was never screened."""
    return session.scalar(
        select(Screening).where(Screening.lot_id == lot.id).order_by(Screening.id.desc()).limit(1)
    )


def lot_counts(session: Session, lot: Lot) -> tuple[int, int]:
    """(bearings, recordings) of a lot, counted by the database."""
    n_bearings = session.scalar(select(func.count(Bearing.id)).where(Bearing.lot_id == lot.id)) or 0
    n_recordings = (
        session.scalar(
            select(func.count(Recording.id)).join(Bearing).where(Bearing.lot_id == lot.id)
        )
        or 0
    )
    return n_bearings, n_recordings


def lot_out(session: Session, lot: Lot) -> LotOut:
    """The API view of a lot: its row, criterion, counts and the latest screening's summary.

    Parameters
    ----------
    session
        The session the lot was read in (the counts and the screening are queried).
    lot
        The lot's row.

    Returns
    -------
    LotOut
        What ``GET /lots/{code}`` sends.
    """
    n_bearings, n_recordings = lot_counts(session, lot)
    screening = latest_screening_of(session, lot)
    return LotOut.model_validate(
        RowWith(
            lot,
            criterion=criterion_json(lot),
            bearings=n_bearings,
            recordings=n_recordings,
            summary=with_role_summary(screening.summary_json) if screening else None,
            screened_at=screening.created_at if screening else None,
        )
    )


def list_lots(session: Session) -> list[LotOut]:
    """Every lot, newest first."""
    lots = session.scalars(select(Lot).order_by(Lot.id.desc()))
    return [lot_out(session, lot) for lot in lots]


def create_bearing(
    session: Session,
    *,
    code: str,
    serial: str,
    bearing_role: str,
    grease_fraction: float | None,
    actor: str,
) -> Bearing:
    """A bearing in an existing lot (409 for a serial already in it); ``bearing_role`` is
    :data:`~app.core.bearing_roles.REFERENCE` or :data:`~app.core.bearing_roles.TO_SCREEN`."""
    lot = get_lot(session, code)
    _check_code(serial, "serial")
    if bearing_role == REFERENCE and grease_fraction is None:
        raise Invalid(
            "grease_fraction: a reference bearing needs its known grease fraction "
            "(1.0 nominal; e.g. 0.5 or 0.25 under-lubricated)"
        )
    if session.scalar(select(Bearing.id).where(Bearing.lot_id == lot.id, Bearing.serial == serial)):
        raise Conflict(
            f"serial: bearing {serial!r} already exists in lot {code!r}; serials are unique in a lot "
            f"(GET /api/v1/lots/{code}/bearings/{serial} shows it)"
        )
    bearing = Bearing(
        lot_id=lot.id,
        serial=serial,
        role=bearing_role,
        grease_fraction=grease_fraction,
        created_by=actor,
    )
    session.add(bearing)
    session.flush()
    lot.updated_at = bearing.created_at
    audit.record(
        session, actor, "bearing.create", f"lot:{code}/bearing:{serial}", role=bearing_role
    )
    return bearing


def _verdict(screening: Screening | None, serial: str) -> dict[str, Any] | None:
    """The bearing's entry in a screening's result, or None."""
    if screening is None:
        return None
    bearings = screening.result_json.get("bearings", [])
    return next((b for b in bearings if b.get("serial") == serial), None)


def bearing_out(session: Session, bearing: Bearing, code: str) -> BearingOut:
    """The API view of a bearing: its row, its recordings and the latest verdict.

    Parameters
    ----------
    session
        The session the bearing was read in.
    bearing
        The bearing's row.
    code
        Its lot's code.

    Returns
    -------
    BearingOut
        What ``GET /lots/{code}/bearings/{serial}`` sends.
    """
    recordings = session.scalars(
        select(Recording)
        .where(Recording.bearing_id == bearing.id)
        .order_by(Recording.speed_rpm, Recording.repeat)
    )
    return BearingOut.model_validate(
        RowWith(
            bearing,
            lot=code,
            recordings=[
                recording_json(r, lot_code=code, serial=bearing.serial) for r in recordings
            ],
            result=_verdict(latest_screening_of(session, bearing.lot), bearing.serial),
        )
    )


def bearing_json(session: Session, bearing: Bearing, code: str) -> dict[str, Any]:
    """:func:`bearing_out` as a plain dict (what the dashboard pages read)."""
    return bearing_out(session, bearing, code).model_dump()


def set_criterion(
    session: Session,
    code: str,
    *,
    reference_speed_rpm: float,
    fault_speed_rpm: float,
    threshold: float,
    source: str,
    details: dict[str, Any] | None,
    actor: str,
) -> Lot:
    """Put a criterion in force on a lot (by hand, or derived by a job)."""
    lot = get_lot(session, code)
    check_speed(reference_speed_rpm, "reference_speed_rpm")
    check_speed(fault_speed_rpm, "fault_speed_rpm")
    if reference_speed_rpm == fault_speed_rpm:
        raise Invalid(
            "fault_speed_rpm: equals reference_speed_rpm, so R would be 1 for every bearing; "
            "give the speed of maximum rms of under-lubricated bearings"
        )
    if not threshold > 0:
        raise Invalid("threshold: must be > 0 (the default is 1.0)")
    lot.reference_speed_rpm = reference_speed_rpm
    lot.fault_speed_rpm = fault_speed_rpm
    lot.threshold = threshold
    lot.criterion_source = source
    lot.criterion_json = details
    audit.record(
        session,
        actor,
        "criterion.set",
        f"lot:{code}",
        reference_speed_rpm=reference_speed_rpm,
        fault_speed_rpm=fault_speed_rpm,
        threshold=threshold,
        source=source,
    )
    return lot


def _check_has_recordings(session: Session, lot: Lot, what: str) -> None:
    """409 at once (not a failed job) for a lot with nothing measured yet."""
    found = session.scalar(
        select(Recording.id).join(Bearing).where(Bearing.lot_id == lot.id).limit(1)
    )
    if found is None:
        raise Conflict(
            f"lot {lot.code!r} has no recordings yet, so {what} has nothing to work on; post "
            f"recordings (POST /api/v1/lots/{lot.code}/bearings/{{serial}}/recordings) or a lot zip "
            f"(POST /api/v1/lots/{lot.code}/uploads) first"
        )


def _check_references(session: Session, lot: Lot) -> None:
    """422 at once (not a failed job) when the lot lacks either kind of reference bearing."""
    rows = (
        session.execute(
            select(Bearing.grease_fraction).where(
                Bearing.lot_id == lot.id, Bearing.role == REFERENCE
            )
        )
        .scalars()
        .all()
    )
    nominal = sum(1 for g in rows if g is not None and g >= 1.0)
    under = sum(1 for g in rows if g is not None and g < 1.0)
    if nominal and under:
        return
    raise Invalid(
        f"source: 'references' needs nominal reference bearings (role reference, grease_fraction "
        f"1.0) and under-lubricated ones (role reference, grease_fraction < 1, e.g. 0.5); lot "
        f"{lot.code!r} has {nominal} nominal and {under} under-lubricated. Add them with POST "
        f"/api/v1/lots/{lot.code}/bearings (or a lot zip), or give the criterion by hand: "
        '{"reference_speed_rpm", "fault_speed_rpm"}'
    )


def start_criterion_job(
    session: Session, code: str, *, source: str, threshold: float | None, actor: str
) -> Job:
    """Queue the derivation of the criterion from the lot's references or from the model."""
    lot = get_lot(session, code)
    if source == "model" and lot.design_id is None:
        raise Invalid(
            f"source: the model needs the lot's design; lot {code!r} has none. Give it one with "
            f'PATCH /api/v1/lots/{code} {{"design_id": ...}} (a design from POST /api/v1/designs)'
        )
    _check_has_recordings(session, lot, f"a criterion from the {source}")
    if source == "references":
        _check_references(session, lot)
    return enqueue(
        session,
        "criterion",
        {"lot": code, "source": source, "threshold": threshold},
        actor=actor,
        lot_id=lot.id,
    )


def start_screen_job(session: Session, code: str, *, actor: str) -> Job:
    """Queue the screening of a lot with its criterion (409 when there is none yet)."""
    lot = get_lot(session, code)
    if lot.reference_speed_rpm is None:
        raise Conflict(
            f"lot {code!r} has no criterion yet; PUT /api/v1/lots/{code}/criterion with "
            '{"reference_speed_rpm", "fault_speed_rpm"} or {"source": "references"} first'
        )
    return enqueue(session, "screen", {"lot": code}, actor=actor, lot_id=lot.id)


# --- the measured rms (the jobs of app.lots.tasks, and calibration) ---------------------


def lot_measurements(
    session: Session,
    lot: Lot,
    *,
    band_hz: tuple[float, float] | None = None,
    data_dir: Any = None,
    problems: list[dict[str, Any]] | None = None,
    serial: str | None = None,
) -> list[Measurement]:
    """The lot's measured rms as ``engine.screening.Measurement`` objects (``serial``: of
    that bearing only).

    Without ``band_hz``: the plain rms stored at ingest (``engine.screening.measurement_rms``
    of the samples, as ``bearing-screen screen`` takes them). With it (the measurement band
    of a criterion from the model): each stored raw file in ``data_dir`` is parsed again and
    its rms taken in the band by the same function the offline screen uses, so service and
    offline screen the same numbers. A recording that cannot be used so (its sample rate is
    below the band's, its raw file unreadable) is left out and described in ``problems``
    (file, row, column, message), as the offline screen lists it.
    """
    columns: list[Any] = [
        Bearing.serial,
        Bearing.role,
        Bearing.grease_fraction,
        Recording.speed_rpm,
        Recording.repeat,
        Recording.rms_m_s2,
    ]
    if band_hz is not None:  # what reading the raw files again needs
        columns += [
            Recording.sha256,
            Recording.filename,
            Recording.source_format,
            Recording.sample_rate_hz,
            Recording.units,
            Recording.id,
        ]
    rows: list[Any] = list(
        session.execute(
            select(*columns)
            .join(Recording, Recording.bearing_id == Bearing.id, isouter=True)
            .where(Bearing.lot_id == lot.id, *([Bearing.serial == serial] if serial else []))
            .order_by(Bearing.id, Recording.speed_rpm, Recording.repeat)
        ).all()
    )
    if band_hz is None:  # the rms stored at ingest, as the offline screen takes it
        return [
            Measurement(
                serial=serial,
                role=bearing_role,
                grease_fraction=grease,
                speed_rpm=speed,
                repeat=repeat or 1,
                rms_m_s2=rms,
                band_hz=None,
            )
            for serial, bearing_role, grease, speed, repeat, rms in rows
            if speed is not None  # a bearing without recordings: incomplete in the results
        ]
    if data_dir is None:
        raise ValueError("lot_measurements: a band needs the data dir of the raw files")
    return band_measurements(rows, BlobStore(data_dir), band_hz, problems)


def lot_noise_model(session: Session, lot: Lot) -> NoiseModel | None:
    """The noise model fitted to the lot's recordings (``engine.advisor.fit_noise_model``), or
    None when no bearing has 2 repeats at 2 speeds; the record length is the median of up to
    200 of its recordings."""
    ms = lot_measurements(session, lot)
    durations = [
        float(d)
        for d in session.scalars(
            select(Recording.n_samples / Recording.sample_rate_hz)
            .join(Bearing, Recording.bearing_id == Bearing.id)
            .where(Bearing.lot_id == lot.id)
            .limit(200)
        )
    ]
    if not ms or not durations:
        return None
    try:
        return fit_noise_model(ms, record_s=statistics.median(durations))
    except ValueError:  # no bearing with 2 repeats at 2 speeds
        return None


def latest_screening(session: Session, code: str) -> Screening:
    """The lot's latest screening (409 if never screened)."""
    lot = get_lot(session, code)
    screening = latest_screening_of(session, lot)
    if screening is None:
        raise Conflict(
            f"lot {code!r} has not been screened yet; POST /api/v1/lots/{code}/screen first"
        )
    return screening


def results(session: Session, code: str) -> dict[str, Any]:
    """The latest screening: the JSON of ``bearing-screen screen --json``."""
    return latest_screening(session, code).result_json


def results_csv(session: Session, code: str) -> str:
    """The latest screening as CSV (``ScreeningResult.to_csv``, as ``bearing-screen screen --csv``)."""
    return latest_screening(session, code).result_csv
