"""Routes of lots, bearings, criterion, screening and results (docs/ARCHITECTURE.md's REST contract)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request, Response
from fastapi.responses import JSONResponse

from app.auth.deps import QAWriter, Reader, RigWriter
from app.core.deps import LotCodePath, SerialPath, SessionDep
from app.core.negotiation import CSV_CONTENT, CSVResponse, wants_csv
from app.core.openapi import AUTH_ERRORS, BODY_ERRORS, Responses, error
from app.jobs.schemas import JobOut
from app.lots import reads, service
from app.lots.references import require_reference_right
from app.lots.schemas import (
    EDITABLE,
    BearingCreate,
    BearingOut,
    BearingResultOut,
    BearingResultsPage,
    CriterionIn,
    LotCreate,
    LotOut,
    LotUpdate,
)
from app.lots.sequential_verdicts import check_screenable
from app.reports.bearing_table import (
    DEFAULT_PAGE_SIZE,
    MAX_PAGE_SIZE,
    MAX_QUERY_CHARS,
    MIN_PAGE_SIZE,
    SORT_COLUMNS,
    table_query,
)
from app.reports.wording import VERDICT_ORDER

router = APIRouter(tags=["lots"])

ERRORS: Responses = {
    **AUTH_ERRORS,
    404: error("unknown lot, bearing or design"),
    409: error("duplicate, or a state that forbids it"),
    422: error(
        "a field is wrong; `detail` names it. Beyond the schema: a criterion is both speeds "
        "(two different ones) or a source, not both; a lot change changes something"
    ),
}
WRITE_ERRORS: Responses = {**ERRORS, **BODY_ERRORS}
"""The errors of the routes with a JSON body."""


@router.post("/lots", status_code=201, response_model=LotOut, responses=WRITE_ERRORS)
def create_lot(body: LotCreate, session: SessionDep, principal: QAWriter) -> LotOut:
    """A new lot."""
    lot = service.create_lot(
        session,
        code=body.code,
        design_id=body.design_id,
        notes=body.notes,
        supplier=body.supplier,
        batch=body.batch,
        date_code=body.date_code,
        actor=principal.actor,
    )
    return service.lot_out(session, lot)


@router.get("/lots", response_model=list[LotOut], responses=ERRORS)
def list_lots(session: SessionDep, principal: Reader) -> list[LotOut]:
    """Every lot, newest first."""
    return service.list_lots(session)


@router.get("/lots/{code}", response_model=LotOut, responses=ERRORS)
def get_lot(code: LotCodePath, session: SessionDep, principal: Reader) -> LotOut:
    """One lot: criterion, counts, latest summary."""
    return service.lot_out(session, service.get_lot(session, code))


@router.patch("/lots/{code}", response_model=LotOut, responses=WRITE_ERRORS)
def update_lot(
    code: LotCodePath, body: LotUpdate, session: SessionDep, principal: QAWriter
) -> LotOut:
    """Change the lot's design, notes, supplier, batch or date code (the fields sent; the
    others are kept; audited with the old and new values).

    ``{"design_id": N}`` gives a lot made without a design the one ``{"source": "model"}``
    needs (``null`` removes it). While a criterion from the model is in force the design
    cannot change (409: it was derived with the old design) unless ``"clear_criterion":
    true`` clears it, to be derived again; a criterion by hand or from the references stays.
    """
    changes = body.model_dump(include=body.model_fields_set & set(EDITABLE))
    lot = service.update_lot(
        session, code, changes, clear_criterion=body.clear_criterion, actor=principal.actor
    )
    return service.lot_out(session, lot)


@router.post(
    "/lots/{code}/bearings", status_code=201, response_model=BearingOut, responses=WRITE_ERRORS
)
def create_bearing(
    code: LotCodePath, body: BearingCreate, session: SessionDep, principal: RigWriter
) -> BearingOut:
    """A bearing in an existing lot (a reference bearing only with a qa or admin token)."""
    require_reference_right(principal.role, body.role)
    bearing = service.create_bearing(
        session,
        code=code,
        serial=body.serial,
        bearing_role=body.role,
        grease_fraction=body.grease_fraction,
        actor=principal.actor,
    )
    return service.bearing_out(session, bearing, code)


@router.get("/lots/{code}/bearings/{serial}", response_model=BearingOut, responses=ERRORS)
def get_bearing(
    code: LotCodePath, serial: SerialPath, session: SessionDep, principal: Reader
) -> BearingOut:
    """A bearing, its recordings (with features) and its latest result."""
    return service.bearing_out(session, service.get_bearing(session, code, serial), code)


@router.put(
    "/lots/{code}/criterion",
    response_model=LotOut | JobOut,
    responses={**WRITE_ERRORS, 202: {"model": JobOut, "description": "derivation started (a job)"}},
)
def put_criterion(
    code: LotCodePath,
    body: CriterionIn,
    response: Response,
    session: SessionDep,
    principal: QAWriter,
) -> LotOut | JobOut:
    """Set the criterion by hand (200, the lot), or derive it from references or the model (202, a job)."""
    if body.source is not None:
        job = service.start_criterion_job(
            session, code, source=body.source, threshold=body.threshold, actor=principal.actor
        )
        response.status_code = (
            202  # committed by SessionDep before it goes out; the commit wakes the dispatcher
        )
        return JobOut.model_validate(job)
    # CriterionIn refuses a manual criterion without both speeds.
    assert body.reference_speed_rpm is not None and body.fault_speed_rpm is not None
    lot = service.set_criterion(
        session,
        code,
        reference_speed_rpm=body.reference_speed_rpm,
        fault_speed_rpm=body.fault_speed_rpm,
        threshold=body.threshold or 1.0,
        source="manual",
        details=None,
        actor=principal.actor,
    )
    return service.lot_out(session, lot)


@router.post("/lots/{code}/screen", status_code=202, response_model=JobOut, responses=ERRORS)
def screen_lot(code: LotCodePath, session: SessionDep, principal: QAWriter) -> JobOut:
    """Screen the lot with its criterion (a job; poll GET /jobs/{id}). A lot screened
    sequentially gets the sequential rule's call for each bearing to screen (409 while its
    plan is not ready)."""
    check_screenable(session, service.get_lot(session, code))
    job = service.start_screen_job(session, code, actor=principal.actor)
    # committed by SessionDep before the 202; the commit wakes the dispatcher
    return JobOut.model_validate(job)


@router.get(
    "/lots/{code}/results",
    responses={
        **ERRORS,
        200: {
            "description": "the JSON of `bearing-screen screen --json`, or CSV with Accept: text/csv",
            "content": {"application/json": {"schema": {"type": "object"}}, **CSV_CONTENT},
        },
    },
)
def get_results(
    code: LotCodePath, request: Request, session: SessionDep, principal: Reader
) -> Response:
    """The latest screening's verdicts: JSON (``criterion``, ``bearings``, ``summary``) or CSV."""
    if wants_csv(request.headers.get("accept", "")):
        return CSVResponse(
            service.results_csv(session, code),
            headers={"Content-Disposition": f'attachment; filename="{code}-results.csv"'},
        )
    return JSONResponse(service.results(session, code))


