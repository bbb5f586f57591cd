"""Sequential testing of a lot: each bearing is measured until its verdict is sure.

A lot opts in with its target error rates and the longest plan a bearing may take
(:func:`set_plan`, ``PUT /lots/{code}/sequential``); the ``sequential`` job
(``app.lots.sequential_tasks.prepare``) readies what the rule needs and does not change while the rig works:
the model's curve family of the lot's design at the plan's set points in the criterion's
band (``app.lots.tasks.lot_family``, the screening's family) and the noise model (fitted
to the lot's own recordings when they allow it, else the advisor's defaults). Then the rig
asks :func:`next_step` (``GET /lots/{code}/bearings/{serial}/next``) after every recording
it posts the usual way: ``engine.sequential.next_step`` on the bearing's recordings so far
says which set point and repeat to measure next, or the verdict and its error probability.

A lot without a plan keeps the fixed plan: nothing here runs for it. A sequential lot's
screening (``POST /lots/{code}/screen``) stores the rule's call for each bearing
(``app.lots.sequential_verdicts``), and the lot page's section (``app/pages/sequential.py``)
reads them from there.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core import audit
from app.core.errors import Conflict, Invalid, NotFound
from app.core.models import Bearing, Job, Lot, Recording, SequentialPlan
from app.jobs.service import enqueue
from app.lots.service import (
    criterion_json,
    get_bearing,
    get_lot,
    lot_criterion,
    lot_measurements,
)
from app.recordings.schemas import check_speed
from engine.advisor import NoiseModel, RigPlan, RigTimes, noise_model_from_json
from engine.screening import Criterion, CurveFamily, Measurement
from engine.sequential import SequentialModel, SequentialRule, Step
from engine.sequential import next_step as rule_step

__all__ = [
    "DEFAULT_REPEATS",
    "MAX_RATE",
    "MAX_REPEATS",
    "MAX_SET_POINTS",
    "MIN_RATE",
    "THRESHOLDS",
    "Prepared",
    "clear_plan",
    "fixed_plan_recordings",
    "fixed_plan_s",
    "get_plan",
    "in_order",
    "measurements_so_far",
    "next_step",
    "plan_of",
    "plan_out",
    "prepared",
    "recordings_in_order",
    "rule_of",
    "rule_step_of",
    "set_plan",
]

MIN_RATE = 0.001
MAX_RATE = 0.2
"""The target false-accept and false-reject rates a lot may ask for: below 0.1 % no plan of
a few recordings can promise it, above 20 % the verdict is hardly worth the rig time."""
THRESHOLDS = ("wald", "calibrated")
"""The stopping thresholds a plan may take: Wald's, A = (1 - beta) / alpha and B = beta /
(1 - alpha), which hold each bearing's own error below the targets wherever it stops; or
their powers A^fail_scale, B^pass_scale calibrated by simulating the lot until its class
rates meet the targets (docs/MODEL.md section 8, "Calibrated thresholds"): fewer recordings,
but a bearing unlike the simulated population (a borderline one) may be called on weaker
evidence, its error probability saying so."""
MAX_SET_POINTS = 16
MAX_REPEATS = 5
"""The longest plan: at most 16 set points, each at most 5 times (mountings)."""
DEFAULT_REPEATS = 2
"""Repeats per set point when neither the body nor the lot's recordings say (the demo's)."""


def plan_of(session: Session, lot: Lot) -> SequentialPlan | None:
    """The lot's sequential plan, or None: the lot is on the fixed plan."""
    return session.scalar(select(SequentialPlan).where(SequentialPlan.lot_id == lot.id))


def _opt_in_hint(code: str) -> str:
    return (
        f'PUT /api/v1/lots/{code}/sequential {{"false_accept_rate": 0.01, '
        '"false_reject_rate": 0.05} (qa) opts it in'
    )


def get_plan(session: Session, code: str) -> SequentialPlan:
    """The lot's sequential plan (404 for an unknown lot, or a lot on the fixed plan)."""
    lot = get_lot(session, code)
    plan = plan_of(session, lot)
    if plan is None:
        raise NotFound(
            f"lot {code!r} is screened on the fixed plan (no sequential plan); "
            + _opt_in_hint(code)
        )
    return plan


def _recorded_plan(session: Session, lot: Lot) -> tuple[list[float], int]:
    """The set points and the most repeats the lot's recordings were taken at (its fixed plan)."""
    rows = session.execute(
        select(Recording.speed_rpm, Recording.repeat)
        .join(Bearing, Recording.bearing_id == Bearing.id)
        .where(Bearing.lot_id == lot.id)
        .distinct()
    ).all()
    speeds = sorted({float(s) for s, _ in rows})
    repeats = max((int(r or 1) for _, r in rows), default=DEFAULT_REPEATS)
    return speeds, repeats


