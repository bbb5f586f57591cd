"""Job bodies of designs: ``simulate``, a speed sweep of the model.

Run in a job worker (``app.jobs.tasks.TASKS``); queued by
:func:`app.designs.service.start_simulation`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.core.db import session_scope
from app.designs.service import design_objects, get_design
from app.jobs.tasks import TaskContext
from engine import finite_json
from engine.sweep import sweep, sweep_to_json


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
    result = sweep(
        design,
        params,
        np.asarray(payload["speeds_rpm"], float),
        np.asarray(payload["factors"], float),
        progress=ctx.progress,
    )
    return finite_json(sweep_to_json(result, design, params))