MAX_PAGE = 100_000
"""Pages beyond any lot's (a million bearings at the smallest page size)."""
VERDICT_PATTERN = f"^({'|'.join(VERDICT_ORDER)})$"
SORT_PATTERN = f"^({'|'.join(SORT_COLUMNS)})$"


@router.get(
    "/lots/{code}/results/bearings",
    response_model=BearingResultsPage,
    responses={
        **AUTH_ERRORS,
        404: error("unknown lot"),
        409: error("the lot has not been screened yet"),
        422: error("a parameter is out of its bounds, or the page is past the last"),
    },
)
def list_result_bearings(
    code: LotCodePath,
    session: SessionDep,
    principal: Reader,
    q: Annotated[str, Query(max_length=MAX_QUERY_CHARS, description="part of a serial")] = "",
    verdict: Annotated[str | None, Query(pattern=VERDICT_PATTERN)] = None,
    sort: Annotated[str | None, Query(pattern=SORT_PATTERN, description="a column")] = None,
    order: Literal["asc", "desc"] = "asc",
    page: Annotated[int, Query(ge=1, le=MAX_PAGE)] = 1,
    size: Annotated[int, Query(ge=MIN_PAGE_SIZE, le=MAX_PAGE_SIZE)] = DEFAULT_PAGE_SIZE,
) -> BearingResultsPage:
    """The latest screening's bearings a page at a time, as the lot page's table: ``q``
    searches serials, ``verdict`` filters, ``sort``/``order`` sort the whole lot (blanks
    last), then ``page`` of ``size``."""
    lot = service.get_lot(session, code)
    answer = reads.results_page(session, lot, table_query(q, verdict, sort, order, page, size))
    bearings = [
        BearingResultOut(
            **{k: v for k, v in row.items() if k not in ("rms_ref", "rms_fault")},
            rms_ref_m_s2=row["rms_ref"],
            rms_fault_m_s2=row["rms_fault"],
        )
        for row in answer["bearings"]
    ]
    return BearingResultsPage(**{**answer, "bearings": bearings})