def set_plan(
    session: Session,
    code: str,
    *,
    false_accept_rate: float,
    false_reject_rate: float,
    speeds_rpm: list[float] | None,
    max_repeats: int | None,
    remount_allowed: bool,
    thresholds: str = "wald",
    actor: str,
) -> tuple[SequentialPlan, Job]:
    """Opt a lot in to sequential testing, or change its plan; queue the ``sequential`` job.

    Parameters
    ----------
    session : Session
    code : str
        The lot (404 if unknown). It needs a criterion (the rule judges R at its two speeds)
        and a design (the curve family comes from the model): 409 saying how, else.
    false_accept_rate, false_reject_rate : float
        The targets, in [:data:`MIN_RATE`, :data:`MAX_RATE`] (the schema bounds them).
    speeds_rpm : list of float or None
        The longest plan's set points [rpm]; they must hold the criterion's two speeds.
        None: those the lot's recordings were taken at, with the criterion's.
    max_repeats : int or None
        Recordings per set point at most (None: the most the lot's recordings have, or
        :data:`DEFAULT_REPEATS`).
    remount_allowed : bool
        Whether a bearing may be mounted again for a repeat (one mounting when not).
    thresholds : str
        ``wald`` (Wald's stopping thresholds) or ``calibrated`` (the job calibrates their
        powers by simulating the lot, :data:`THRESHOLDS`).
    actor : str

    Returns
    -------
    (SequentialPlan, Job)
        The stored plan (its family and noise model not ready until the job is done) and
        the job that readies them.
    """
    lot = get_lot(session, code)
    criterion = criterion_json(lot)
    if criterion is None:
        raise Conflict(
            f"lot {code!r} has no criterion yet, and the sequential rule judges R at its two "
            f"speeds; PUT /api/v1/lots/{code}/criterion first"
        )
    if lot.design_id is None:
        raise Conflict(
            f"lot {code!r} has no design, and the sequential rule needs the model's curve "
            f'family; give it one with PATCH /api/v1/lots/{code} {{"design_id": ...}}'
        )
    recorded, recorded_repeats = _recorded_plan(session, lot)
    needed = {float(criterion["reference_speed_rpm"]), float(criterion["fault_speed_rpm"])}
    if speeds_rpm is None:
        speeds = sorted(set(recorded) | needed)
    else:
        for i, speed in enumerate(speeds_rpm):
            check_speed(speed, f"speeds_rpm[{i}]")
        speeds = sorted({float(s) for s in speeds_rpm})
        missing = sorted(needed - set(speeds))
        if missing:
            raise Invalid(
                f"speeds_rpm: lacks {', '.join(f'{s:g}' for s in missing)} rpm, the criterion's "
                "reference and fault speeds (R is judged there); add them"
            )
    if len(speeds) > MAX_SET_POINTS:
        raise Invalid(
            f"speeds_rpm: {len(speeds)} set points, at most {MAX_SET_POINTS}; give speeds_rpm"
        )
    repeats = max_repeats or min(recorded_repeats, MAX_REPEATS)
    plan = plan_of(session, lot)
    if plan is None:
        plan = SequentialPlan(lot_id=lot.id, created_by=actor)
        session.add(plan)
    plan.false_accept_rate = false_accept_rate
    plan.false_reject_rate = false_reject_rate
    plan.speeds_rpm = speeds
    plan.max_repeats = repeats
    plan.remount_allowed = remount_allowed
    plan.criterion_json = criterion
    plan.thresholds = thresholds
    plan.family_json = plan.noise_json = plan.fail_scale = plan.pass_scale = None
    session.flush()
    job = enqueue(session, "sequential", {"lot": code}, actor=actor, lot_id=lot.id)
    plan.job_id = job.id
    audit.record(
        session, actor, "sequential.set", f"lot:{code}",
        false_accept_rate=false_accept_rate, false_reject_rate=false_reject_rate,
        speeds_rpm=speeds, max_repeats=repeats, remount_allowed=remount_allowed,
        thresholds=thresholds, job_id=job.id,
    )  # fmt: skip
    return plan, job


def clear_plan(session: Session, code: str, *, actor: str) -> bool:
    """Back to the fixed plan, audited; False when the lot was on it already (nothing done)."""
    plan = plan_of(session, get_lot(session, code))
    if plan is None:
        return False
    session.delete(plan)
    audit.record(session, actor, "sequential.clear", f"lot:{code}")
    return True


def _status(session: Session, plan: SequentialPlan) -> tuple[str, str | None]:
    """``ready``, ``preparing`` or ``failed`` (with the job's error)."""
    if plan.family_json is not None:
        return "ready", None
    job = session.get(Job, plan.job_id) if plan.job_id is not None else None
    if job is not None and job.status == "failed":
        return "failed", job.error or "the job failed"
    return "preparing", None


