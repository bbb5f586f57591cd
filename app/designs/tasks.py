"""Job bodies of designs: ``simulate``, a speed sweep of the model (queued by
:func:`app.designs.service.start_simulation`), and ``calibrate``, the calibration behind
the design page's Figs. 8-9 (queued by :func:`app.designs.calibration.start_calibration_job`).

Run in a job worker (``app.jobs.tasks.TASKS``). On a Dask worker the batch is split into
one part per thread of the cluster (``app.jobs.cluster.task_executor``); in a local pool
worker it runs in that process. The result is the same either way.

Neither writes rows of its own: the result is the job's outcome, which ``run_job``
writes only while the run's attempt still holds the job (a superseded run writes none).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.core.db import session_scope
from app.designs.calibration import calibration_targets
from app.designs.service import design_objects, get_design
from app.jobs.cluster import task_executor
from app.jobs.tasks import TaskContext
from app.lots.service import get_lot, lot_measurements
from engine import finite_json
from engine.calibrate import calibrate as calibrate_stiffness
from engine.sweep import sweep, sweep_to_json

__all__ = ["calibrate", "simulate"]


def simulate(ctx: TaskContext, payload: dict[str, Any]) -> dict[str, Any]:
    """Job ``simulate``: the sweep's JSON (the same as ``bearing-screen simulate --json``).

    Parameters
    ----------
    ctx
        The job's context (database, progress).
    payload
        ``{"design_id", "speeds_rpm": [rpm, ...], "factors": [...]}``, checked when queued.

    Returns
    -------
    dict
        ``engine.sweep.sweep_to_json`` of the sweep (NaN as null).
    """
    with session_scope(ctx.factory, read_only=True) as session:
        design, params = design_objects(get_design(session, payload["design_id"]))
    with task_executor() as (executor, n_parts):
        result = sweep(
            design,
            params,
            np.asarray(payload["speeds_rpm"], float),
            np.asarray(payload["factors"], float),
            progress=ctx.progress,
            executor=executor,
            n_parts=n_parts,
        )
    out: dict[str, Any] = finite_json(sweep_to_json(result, design, params))
    return out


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
        design, params = design_objects(get_design(session, int(payload["design_id"])))
        # The model's rms is taken in its measurement band: the measured rms are too.
        measurements = lot_measurements(
            session, get_lot(session, payload["lot"]), band_hz=params.band, data_dir=ctx.data_dir
        )
    targets = calibration_targets(measurements)
    nominal = "1" if "1" in targets else None
    with task_executor() as (executor, n_parts):
        result = calibrate_stiffness(
            design,
            params,
            targets,
            nominal_group=nominal,
            progress=ctx.progress,
            executor=executor,
            n_parts=n_parts,
        )
    return {"lot": payload["lot"], "calibration": finite_json(result.to_json())}
