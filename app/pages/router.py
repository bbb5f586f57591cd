"""The dashboard: server-rendered pages at docs/ARCHITECTURE.md's paths, and plotly.js from the plotly package.

Thin: who is asking (a browser session; else a redirect to /login), what to
show (``app.pages.service``, ``app.pages.bearing``, ``app.pages.design``), and a
Jinja2 template (autoescaped). Pages only read; their buttons and forms call the
REST API with the session's CSRF token (``X-CSRF-Token``), so every write has one
path, one check, one audit.
"""

from __future__ import annotations

from collections.abc import Callable, Coroutine
from typing import Annotated, Any
from urllib.parse import quote

from fastapi import APIRouter, Depends, HTTPException, Query, Request
from fastapi.responses import (
    FileResponse,
    HTMLResponse,
    RedirectResponse,
    Response,
)
from fastapi.routing import APIRoute
from fastapi.templating import Jinja2Templates

from app.auth import roles
from app.auth.deps import get_current_user
from app.auth.service import Principal
from app.core.deps import MAX_ID, IdPath, SessionDep
from app.core.errors import ServiceError
from app.core.resources import plotly_js_path, templates_dir
from app.pages import bearing, design, service
from app.pages.quality import lot_quality
from app.pages.schemas import JobRecordingOut
from app.pages.sequential import lot_sequential
from app.recordings.formats import MAX_SPEED_RPM
from app.reports import service as reports
from app.reports.bearing_table import MAX_QUERY_CHARS, table_query
from app.reports.templating import page_environment

templates = Jinja2Templates(env=page_environment(templates_dir("app.pages")))


async def optional_user(request: Request) -> Principal | None:
    """The logged-in user, or None when the request carries no valid credentials."""
    try:
        return await get_current_user(request)
    except HTTPException as exc:
        if exc.status_code == 401:
            return None
        raise


OptionalUser = Annotated[Principal | None, Depends(optional_user)]


class LoginRequired(Exception):
    """A page was asked for without a session: :class:`PageRoute` answers with the login."""


def page_user(user: OptionalUser) -> Principal:
    """The logged-in user of a page (:class:`LoginRequired` when there is none)."""
    if user is None:
        raise LoginRequired
    return user


PageUser = Annotated[Principal, Depends(page_user)]
"""A page's user: without one, the page answers with :func:`login_redirect` (its route is a
:class:`PageRoute`)."""


def login_redirect(request: Request) -> RedirectResponse:
    """303 to ``/login``, whose ``next`` brings the browser back to this page."""
    target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
    return RedirectResponse(f"/login?next={quote(target, safe='')}", status_code=303)


