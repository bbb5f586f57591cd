"""Job bodies of lots: ``criterion`` (derive a criterion, put it in force) and ``screen``.

Run in a job worker (``app.jobs.tasks.TASKS``); queued by
:func:`app.lots.service.start_criterion_job` and
:func:`app.lots.service.start_screen_job`. The verdicts are ``engine.screening``'s on
the lot's measured rms (:func:`app.lots.service.lot_measurements`), so they equal
the offline ``bearing-screen screen`` on the same files; a lot screened sequentially has
its bearings to screen called by the sequential rule instead
(:mod:`app.lots.sequential_verdicts`).
"""

from __future__ import annotations

import json
import threading
from collections import OrderedDict
from typing import Any, cast

from sqlalchemy import insert, select
from sqlalchemy.orm import Session

from app.core import audit
from app.core.db import session_scope
from app.core.models import Bearing, Job, Lot, Result, Screening
from app.designs.model import model_from_json
from app.designs.service import design_objects, get_design
from app.jobs.cluster import task_executor
from app.jobs.tasks import TaskContext
from app.lots import reads
from app.lots.sequential_verdicts import sequential_calls
from app.lots.service import get_lot, lot_criterion, lot_measurements, set_criterion
from app.reports.table import lot_view_data
from engine import finite_json, screening
from engine.screening import (
    UNDER_LUBRICATION_FACTOR,
    Criterion,
    CurveFamily,
    Measurement,
    ScreeningResult,
    family_from_model,
)

_FAMILIES: OrderedDict[tuple[Any, ...], CurveFamily] = OrderedDict()
"""The model's curve families of the designs screened lately in this worker process, by
(design JSON, params JSON, speeds, band): one batched sweep per design serves all its lots."""
_FAMILIES_KEPT = 8
_FAMILIES_LOCK = threading.Lock()  # job threads of one worker process share the cache


def criterion(ctx: TaskContext, payload: dict[str, Any]) -> dict[str, Any]:
    """Job ``criterion``: derive s_ref and s_fault from the references or the model.

    Parameters
    ----------
    ctx
        The job's context (database, data dir, progress, actor).
    payload
        ``{"lot": code, "source": "references" | "model", "threshold": float | None}``.

    Returns
    -------
    dict
        ``{"lot", "criterion"}``: the criterion now in force (as ``screen --json``).
    """
    code, source = payload["lot"], payload["source"]
    problems: list[dict[str, Any]] = []
    with session_scope(ctx.factory, read_only=True) as session:
        lot = get_lot(session, code)
        threshold = payload.get("threshold") or lot.threshold or 1.0
        band = None
        if source == "model":
            design, params = design_objects(get_design(session, lot.design_id))  # type: ignore[arg-type]
            band = params.band  # the model's rms is taken in it: the measured rms too
        measurements = lot_measurements(
            session, lot, band_hz=band, data_dir=ctx.data_dir, problems=problems
        )
    if problems and not measurements:
        raise ValueError(
            f"no recording of lot {code!r} can be measured in the model's band: {problems[0]['message']}"
        )
    if source == "references":
        derived = screening.criterion_from_references(measurements, threshold=threshold)
    else:
        with task_executor() as (executor, n_parts):  # on a Dask worker: the cluster
            derived = screening.criterion_from_model(
                measurements, design, params, threshold=threshold, progress=ctx.progress,
                executor=executor, n_parts=n_parts,
            )  # fmt: skip
    details = finite_json(derived.to_json())
    outcome = {"lot": code, "criterion": details}
    # The criterion and the job's outcome in one transaction of this attempt only.
    with ctx.write(done=outcome) as session:
        set_criterion(
            session,
            code,
            reference_speed_rpm=float(details["reference_speed_rpm"]),
            fault_speed_rpm=float(details["fault_speed_rpm"]),
            threshold=float(details.get("threshold", threshold)),
            source=source,
            details=details,
            actor=ctx.actor,
        )
    return outcome


