"""``OPTIONS`` answered with every method of a path, and a complete ``Allow`` on a 405.

Starlette's router stops at the first route whose path matches, so its 405 names only
that route's methods (``OPTIONS /api/v1/lots`` would answer 405 with ``Allow: GET``
although ``POST`` exists too). Here the methods of every route of the
path are collected.
"""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.responses import Response
from starlette.routing import Match, Mount
from starlette.types import ASGIApp, Receive, Scope, Send

METHODS = ("DELETE", "GET", "HEAD", "PATCH", "POST", "PUT")
"""The methods the routes may serve (each is tried against the router)."""


def allowed_methods(app: FastAPI, scope: Scope) -> list[str]:
    """Every method some route serves at the request's path (and OPTIONS), sorted;
    empty when no route has that path.

    Each method is matched against the top-level routes (FastAPI's included routers
    match for their own routes), so no router internals are read. A mount (the static
    files) serves GET and HEAD.
    """
    methods: set[str] = set()
    for route in app.router.routes:
        if isinstance(route, Mount):
            if route.matches({**scope, "type": "http"})[0] != Match.NONE:
                methods |= {"GET", "HEAD"}
            continue
        for method in METHODS:
            if route.matches({**scope, "type": "http", "method": method})[0] == Match.FULL:
                methods.add(method)
    return sorted(methods | {"OPTIONS"}) if methods else []


class OptionsMiddleware:
    """Answer ``OPTIONS`` on a known path: 204 with ``Allow`` (no CORS: same origin only)."""

    def __init__(self, app: ASGIApp, fastapi_app: FastAPI) -> None:
        self.app = app
        self.fastapi_app = fastapi_app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope["method"] == "OPTIONS":
            methods = allowed_methods(self.fastapi_app, scope)
            if methods:
                await Response(status_code=204, headers={"Allow": ", ".join(methods)})(
                    scope, receive, send
                )
                return
        await self.app(scope, receive, send)
