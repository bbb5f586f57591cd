"""Every request body bounded before it is read (unbounded, 600 MB of JSON grew the server 1.7 GB).

FastAPI reads a JSON or form body whole, and before the route's dependencies check
the token. This ASGI middleware stands in front of that:

- a body-bearing request to ``/api/`` with no credentials at all (no
  ``Authorization`` header, no session cookie) is a 401 before one byte is read;
- every other body, except the upload routes that stream to disk after their
  token is checked (``UPLOAD_PATHS``, bounded by ``BEARING_SCREEN_MAX_UPLOAD_MB``),
  is bounded by ``BEARING_SCREEN_MAX_JSON_KB``: a larger ``Content-Length`` is a 413
  at once, and a body sent without one (chunked) is counted as it arrives and
  stopped with a 413 at the limit, so at most one chunk past it is ever held;
- a body that stalls (no bytes for ``BEARING_SCREEN_BODY_IDLE_S``) is a 408, uploads
  included.

:func:`uvicorn_options` are the server's own bounds (``bearing-screen serve``):
HTTP/1.1 by httptools with a 16 KiB limit on a request
line and headers, idle keep-alive connections closed after 5 s, and what uvicorn cannot
do by :mod:`app.core.connections`' guarded protocols: a request head within
``BEARING_SCREEN_HEADER_TIMEOUT_S``, connection shares per client and in all
(``BEARING_SCREEN_MAX_CONNECTIONS_PER_CLIENT``, ``BEARING_SCREEN_MAX_CONNECTIONS``: the
oldest idle connection makes room), and past the limit a JSON 503 with ``Retry-After``
(``/healthz`` is answered whatever the load).
"""

from __future__ import annotations

import asyncio
import re
from typing import Any

from fastapi import HTTPException
from fastapi.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.core.openapi import API_PREFIX

UPLOAD_PATHS = re.compile(
    rf"^{API_PREFIX}/(lots/[^/]+/bearings/[^/]+/recordings|lots/[^/]+/uploads|designs/[^/]+/impact)/?$"
)
"""The routes that stream their body to a temp file after authentication."""
SESSION_COOKIE = "bearing_screen_session"
"""``app.auth.deps.SESSION_COOKIE`` (not imported: core does not depend on auth; a test checks)."""
BODY_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})


def too_large(limit_bytes: int, received: str) -> str:
    """The 413's sentence: what came, the limit, the setting that changes it."""
    return (
        f"the body is {received}, over the limit of {limit_bytes / 1000:g} kB for JSON and form "
        "bodies (BEARING_SCREEN_MAX_JSON_KB); send a smaller body (recordings and lot zips go "
        "to their upload routes, which take up to BEARING_SCREEN_MAX_UPLOAD_MB)"
    )


def _header(scope: Scope, name: bytes) -> str | None:
    headers: list[tuple[bytes, bytes]] = scope.get("headers", [])  # ASGI: (name, value) pairs
    for key, value in headers:
        if key == name:
            return value.decode("latin-1")
    return None


def _has_credentials(scope: Scope) -> bool:
    if _header(scope, b"authorization"):
        return True
    cookie = _header(scope, b"cookie") or ""
    return f"{SESSION_COOKIE}=" in cookie


def _declares_body(scope: Scope) -> bool:
    length = _header(scope, b"content-length")
    if length is not None:
        return length.strip() not in ("", "0")
    return _header(scope, b"transfer-encoding") is not None


class BodyLimitMiddleware:
    """Bound request bodies before they are read (see the module docstring).

    Parameters
    ----------
    app
        The ASGI app inside.
    max_json_bytes
        The limit of bodies that are not uploads [bytes].
    idle_s
        Longest wait for the next piece of a body [s] (408 past it).
    """

    def __init__(self, app: ASGIApp, max_json_bytes: int, idle_s: float = 30.0) -> None:
        self.app = app
        self.limit = max_json_bytes
        self.idle_s = idle_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] not in BODY_METHODS:
            await self.app(scope, receive, send)
            return
        path = scope["path"]
        if path.startswith("/api/") and _declares_body(scope) and not _has_credentials(scope):
            await _refuse(scope, receive, send, 401, _UNAUTHENTICATED)
            return
        receive = self._timed(receive)
        if UPLOAD_PATHS.match(path):
            await self.app(scope, receive, send)
            return
        length = _header(scope, b"content-length")
        if length is not None and length.strip().isdigit() and int(length) > self.limit:
            await _refuse(scope, receive, send, 413, too_large(self.limit, f"{int(length)} bytes"))
            return
        await self.app(scope, self._counting(receive), send)

    def _timed(self, receive: Receive) -> Receive:
        complete = False  # after the body's last piece, receive() waits for a disconnect

        async def timed() -> Message:
            nonlocal complete
            if complete:
                return await receive()
            try:
                # A timeout, not wait_for: no task made for each piece of a body.
                async with asyncio.timeout(self.idle_s):
                    message = await receive()
            except TimeoutError:
                raise HTTPException(
                    408,
                    f"the body stalled: no bytes for {self.idle_s:g} s "
                    "(BEARING_SCREEN_BODY_IDLE_S); send it again",
                ) from None
            complete = message["type"] != "http.request" or not message.get("more_body", False)
            return message

        return timed

    def _counting(self, receive: Receive) -> Receive:
        received = 0

        async def counted() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.limit:
                    # Raised inside the route's body reading: FastAPI re-raises an
                    # HTTPException, and the app's handler answers it.
                    raise HTTPException(413, too_large(self.limit, "larger than that"))
            return message

        return counted


_UNAUTHENTICATED = (
    "not authenticated: send 'Authorization: Bearer <token>' (create a token with "
    "`bearing-screen token create --role rig --name NAME`) or log in at /login; "
    "the body was not read"
)


async def _refuse(scope: Scope, receive: Receive, send: Send, status: int, detail: str) -> None:
    headers = {"Connection": "close"}  # the unread body is not drained: end the connection
    if status == 401:
        headers["WWW-Authenticate"] = "Bearer"
    await JSONResponse({"detail": detail}, status_code=status, headers=headers)(
        scope, receive, send
    )


def uvicorn_options(settings: Any) -> dict[str, Any]:
    """The keyword arguments ``uvicorn.run`` gets for the server's own bounds (see above).

    Parameters
    ----------
    settings
        ``app.core.settings.Settings`` (``max_connections``, ``keep_alive_s``,
        ``trusted_proxies``, ``header_timeout_s``, ``max_connections_per_client``).
    """
    # The client's address keys the login throttle and the audit trail: X-Forwarded-For is
    # believed only from the proxies named (uvicorn alone believes any on 127.0.0.1, so a
    # local client could pose as any address), and behind a proxy it must be, or every
    # login would count against the proxy's one address.
    proxies = settings.trusted_proxies.strip()
    from app.core import connections  # lazy: uvicorn, only for a server

    connections.configure(settings)  # this process's; each of --workers N reads its own
    return {
        # httptools (C) with deadlines, shares and a head limit; GuardedH11Protocol is the same
        # on h11, and the h11 option its head limit.
        "http": "app.core.connections:GuardedHttpToolsProtocol",
        "h11_max_incomplete_event_size": connections.MAX_HEAD_BYTES,
        "timeout_keep_alive": settings.keep_alive_s,
        "limit_concurrency": None,  # counted by the protocol: idle sockets lock nobody out
        "timeout_graceful_shutdown": 10,
        "proxy_headers": bool(proxies),
        **({"forwarded_allow_ips": proxies} if proxies else {}),
    }
