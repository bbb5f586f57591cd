"""Every route x every role: 401 without a token, 403 with the wrong role, through otherwise."""

from __future__ import annotations

import io
import itertools
import zipfile
from collections.abc import Callable

import numpy as np
import pytest
from sqlalchemy import select

from app.core.db import session_scope
from app.core.models import AuditEntry
from tests.servers import Service

READ = ("viewer", "rig", "qa", "admin")
RIG = ("rig", "qa", "admin")
QA = ("qa", "admin")
ADMIN = ("admin",)
F32 = {"Content-Type": "application/octet-stream"}
_counter = itertools.count()


def _zip() -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("manifest.csv", "serial,speed_rpm,file,sample_rate_hz\nZ1,3815,a.f32,10000\n")
        zf.writestr("a.f32", np.random.default_rng(1).normal(size=512).astype("<f4").tobytes())
    return buf.getvalue()


def _samples(seed: int) -> bytes:
    return np.random.default_rng(seed).normal(size=1024).astype("<f4").tobytes()


def _tap() -> bytes:
    t = np.arange(8192) / 20_000.0
    x = np.exp(-2 * np.pi * 546 * 0.02 * t) * np.sin(2 * np.pi * 546 * t)
    return x.astype("<f4").tobytes()


# (method, route path template, concrete path, kwargs factory, roles allowed)
ROUTES = [
    ("GET", "/api/v1/auth/me", "/api/v1/auth/me", lambda: {}, READ),
    (
        "POST",
        "/api/v1/tokens",
        "/api/v1/tokens",
        lambda: {"json": {"name": "t", "role": "viewer"}},
        ADMIN,
    ),
    ("GET", "/api/v1/tokens", "/api/v1/tokens", lambda: {}, ADMIN),
    ("DELETE", "/api/v1/tokens/{token_id}", "/api/v1/tokens/999999", lambda: {}, ADMIN),
    (
        "POST",
        "/api/v1/users",
        "/api/v1/users",
        lambda: {
            "json": {"name": f"u{next(_counter)}", "role": "viewer", "password": "longenough"}
        },
        ADMIN,
    ),
    ("GET", "/api/v1/users", "/api/v1/users", lambda: {}, ADMIN),
    (
        "POST",
        "/api/v1/lots",
        "/api/v1/lots",
        lambda: {"json": {"code": f"NEW-{next(_counter)}"}},
        QA,
    ),
    ("GET", "/api/v1/lots", "/api/v1/lots", lambda: {}, READ),
    ("GET", "/api/v1/lots/{code}", "/api/v1/lots/M1", lambda: {}, READ),
    (
        "PATCH",
        "/api/v1/lots/{code}",
        "/api/v1/lots/M1",
        lambda: {"json": {"notes": f"n{next(_counter)}"}},
        QA,
    ),
    (
        "POST",
        "/api/v1/lots/{code}/bearings",
        "/api/v1/lots/M1/bearings",
        lambda: {"json": {"serial": f"S{next(_counter)}"}},
        RIG,
    ),
    (
        "GET",
        "/api/v1/lots/{code}/bearings/{serial}",
        "/api/v1/lots/M1/bearings/B1",
        lambda: {},
        READ,
    ),
    (
        "PUT",
        "/api/v1/lots/{code}/criterion",
        "/api/v1/lots/M1/criterion",
        lambda: {"json": {"reference_speed_rpm": 3815, "fault_speed_rpm": 3960}},
        QA,
    ),
    ("POST", "/api/v1/lots/{code}/screen", "/api/v1/lots/M1/screen", lambda: {}, QA),
    ("GET", "/api/v1/lots/{code}/results", "/api/v1/lots/M1/results", lambda: {}, READ),
    (
        "GET",
        "/api/v1/lots/{code}/results/bearings",
        "/api/v1/lots/M1/results/bearings?verdict=fail&sort=ratio&order=desc&size=10",
        lambda: {},
        READ,
    ),
    (
        "POST",
        "/api/v1/lots/{code}/bearings/{serial}/recordings",
        "/api/v1/lots/M1/bearings/B1/recordings?speed_rpm=3815&sample_rate_hz=10000",
        lambda: {"content": _samples(next(_counter) + 100), "headers": F32},
        RIG,
    ),
    (
        "POST",
        "/api/v1/lots/{code}/uploads",
        "/api/v1/lots/M1/uploads",
        lambda: {"content": _zip(), "headers": {"Content-Type": "application/zip"}},
        RIG,
    ),
    ("GET", "/api/v1/recordings/{recording_id}", "/api/v1/recordings/1", lambda: {}, READ),
    ("GET", "/api/v1/recordings/{recording_id}/raw", "/api/v1/recordings/1/raw", lambda: {}, READ),
    ("POST", "/api/v1/designs", "/api/v1/designs", lambda: {"json": {"name": "d"}}, QA),
    ("GET", "/api/v1/designs/{design_id}", "/api/v1/designs/1", lambda: {}, READ),
    (
        "POST",
        "/api/v1/designs/{design_id}/simulate",
        "/api/v1/designs/1/simulate",
        lambda: {"json": {"speeds": [3800.0], "factors": [1.0]}},
        QA,
    ),
    (
        "POST",
        "/api/v1/designs/{design_id}/impact",
        "/api/v1/designs/1/impact?sample_rate_hz=20000&mass_g=10",
        lambda: {"content": _tap(), "headers": F32},
        QA,
    ),
    ("GET", "/api/v1/jobs/{job_id}", "/api/v1/jobs/1", lambda: {}, READ),
    ("GET", "/metrics", "/metrics", lambda: {}, ("viewer", "qa", "admin")),
    # The reports' routes (app/reports/router.py).
    ("GET", "/api/v1/lots/{code}/report", "/api/v1/lots/M1/report", lambda: {}, READ),
    ("GET", "/api/v1/lots/{code}/report.csv", "/api/v1/lots/M1/report.csv", lambda: {}, READ),
    (
        "POST",
        "/api/v1/designs/{design_id}/calibrate",
        "/api/v1/designs/1/calibrate",
        lambda: {"json": {"lot": "M1"}},
        QA,
    ),
    # The trends and the period report (app/trends/router.py, app/reports/period_router.py).
    ("GET", "/api/v1/trends", "/api/v1/trends?design_id=1", lambda: {}, READ),
    ("GET", "/api/v1/trends.csv", "/api/v1/trends.csv", lambda: {}, READ),
    ("GET", "/api/v1/reports/period", "/api/v1/reports/period", lambda: {}, READ),
    # The lot disposition's routes (app/quality/router.py).
    ("GET", "/api/v1/lots/{code}/plan", "/api/v1/lots/M1/plan", lambda: {}, READ),
    ("PUT", "/api/v1/lots/{code}/plan", "/api/v1/lots/M1/plan", lambda: {"json": {}}, QA),
    ("GET", "/api/v1/lots/{code}/disposition", "/api/v1/lots/M1/disposition", lambda: {}, READ),
    ("PUT", "/api/v1/lots/{code}/disposition", "/api/v1/lots/M1/disposition", lambda: {}, QA),
    (
        "POST",
        "/api/v1/lots/{code}/disposition/override",
        "/api/v1/lots/M1/disposition/override",
        lambda: {"json": {"decision": "accept", "reason": "role matrix"}},
        ADMIN,
    ),
    # The ISO 2859-1 switching state of the lot's stream, and its events (clause 9).
    ("GET", "/api/v1/lots/{code}/switching", "/api/v1/lots/M1/switching", lambda: {}, READ),
    (
        "POST",
        "/api/v1/lots/{code}/switching/normal",
        "/api/v1/lots/M1/switching/normal",
        lambda: {"json": {"kind": "other_conditions", "note": "role matrix"}},
        QA,
    ),
    (
        "POST",
        "/api/v1/lots/{code}/switching/resume",
        "/api/v1/lots/M1/switching/resume",
        lambda: {"json": {"corrective_action": "role matrix"}},
        ADMIN,
    ),
    # The control charts' baseline (app/trends).
    ("GET", "/api/v1/trends/baseline", "/api/v1/trends/baseline?design_id=1", lambda: {}, READ),
    (
        "PUT",
        "/api/v1/trends/baseline",
        "/api/v1/trends/baseline",
        lambda: {"json": {"design_id": 1, "lots": ["M1", "M2"], "reason": "role matrix"}},
        QA,
    ),
    ("DELETE", "/api/v1/trends/baseline", "/api/v1/trends/baseline?design_id=1", lambda: {}, QA),
    # Sequential testing (app/lots/sequential_router.py): the lot's plan, the rig's next step.
    ("GET", "/api/v1/lots/{code}/sequential", "/api/v1/lots/M1/sequential", lambda: {}, READ),
    (
        "PUT",
        "/api/v1/lots/{code}/sequential",
        "/api/v1/lots/M1/sequential",
        lambda: {"json": {"false_accept_rate": 0.01, "false_reject_rate": 0.05}},
        QA,
    ),
    ("DELETE", "/api/v1/lots/{code}/sequential", "/api/v1/lots/M1/sequential", lambda: {}, QA),
    (
        "GET",
        "/api/v1/lots/{code}/bearings/{serial}/next",
        "/api/v1/lots/M1/bearings/B1/next",
        lambda: {},
        READ,
    ),
]
PUBLIC = {("GET", "/healthz")}