def ingest_problems(session: Session, lot: Lot) -> list[dict[str, Any]]:
    """Recordings refused by the lot's zip ingests (file, row, column, message), once each."""
    seen: dict[tuple[Any, ...], dict[str, Any]] = {}
    jobs = session.scalars(
        select(Job)
        .where(Job.lot_id == lot.id, Job.kind == "ingest_zip", Job.status == "done")
        .order_by(Job.id)
    )
    for job in jobs:
        for e in (job.result_json or {}).get("errors", []):
            problem = {k: e.get(k) for k in ("file", "row", "column", "message")}
            seen.setdefault(tuple(problem.values()), problem)
    return list(seen.values())


def _screening_input(
    ctx: TaskContext, code: str
) -> tuple[
    Criterion, list[Measurement], dict[str, int], list[dict[str, Any]], tuple[Any, ...] | None
]:
    """The criterion, the measurements (plain, or in the criterion's band as offline), the
    bearing ids by serial, the problems (refused at ingest, or not measurable in the band) and
    the lot's design as (design JSON, params JSON) or None; progress 0.2 once read, then a
    ValueError if nothing can be screened."""
    band_problems: list[dict[str, Any]] = []
    with session_scope(ctx.factory, read_only=True) as session:
        lot = get_lot(session, code)
        in_force = lot_criterion(lot)
        measurements = lot_measurements(
            session, lot, band_hz=in_force.band_hz, data_dir=ctx.data_dir, problems=band_problems
        )
        bearing_ids = dict(
            session.execute(
                select(Bearing.serial, Bearing.id).where(Bearing.lot_id == lot.id)
            ).all()
        )
        problems = ingest_problems(session, lot) + band_problems
        design = None
        if lot.design_id is not None:
            row = get_design(session, lot.design_id)
            design = (row.design_json, row.params_json)
    ctx.progress(0.2)
    if not measurements and band_problems:
        raise ValueError(
            f"no recording of lot {code!r} can be measured in the criterion's band: "
            f"{band_problems[0]['message']}"
        )
    if not measurements:
        raise ValueError(f"lot {code!r} has no recordings yet; post recordings or a lot zip first")
    return in_force, measurements, bearing_ids, problems, design


def _under_factor(criterion: Criterion) -> float:
    """The under-lubrication factor the criterion was derived with (model), else the default."""
    value = criterion.details.get("under_lubrication_factor") if criterion.details else None
    return float(value) if value else UNDER_LUBRICATION_FACTOR


def lot_family(
    ctx: TaskContext,
    design: tuple[Any, ...] | None,
    measurements: list[Measurement],
    criterion: Criterion,
) -> CurveFamily | None:
    """The model's curve family for the lot's design at its speeds, in the criterion's band
    (docs/MODEL.md section 7), from this process's cache or one batched sweep (progress
    0.2-0.7); None without a design (the engine then uses the references' curves)."""
    if design is None:
        return None
    speeds = tuple(sorted({round(float(m.speed_rpm), 6) for m in measurements}))
    band = None if criterion.band_hz is None else (criterion.band_hz[0], criterion.band_hz[1])
    under = _under_factor(criterion)
    key = (json.dumps(design, sort_keys=True), speeds, band, under)
    with _FAMILIES_LOCK:
        if key in _FAMILIES:
            _FAMILIES.move_to_end(key)
            return _FAMILIES[key]
    design_obj, params = model_from_json(*design)
    with task_executor() as (executor, n_parts):  # on a Dask worker: the cluster
        family = family_from_model(
            design_obj,
            params,
            speeds,
            band_hz=band,
            under_lubrication_factor=under,
            progress=lambda f: ctx.progress(0.2 + 0.5 * f),
            executor=executor,
            n_parts=n_parts,
        )
    with _FAMILIES_LOCK:
        _FAMILIES[key] = family
        while len(_FAMILIES) > _FAMILIES_KEPT:
            _FAMILIES.popitem(last=False)
    return family


