"""``/api/v1`` routes of the reports: the lot report (HTML), the results CSV beside it, and
the calibration job behind the design page's Figs. 8-9. Thin: the builders are in
``app.reports.service``, ``app.reports.table`` and ``app.reports.calibration``."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import HTMLResponse, PlainTextResponse
from pydantic import BaseModel, Field

from app.auth.deps import QAWriter, Reader
from app.core.deps import IdPath, SessionDep
from app.jobs.schemas import JobOut
from app.reports import calibration
from app.reports import service as reports
from app.reports.table import build_results_csv
from app.reports.wording import report_filename

router = APIRouter(prefix="/api/v1", tags=["reports"])

ERRORS: dict[int | str, dict] = {
    401: {"description": "no or bad credentials"},
    403: {"description": "the caller's role may not do this"},
    404: {"description": "no such lot or design"},
    409: {"description": "the lot has not been screened yet"},
}


@router.get("/lots/{code}/report", response_class=HTMLResponse, responses=ERRORS)
def lot_report(code: str, session: SessionDep, principal: Reader) -> HTMLResponse:
    """The lot report: one self-contained HTML file (plotly.js inlined) that opens offline
    and prints on A4."""
    html = reports.lot_report_html(session, code)
    return HTMLResponse(
        html,
        headers={"Content-Disposition": f'attachment; filename="{report_filename(code)}"'},
    )


@router.get("/lots/{code}/report.csv", response_class=PlainTextResponse, responses=ERRORS)
def lot_report_csv(code: str, session: SessionDep, principal: Reader) -> PlainTextResponse:
    """The results beside the report: one row per bearing (R, u_R, verdict, rms per speed)."""
    result, _facts = reports.lot_report_data(session, code)
    return PlainTextResponse(
        build_results_csv(result),
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="{report_filename(code, "csv")}"'},
    )


class CalibrationIn(BaseModel):
    """Which lot's measurements to calibrate the design on."""

    lot: str = Field(description="code of a lot measured at 3 or more speeds")


@router.post(
    "/designs/{design_id}/calibrate", status_code=202, response_model=JobOut, responses=ERRORS
)
def calibrate(
    design_id: IdPath,
    body: CalibrationIn,
    session: SessionDep,
    principal: QAWriter,
) -> JobOut:
    """Calibrate the design's contact stiffness per speed and reference group on a lot
    (a job; the paper's Figs. 8-9 on the design page)."""
    job = calibration.start_calibration_job(session, design_id, body.lot, actor=principal.actor)
    return JobOut.of(job)  # committed by SessionDep before the 202; the commit wakes the dispatcher
