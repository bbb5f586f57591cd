"""Job bodies of the reports: ``calibrate``, the calibration behind the design page's
Figs. 8-9 (queued by :func:`app.reports.calibration.start_calibration_job`).

Run in a job worker (``app.jobs.tasks.TASKS``).
"""

from __future__ import annotations

from typing import Any

from app.core.db import session_scope
from app.designs.service import get_design
from app.jobs.tasks import TaskContext
from app.lots.service import get_lot, lot_measurements
from app.reports.calibration import calibration_targets
from engine import finite_json
from engine.calibrate import calibrate as calibrate_stiffness
from engine.design import design_from_json
from engine.dynamics import params_from_json

__all__ = ["calibrate"]


def calibrate(ctx: TaskContext, payload: dict[str, Any]) -> dict[str, Any]:
    """Job ``calibrate``: the design's stiffness factor per group and speed, on a lot.

    Parameters
    ----------
    ctx : TaskContext
        The worker's context (database, data directory, progress).
    payload : dict
        ``{"design_id", "lot"}``.

    Returns
    -------
    dict
        ``{"lot", "calibration": CalibrationResult.to_json()}`` (NaN as None).
    """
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
    result = calibrate_stiffness(
        design, params, targets, nominal_group=nominal, progress=ctx.progress
    )
    return {"lot": payload["lot"], "calibration": finite_json(result.to_json())}