def _store_screening(
    session: Session,
    ctx: TaskContext,
    code: str,
    result: dict[str, Any],
    outcome: ScreeningResult,
    bearing_ids: dict[str, int],
    counted: dict[str, Any] | None = None,
    view: dict[str, Any] | None = None,
    sequential: dict[str, Any] | None = None,
) -> None:
    """The lot's latest screening (with ``counted``, the lot's recordings as
    :func:`app.lots.reads.counted_recordings` counted them, ``view``, what the lot page
    shows of it: :func:`app.reports.table.lot_view_data`, and ``sequential``, a sequential
    lot's calls as columns), one Result row per known bearing, and the audit entry, in
    ``session`` (the job's
    :meth:`~app.jobs.tasks.TaskContext.write`)."""
    lot = get_lot(session, code)
    row = Screening(
        lot_id=lot.id,
        job_id=ctx.job_id,
        criterion_json=result.get("criterion", {}),
        summary_json=result.get("summary", {}),
        result_json=result,
        result_csv=outcome.to_csv(),
        recordings_json=counted,
        view_json=view,
        sequential_json=sequential,
        created_by=ctx.actor,
    )
    session.add(row)
    session.flush()
    verdicts = [
        {
            "screening_id": row.id,
            "bearing_id": bearing_ids[b["serial"]],
            "ratio": b.get("ratio"),
            "verdict": b.get("verdict") or "incomplete",
        }
        for b in result.get("bearings", [])
        if b["serial"] in bearing_ids
    ]
    if verdicts:  # one statement for the lot's rows, not an ORM object each
        session.execute(insert(Result), verdicts)
    lot.status = "screened"
    audit.record(
        session,
        ctx.actor,
        "lot.screen",
        f"lot:{code}",
        job_id=ctx.job_id,
        summary=result.get("summary", {}),
    )


def unmeasured_bearings(
    ctx: TaskContext, code: str, measurements: list[Measurement]
) -> list[tuple[str, str, float | None]]:
    """(serial, role, grease_fraction) of the lot's bearings without a usable recording,
    so the screening lists them as incomplete ("no recordings") and counts them."""
    measured = {m.serial for m in measurements}
    with session_scope(ctx.factory, read_only=True) as session:
        lot = get_lot(session, code)
        rows = session.execute(
            select(Bearing.serial, Bearing.role, Bearing.grease_fraction)
            .where(Bearing.lot_id == lot.id)
            .order_by(Bearing.id)
        ).all()
    return [(serial, role, grease) for serial, role, grease in rows if serial not in measured]


def screen(ctx: TaskContext, payload: dict[str, Any]) -> dict[str, Any]:
    """Job ``screen``: verdicts for every bearing, stored as the lot's latest screening.

    Parameters
    ----------
    ctx
        The job's context (database, data dir, progress, actor).
    payload
        ``{"lot": code}``.

    Returns
    -------
    dict
        ``{"lot", "summary", "results"}``: the summary and where the verdicts are.
    """
    code = payload["lot"]
    in_force, measurements, bearing_ids, problems, design = _screening_input(ctx, code)
    family = lot_family(ctx, design, measurements, in_force)
    outcome = screening.screen(
        measurements,
        in_force,
        family=family,
        under_lubrication_factor=_under_factor(in_force),
        unmeasured=unmeasured_bearings(ctx, code, measurements),
    )
    # A lot screened sequentially: its bearings to screen called by the rule (None: the
    # fixed plan's screening, as it is).
    with session_scope(ctx.factory, read_only=True) as session:
        calls = sequential_calls(session, get_lot(session, code), measurements)
    if calls is not None:
        outcome = calls.screened(outcome)
    result = cast(dict[str, Any], outcome.to_json())  # JSON-safe: its parts were made so
    if calls is not None:
        calls.annotate(result)
    # As `bearing-screen screen --json`: the recordings that could not be used.
    result["summary"] = {**result["summary"], "problems": problems}
    ctx.progress(0.8)
    done = {
        "lot": code,
        "summary": result.get("summary", {}),
        "results": f"/api/v1/lots/{code}/results",
    }
    # Made before the write, not holding the database's write lock for the scans.
    view = lot_view_data(result)
    with session_scope(ctx.factory, read_only=True) as session:
        counted = reads.counted_recordings(session, get_lot(session, code))
    # The screening and the job's outcome in one transaction, made only while this attempt
    # holds the job: a superseded run (its lease expired, the job claimed again) adds none.
    with ctx.write(done=done) as session:
        _store_screening(
            session, ctx, code, result, outcome, bearing_ids, counted, view,
            None if calls is None else calls.columns(),
        )  # fmt: skip
    return done
