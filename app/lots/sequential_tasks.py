"""The ``sequential`` job: what a lot's sequential plan needs, prepared once.

Its own module (not ``app.lots.sequential``) because it runs the model through
``app.lots.tasks.lot_family``, and ``app.lots.tasks`` (the screening job) reads a
sequential lot's calls through ``app.lots.sequential``: the job body sits above both.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from sqlalchemy.orm import Session

from app.core.bearing_roles import TO_SCREEN
from app.core.db import session_scope
from app.core.models import Lot
from app.designs.service import get_design
from app.jobs.tasks import TaskContext
from app.lots.sequential import get_plan, rule_of
from app.lots.service import get_lot, lot_criterion, lot_noise_model
from app.lots.tasks import lot_family
from engine.advisor import NoiseModel, Population, calibrate_sequential, noise_model_from_json
from engine.screening import CurveFamily, Measurement
from engine.sequential import SequentialRule

__all__ = ["prepare"]


def _speed_marks(speeds: list[float]) -> list[Measurement]:
    # lot_family reads only the speeds of the measurements it is given.
    return [Measurement("set-point", TO_SCREEN, None, float(s), 1, 1.0) for s in speeds]


def _family_json(family: CurveFamily) -> dict[str, Any]:
    return {
        "factors": family.factors.tolist(),
        "speeds_rpm": family.speeds_rpm.tolist(),
        "log_rms": family.log_rms.tolist(),
        "source": family.source,
        "nominal_factor": family.nominal_factor,
        "under_lubrication_factor": family.under_lubrication_factor,
    }


def _lot_noise(session: Session, lot: Lot) -> dict[str, Any]:
    """The noise model fitted to the lot's recordings, else the advisor's defaults; with
    where it came from."""
    fitted = lot_noise_model(session, lot)
    if fitted is not None:
        return {**fitted.to_json(), "source": f"lot {lot.code}"}
    return {**NoiseModel().to_json(), "source": "defaults"}


CALIBRATION_BEARINGS = 400
"""Simulated bearings of each kind per try of the thresholds' calibration (8 tries; the
engine's default): about 3 s for a plan of 5-6 set points x 2 repeats on a loaded machine."""


def _calibrated(
    family: CurveFamily, noise: dict[str, Any], rule: SequentialRule
) -> tuple[float, float]:
    """(fail_scale, pass_scale) calibrated by simulating the lot as the rule sees it: its
    curve family, noise model and population (``engine.advisor.calibrate_sequential``, one
    fixed seed, so a plan prepared again gets the same scales)."""
    stored = {k: v for k, v in noise.items() if k != "source"}
    population = Population(
        nominal_scatter=rule.nominal_scatter,
        under_factor=family.under_lubrication_factor / family.nominal_factor,
        under_scatter=rule.under_scatter,
    )
    cal = calibrate_sequential(
        family, rule, noise_model_from_json(stored), population,
        n_per_group=CALIBRATION_BEARINGS, seed=0,
    )  # fmt: skip
    return cal.rule.fail_scale, cal.rule.pass_scale


def prepare(ctx: TaskContext, payload: dict[str, Any]) -> dict[str, Any]:
    """Job ``sequential``: the lot's curve family and noise model, stored on its plan, and for
    a plan of calibrated thresholds their scales.

    Parameters
    ----------
    ctx : TaskContext
    payload : dict
        ``{"lot": code}``.

    Returns
    -------
    dict
        ``{"lot", "speeds_rpm", "noise_source"}`` (and ``fail_scale``, ``pass_scale`` when
        calibrated). A plan replaced meanwhile (a newer PUT, its own job) is left to its own
        job.
    """
    code = payload["lot"]
    with session_scope(ctx.factory, read_only=True) as session:
        lot = get_lot(session, code)
        plan = get_plan(session, code)
        design = get_design(session, lot.design_id)  # type: ignore[arg-type]
        design_json = (design.design_json, design.params_json)
        criterion = lot_criterion(lot)
        speeds = sorted(set(plan.speeds_rpm))
        noise = _lot_noise(session, lot)
        calibrate = plan.thresholds == "calibrated"
        rule = rule_of(
            plan, noise_model_from_json({k: v for k, v in noise.items() if k != "source"})
        )
    ctx.progress(0.1)
    family = lot_family(ctx, design_json, _speed_marks(speeds), criterion)
    assert family is not None  # a design is given
    outcome: dict[str, Any] = {"lot": code, "speeds_rpm": speeds, "noise_source": noise["source"]}
    scales: tuple[float | None, float | None] = (None, None)
    if calibrate:
        ctx.progress(0.75)
        scales = _calibrated(family, noise, replace(rule, fail_scale=1.0, pass_scale=1.0))
        outcome.update(fail_scale=scales[0], pass_scale=scales[1])
    with ctx.write(done=outcome) as session:
        plan = get_plan(session, code)
        if plan.job_id == ctx.job_id:
            plan.family_json = _family_json(family)
            plan.noise_json = noise
            plan.fail_scale, plan.pass_scale = scales
    return outcome