def plan_out(session: Session, plan: SequentialPlan, code: str) -> dict[str, Any]:
    """What ``GET /lots/{code}/sequential`` answers (``SequentialPlanOut``)."""
    status, error = _status(session, plan)
    return {
        "lot": code,
        "false_accept_rate": plan.false_accept_rate,
        "false_reject_rate": plan.false_reject_rate,
        "speeds_rpm": list(plan.speeds_rpm),
        "max_repeats": plan.max_repeats,
        "remount_allowed": plan.remount_allowed,
        "thresholds": plan.thresholds,
        "fail_scale": plan.fail_scale,
        "pass_scale": plan.pass_scale,
        "fixed_plan_recordings": fixed_plan_recordings(plan),
        "status": status,
        "error": error,
        "job_id": plan.job_id,
        "noise_source": (plan.noise_json or {}).get("source"),
        "created_by": plan.created_by,
        "created_at": plan.created_at,
        "updated_at": plan.updated_at,
    }


# --- the rule ---------------------------------------------------------------------------


def _family(data: dict[str, Any]) -> CurveFamily:
    return CurveFamily(
        factors=data["factors"], speeds_rpm=data["speeds_rpm"], log_rms=data["log_rms"],
        source=data["source"], nominal_factor=data["nominal_factor"],
        under_lubrication_factor=data["under_lubrication_factor"],
    )  # fmt: skip


@dataclass(frozen=True)
class Prepared:
    """What ``engine.sequential.next_step`` takes for a prepared plan, its tables included."""

    family: CurveFamily
    noise: NoiseModel
    criterion: Criterion
    rule: SequentialRule
    model: SequentialModel


_MODELS: OrderedDict[tuple[int, int | None, str], Prepared] = OrderedDict()
"""The rule's tables of the plans asked about lately in this process, by (plan id, job id,
criterion): computed once per prepared plan, not on every ``next``."""
_MODELS_KEPT = 16
_MODELS_LOCK = threading.Lock()


def rule_of(plan: SequentialPlan, noise: NoiseModel) -> SequentialRule:
    """The plan's rule: its targets and longest plan at the noise model's recording length,
    its thresholds Wald's or, once calibrated, their stored powers."""
    return SequentialRule(
        false_accept_rate=plan.false_accept_rate,
        false_reject_rate=plan.false_reject_rate,
        speeds_rpm=tuple(float(s) for s in plan.speeds_rpm),
        max_repeats=plan.max_repeats,
        max_mounts=plan.max_repeats if plan.remount_allowed else 1,
        record_s=noise.record_s,  # the lot's recording length (the fit's), else 1 s
        fail_scale=plan.fail_scale or 1.0,
        pass_scale=plan.pass_scale or 1.0,
    )


def prepared(session: Session, lot: Lot, plan: SequentialPlan) -> Prepared:
    """The plan's rule on its family, noise model and the lot's criterion (409 while the plan
    is not ready, or when the criterion changed since it was prepared)."""
    status, error = _status(session, plan)
    code = lot.code
    if status == "preparing":
        raise Conflict(
            f"the sequential plan of lot {code!r} is being prepared by job {plan.job_id} (GET "
            f"/api/v1/jobs/{plan.job_id}); ask again once it is done"
        )
    if status == "failed":
        raise Conflict(
            f"the sequential plan of lot {code!r} could not be prepared (job {plan.job_id}: "
            f"{error}); fix that and PUT /api/v1/lots/{code}/sequential again"
        )
    if criterion_json(lot) != plan.criterion_json:
        raise Conflict(
            f"the criterion of lot {code!r} changed since its sequential plan was prepared; PUT "
            f"/api/v1/lots/{code}/sequential again to prepare it for the criterion in force"
        )
    key = (plan.id, plan.job_id, repr(sorted(plan.criterion_json.items())))
    with _MODELS_LOCK:
        if key in _MODELS:
            _MODELS.move_to_end(key)
            return _MODELS[key]
    stored = dict(plan.noise_json or {})
    stored.pop("source", None)
    noise = noise_model_from_json(stored)
    rule = rule_of(plan, noise)
    family, criterion = _family(plan.family_json or {}), lot_criterion(lot)
    try:
        tables = SequentialModel.of(family, noise, criterion, rule)
    except ValueError as exc:  # e.g. a set point the prepared family does not reach
        raise Conflict(
            f"the sequential plan of lot {code!r} cannot be used ({exc}); PUT "
            f"/api/v1/lots/{code}/sequential again"
        ) from None
    model = Prepared(family, noise, criterion, rule, tables)
    with _MODELS_LOCK:
        _MODELS[key] = model
        while len(_MODELS) > _MODELS_KEPT:
            _MODELS.popitem(last=False)
    return model