@pytest.fixture(scope="module")
def prepared(service: Service) -> Service:
    """A lot M1 with a bearing B1, a recording, a design and a job to address."""
    c, qa = service.client, service.headers["qa"]
    assert c.post("/api/v1/designs", json={"name": "d"}, headers=qa).status_code == 201
    assert c.post("/api/v1/lots", json={"code": "M1"}, headers=qa).status_code == 201
    assert c.post("/api/v1/lots/M1/bearings", json={"serial": "B1"}, headers=qa).status_code == 201
    r = c.post(
        "/api/v1/lots/M1/bearings/B1/recordings?speed_rpm=3815&sample_rate_hz=10000",
        content=_samples(0),
        headers=qa | F32,
    )
    assert r.status_code == 201 and r.json()["id"] == 1
    return service


def test_matrix_covers_every_route(service: Service) -> None:
    """A new API route cannot be added without deciding who may call it (the OpenAPI
    schema lists every route of every router, whoever wrote it)."""
    declared = {(m, p) for m, p, *_ in ROUTES}
    documented = {
        (method.upper(), path)
        for path, ops in service.app.openapi()["paths"].items()
        for method in ops
    }
    assert len(documented) > 20
    assert not documented - PUBLIC - declared, (
        f"not in the matrix: {sorted(documented - PUBLIC - declared)}"
    )
    assert not declared - documented, (
        f"in the matrix but not served: {sorted(declared - documented)}"
    )