class PageRoute(APIRoute):
    """A page's route: :class:`LoginRequired`, raised by :data:`PageUser`, becomes
    :func:`login_redirect` (the page routers use it as their ``route_class``)."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()

        async def handle(request: Request) -> Response:
            try:
                return await handler(request)
            except LoginRequired:
                return login_redirect(request)

        return handle


router = APIRouter(include_in_schema=False, route_class=PageRoute)


def render(
    request: Request, user: Principal, name: str, context: dict[str, Any], status_code: int = 200
) -> HTMLResponse:
    """``name`` rendered with ``context`` and what every page's frame needs: the user, what
    they may do, the CSRF token of their session."""
    context = {
        **context,
        "user": user,
        "can_write": roles.may_write(user.role),
        "can_upload": roles.may_record(user.role),
        "can_decide": roles.may_decide_disposition(user.role),
        "can_override": roles.may_override_disposition(user.role),
        "csrf_token": user.csrf_token or "",
    }
    return templates.TemplateResponse(request, name, context, status_code=status_code)


def _error(request: Request, user: Principal, exc: ServiceError) -> HTMLResponse:
    return render(
        request,
        user,
        "error.html",
        {"title": "Not available", "message": exc.detail},
        status_code=exc.status_code,
    )


@router.get("/", response_class=HTMLResponse)
def home() -> RedirectResponse:
    """The dashboard starts at the lots."""
    return RedirectResponse("/lots", status_code=303)


@router.get("/lots", response_class=HTMLResponse)
def lots_page(
    request: Request,
    session: SessionDep,
    user: PageUser,
    q: Annotated[str | None, Query(max_length=100)] = None,
) -> Response:
    """Every lot, newest first; ``q`` filters by code, design or notes."""
    return render(
        request,
        user,
        "lots.html",
        {
            "lots": service.lots_overview(session, q),
            "q": q or "",
            "designs": service.designs_overview(session),
        },
    )


@router.get("/lots/{code}", response_class=HTMLResponse)
def lot_page(
    code: str,
    request: Request,
    session: SessionDep,
    user: PageUser,
    q: Annotated[str | None, Query(max_length=MAX_QUERY_CHARS)] = None,
    verdict: Annotated[str | None, Query(max_length=20)] = None,
    sort: Annotated[str | None, Query(max_length=40)] = None,
    order: Annotated[str | None, Query(max_length=4)] = None,
    page: int | None = None,  # bounds checked by table_query: a 422 page that names them
    size: int | None = None,
    seq_page: int | None = None,  # the sequential section's page (bounds: lot_sequential)
) -> Response:
    """A lot: criterion and provenance, the figures, the per-bearing table (one page of it:
    ``q`` searches serials, ``verdict`` filters, ``sort``/``order`` sort the whole lot,
    ``page``/``size`` choose the page), actions; a lot screened sequentially, its section
    (``seq_page`` its page)."""
    try:
        table = table_query(q, verdict, sort, order, page, size)
        view = service.lot_page(session, code, table)
        view["quality"] = lot_quality(session, code, request.app.state.settings)
        view["sequential"] = lot_sequential(
            session, code, request.app.state.settings.resolved_data_dir, seq_page,
            request.query_params,
        )  # fmt: skip
    except ServiceError as exc:
        return _error(request, user, exc)
    return render(request, user, "lot.html", view)


@router.get("/lots/{code}/results.csv")
def lot_csv(code: str, request: Request, session: SessionDep, user: PageUser) -> Response:
    """The report CSV (as ``GET /api/v1/lots/{code}/report.csv``), as a plain link can fetch it."""
    try:
        return reports.report_csv_response(session, code)
    except ServiceError as exc:
        return _error(request, user, exc)


@router.get("/lots/{code}/jobs/{job_id}/recordings", response_model=list[JobRecordingOut])
def job_recordings(
    code: str,
    job_id: IdPath,
    request: Request,
    session: SessionDep,
    user: OptionalUser,
) -> list[JobRecordingOut]:
    """JSON for the upload page: the recordings an ingest job stored."""
    if user is None:
        raise HTTPException(status_code=401, detail="log in at /login")
    return service.job_recordings(session, code, job_id)


@router.get("/lots/{code}/bearings/{serial}", response_class=HTMLResponse)
def bearing_page(
    code: str,
    serial: str,
    request: Request,
    session: SessionDep,
    user: PageUser,
    recording: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
) -> Response:
    """A bearing: its recordings, rms against speed, spectra of the chosen recording."""
    try:
        view = bearing.bearing_page(
            session, request.app.state.settings.resolved_data_dir, code, serial, recording
        )
    except ServiceError as exc:
        return _error(request, user, exc)
    return render(request, user, "bearing.html", view)


@router.get("/upload", response_class=HTMLResponse)
def upload_page(
    request: Request,
    session: SessionDep,
    user: PageUser,
    lot: Annotated[str | None, Query(max_length=100)] = None,
) -> Response:
    """Drop a lot zip or recordings; follow the upload and the ingest job."""
    return render(request, user, "upload.html", service.upload_page(session, lot))


@router.get("/designs/{design_id}", response_class=HTMLResponse)
def design_page(
    design_id: IdPath,
    request: Request,
    session: SessionDep,
    user: PageUser,
    speed: Annotated[float | None, Query(gt=0, le=MAX_SPEED_RPM)] = None,
) -> Response:
    """A design: geometry, k_b, frequencies, simulated sweep, impact test, calibration."""
    try:
        view = design.design_page(session, design_id, speed)
    except ServiceError as exc:
        return _error(request, user, exc)
    return render(request, user, "design.html", view)


@router.get("/vendor/plotly.min.js")
def plotly_js() -> FileResponse:
    """plotly.js as shipped inside the plotly package (no CDN: factory networks are offline)."""
    return FileResponse(
        plotly_js_path(),
        media_type="text/javascript",
        headers={"Cache-Control": "public, max-age=86400"},
    )


@router.get("/favicon.ico")
def favicon() -> Response:
    """No icon (browsers ask for one on every page, the login page included)."""
    return Response(status_code=204)