def rule_step_of(model: Prepared, taken: list[Measurement], code: str, serial: str) -> Step:
    """The rule's step (409 for a recording the plan does not allow: another set point)."""
    try:
        return rule_step(
            model.family, model.noise, model.criterion, model.rule, taken, model=model.model
        )
    except ValueError as exc:
        raise Conflict(
            f"bearing {serial!r} of lot {code!r}: {exc}; the sequential rule weighs only the "
            f"plan's set points (GET /api/v1/lots/{code}/sequential)"
        ) from None


def recordings_in_order(
    session: Session, lot: Lot, serial: str | None = None
) -> list[tuple[str, float, int, int, Any]]:
    """(serial, speed_rpm, repeat, recording id, created_at) of the lot's recordings (of one
    bearing), in the order they were taken: the rule counts a set point change from the last
    one, and the rig time follows the path."""
    rows = session.execute(
        select(Bearing.serial, Recording.speed_rpm, Recording.repeat, Recording.id,
               Recording.created_at)
        .join(Recording, Recording.bearing_id == Bearing.id)
        .where(Bearing.lot_id == lot.id, *([Bearing.serial == serial] if serial else []))
        .order_by(Recording.id)
    ).all()  # fmt: skip
    return [(s, float(v), int(r or 1), int(i), t) for s, v, r, i, t in rows]


def in_order(
    found: list[Measurement], order: list[tuple[str, float, int, int, Any]]
) -> list[Measurement]:
    """``found`` sorted as :func:`recordings_in_order` lists the recordings."""
    index = {(s, v, r): i for i, (s, v, r, _, _) in enumerate(order)}
    return sorted(found, key=lambda m: index.get((m.serial, m.speed_rpm, m.repeat), 0))


def measurements_so_far(
    session: Session, lot: Lot, data_dir: Path, serial: str | None = None
) -> list[Measurement]:
    """The recordings so far (of one bearing, or of the lot), in the criterion's band when
    it has one (from the raw files, as the screening takes them), in the order taken."""
    stored = (criterion_json(lot) or {}).get("band_hz")
    band = (float(stored[0]), float(stored[1])) if stored else None
    found = lot_measurements(session, lot, band_hz=band, data_dir=data_dir, serial=serial)
    return in_order(found, recordings_in_order(session, lot, serial))


def fixed_plan_s(plan: SequentialPlan, model: Prepared | None) -> float:
    """The fixed plan's rig time per bearing [s] (``RigPlan.rig_time_s``: every set point and
    repeat) at the rule's times (its recording length, mounting and set point change; the
    advisor's before the plan is ready)."""
    rule = model.rule if model is not None else None
    rig = RigTimes() if rule is None else RigTimes(rule.mount_s, rule.speed_change_s)
    record_s = 1.0 if rule is None else rule.record_s
    speeds = tuple(float(s) for s in plan.speeds_rpm)
    return RigPlan(speeds, plan.max_repeats, record_s).rig_time_s(rig)


def fixed_plan_recordings(plan: SequentialPlan) -> int:
    """Recordings per bearing on the fixed plan: set points x repeats."""
    return len(plan.speeds_rpm) * plan.max_repeats


def next_step(session: Session, code: str, serial: str, *, data_dir: Path) -> dict[str, Any]:
    """What the rig measures next on a bearing, or its verdict (``NextStepOut``).

    404 for an unknown lot or bearing; 409 when the lot is on the fixed plan (saying how
    to opt in), while its plan is being prepared, or when its criterion changed since.
    """
    lot = get_lot(session, code)
    bearing = get_bearing(session, code, serial)
    plan = plan_of(session, lot)
    if plan is None:
        raise Conflict(
            f"lot {code!r} is screened on the fixed plan, so there is no next step to ask for: "
            f"measure every set point, or {_opt_in_hint(code)}"
        )
    model = prepared(session, lot, plan)
    taken = measurements_so_far(session, lot, data_dir, bearing.serial)
    return _step_json(rule_step_of(model, taken, code, serial), len(taken), plan)


def _step_json(step: Step, taken: int, plan: SequentialPlan) -> dict[str, Any]:
    return {
        "action": step.action,
        "speed_rpm": step.speed_rpm,
        "repeat": step.repeat,
        "remount": step.remount,
        "verdict": step.verdict,
        "error_probability": step.error_probability,
        "likelihood_ratio": step.likelihood_ratio,
        "recordings_taken": taken,
        "fixed_plan_recordings": fixed_plan_recordings(plan),
    }
