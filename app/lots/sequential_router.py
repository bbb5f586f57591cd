"""Routes of sequential testing: a lot's plan (qa) and the rig's next step per bearing."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request, Response

from app.auth.deps import QAWriter, Reader
from app.core.deps import LotCodePath, SerialPath, SessionDep
from app.core.openapi import AUTH_ERRORS, BODY_ERRORS, Responses, error
from app.jobs.schemas import JobOut
from app.lots import sequential
from app.lots.sequential_schemas import NextStepOut, SequentialPlanIn, SequentialPlanOut
from app.lots.service import get_lot

router = APIRouter(tags=["lots"])

PLAN_ERRORS: Responses = {
    **AUTH_ERRORS,
    404: error("unknown lot"),
    409: error("the lot has no criterion or no design yet; `detail` says how to give it one"),
    422: error(
        "a field is wrong; `detail` names it. Beyond the schema: speeds_rpm must hold the "
        "criterion's two speeds"
    ),
}
NEXT_ERRORS: Responses = {
    **AUTH_ERRORS,
    404: error("unknown lot or bearing"),
    409: error(
        "the lot is on the fixed plan (`detail` says how to opt in), its plan is being "
        "prepared (ask again once its job is done), or its criterion changed since"
    ),
    422: error("a path parameter is wrong; `detail` names it"),
}


@router.get("/lots/{code}/sequential", response_model=SequentialPlanOut, responses=PLAN_ERRORS)
def get_sequential_plan(
    code: LotCodePath, session: SessionDep, principal: Reader
) -> dict[str, Any]:
    """The lot's sequential plan: target rates, the longest plan, whether the rule is ready
    (``status``; ``fixed`` for a lot on the fixed plan)."""
    lot = get_lot(session, code)
    plan = sequential.plan_of(session, lot)
    return (
        {"lot": code, "status": "fixed"}
        if plan is None
        else sequential.plan_out(session, plan, code)
    )


@router.put(
    "/lots/{code}/sequential",
    status_code=202,
    response_model=JobOut,
    responses={**PLAN_ERRORS, **BODY_ERRORS},
)
def put_sequential_plan(
    code: LotCodePath, body: SequentialPlanIn, session: SessionDep, principal: QAWriter
) -> JobOut:
    """Screen the lot sequentially with these target rates (audited): each bearing stops as
    soon as its verdict is sure. 202 with the job that prepares the rule (the model's curve
    family at the set points, the noise model); ``next`` answers once it is done."""
    _, job = sequential.set_plan(
        session, code, false_accept_rate=body.false_accept_rate,
        false_reject_rate=body.false_reject_rate,
        speeds_rpm=None if body.speeds_rpm is None else list(body.speeds_rpm),
        max_repeats=body.max_repeats, remount_allowed=body.remount_allowed,
        thresholds=body.thresholds, actor=principal.actor,
    )  # fmt: skip
    return JobOut.model_validate(job)  # committed by SessionDep; the commit wakes the dispatcher


@router.delete("/lots/{code}/sequential", status_code=204, responses=PLAN_ERRORS)
def delete_sequential_plan(code: LotCodePath, session: SessionDep, principal: QAWriter) -> Response:
    """Back to the fixed plan (audited when the lot had a sequential plan; a lot on the fixed
    plan stays so); the recordings taken stay."""
    sequential.clear_plan(session, code, actor=principal.actor)
    return Response(status_code=204)


@router.get(
    "/lots/{code}/bearings/{serial}/next", response_model=NextStepOut, responses=NEXT_ERRORS
)
def get_next_step(
    code: LotCodePath, serial: SerialPath, request: Request, session: SessionDep,
    principal: Reader,
) -> dict[str, Any]:  # fmt: skip
    """What the rig measures next on this bearing, or its verdict: ask after each recording
    posted (``POST .../recordings`` with the ``speed_rpm`` and ``repeat`` answered here)."""
    data_dir = request.app.state.settings.resolved_data_dir
    return sequential.next_step(session, code, serial, data_dir=data_dir)
