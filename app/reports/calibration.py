"""The calibration behind the paper's Figs. 8 and 9, as a job: per group and speed, the
stiffness factor whose simulated rms matches the group's measured median rms.

Groups are the lot's reference groups by grease fraction (``"1"`` nominal,
``"0.5"`` ...), as ``engine.screening.group_of`` names them; a lot without
references is calibrated as one group of all its bearings. The numerics are
``engine.calibrate.calibrate``; this module only gathers the medians and
stores the result on the job, where the design page reads it.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.core.errors import Invalid
from app.core.models import Job
from engine import finite_json

KIND = "calibrate"


def start_calibration_job(session: Session, design_id: int, lot_code: str, *, actor: str) -> Job:
    """Queue the calibration of a design on a lot's measurements (422 without enough speeds)."""
    from app.core.models import Bearing, Recording
    from app.designs.service import get_design
    from app.jobs.service import create_job
    from app.lots.service import get_lot

    get_design(session, design_id)
    lot = get_lot(session, lot_code)
    n_speeds = (
        session.scalar(
            select(func.count(func.distinct(Recording.speed_rpm)))
            .join(Bearing)
            .where(Bearing.lot_id == lot.id)
        )
        or 0
    )
    if n_speeds < 3:
        raise Invalid(
            f"lot: lot {lot_code!r} was measured at {n_speeds} speed(s); a calibration needs at "
            "least 3 speeds around the peak"
        )
    return create_job(
        session,
        KIND,
        {"design_id": design_id, "lot": lot_code},
        actor=actor,
        lot_id=lot.id,
        design_id=design_id,
    )


def calibration_targets(measurements: list[Any]) -> dict[str, dict[float, float]]:
    """``{group: {speed_rpm: median rms}}`` of the reference groups (or of all bearings)."""
    from engine.screening import group_medians, group_of

    groups = sorted(
        {group_of(m) for m in measurements if m.role == "reference"}, key=lambda g: -float(g)
    )
    if not groups:
        return {"all bearings": group_medians(measurements)}
    return {
        g: group_medians(measurements, lambda m, g=g: m.role == "reference" and group_of(m) == g)
        for g in groups
    }


def calibrate_task(ctx: Any, payload: dict[str, Any]) -> dict[str, Any]:
    """Job ``calibrate``: ``{"lot", "calibration": CalibrationResult.to_json()}``."""
    from app.core.db import session_scope
    from app.designs.service import get_design
    from app.lots.service import get_lot, lot_measurements
    from engine.calibrate import calibrate
    from engine.design import design_from_json
    from engine.dynamics import params_from_json

    with session_scope(ctx.factory, read_only=True) as session:
        row = get_design(session, int(payload["design_id"]))
        design = design_from_json(row.design_json)  # stored normalised by create_design
        params = params_from_json(row.params_json, design)
        # The model's rms is taken in its measurement band: the measured rms are too.
        measurements = lot_measurements(
            session, get_lot(session, payload["lot"]), band_hz=params.band, data_dir=ctx.data_dir
        )
    targets = calibration_targets(measurements)
    nominal = "1" if "1" in targets else None
    result = calibrate(design, params, targets, nominal_group=nominal, progress=ctx.progress)
    return {"lot": payload["lot"], "calibration": finite_json(result.to_json())}