@pytest.mark.parametrize(
    "method,template,path,kwargs,allowed", ROUTES, ids=[f"{r[0]} {r[1]}" for r in ROUTES]
)
def test_route_role_matrix(
    prepared: Service,
    method: str,
    template: str,
    path: str,
    kwargs: Callable[[], dict],
    allowed: tuple[str, ...],
) -> None:
    c = prepared.client
    r = c.request(method, path, **kwargs())
    assert r.status_code == 401, f"no token: {r.status_code} {r.text}"
    assert "detail" in r.json()
    for role in ("viewer", "rig", "qa", "admin"):
        args = kwargs()
        headers = {**args.pop("headers", {}), **prepared.headers[role]}
        before = prepared.snapshot()
        r = c.request(method, path, headers=headers, **args)
        if role in allowed:
            assert r.status_code not in (401, 403), f"{role}: {r.status_code} {r.text}"
            assert r.status_code < 500, r.text
        else:
            assert r.status_code == 403, f"{role}: {r.status_code} {r.text}"
            assert role in r.json()["detail"]
            assert prepared.snapshot() == before  # refused: nothing written


def test_healthz_needs_no_token(service: Service) -> None:
    r = service.client.get("/healthz")
    assert r.status_code == 200 and r.json() == {"status": "ok"}


def test_every_write_is_audited(prepared: Service) -> None:
    with session_scope(prepared.factory, read_only=True) as s:
        rows = s.execute(select(AuditEntry.actor, AuditEntry.action, AuditEntry.target)).all()
    actions = {a for _, a, _ in rows}
    assert {
        "lot.create",
        "bearing.create",
        "recording.create",
        "design.create",
        "token.create",
        "user.create",
    } <= actions
    assert ("token:test-qa", "lot.create", "lot:M1") in rows


def test_openapi_documents_401_and_403_on_every_guarded_route(service: Service) -> None:
    """/openapi.json describes every error a route can answer, for the clients that read it:
    every route but /healthz needs credentials and may refuse a role."""
    missing = [
        f"{method.upper()} {path}: {sorted({'401', '403'} - set(op.get('responses', {})))}"
        for path, ops in service.app.openapi()["paths"].items()
        for method, op in ops.items()
        if (method.upper(), path) not in PUBLIC
        and not {"401", "403"} <= set(op.get("responses", {}))
    ]
    assert not missing, missing


def test_unknown_route_and_wrong_method_say_where_to_look(service: Service) -> None:
    c, qa = service.client, service.headers["qa"]
    r = c.get("/api/v1/lot", headers=qa)
    assert (
        r.status_code == 404
        and "GET /api/v1/lot" in r.json()["detail"]
        and "/docs" in r.json()["detail"]
    )
    r = c.get("/api/v1/lots/M1/screen", headers=qa)
    assert r.status_code == 405 and r.headers["allow"] == "OPTIONS, POST"  # every method
    assert "use POST" in r.json()["detail"] and "/api/v1/lots/M1/screen" in r.json()["detail"]
    # The guards' own HTTP errors keep their words and headers.
    r = c.get("/api/v1/lots")
    assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
    assert r.json()["detail"].startswith("not authenticated")
