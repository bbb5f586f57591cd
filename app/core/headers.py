"""Security headers on every response (without them there is no CSP and the pages can be framed).

- ``Content-Security-Policy``: scripts, styles, images, fonts and requests from this
  origin only (the pages load plotly.js from ``/vendor/plotly.min.js``, Swagger UI
  from ``/vendor/swagger-ui/``); ``frame-ancestors 'none'``; no plugins; forms post
  here only. Inline ``<script>`` elements run only when they carry this response's
  nonce (``script-src 'nonce-...'``, a fresh random value per request): the code that
  writes the service's own inline scripts (each plotly figure's ``Plotly.newPlot``
  call, Swagger UI's start-up, the self-contained report's plotly.js) asks
  :func:`csp_nonce` for it. A ``<script>`` smuggled into a page through its data does
  not know the nonce and is refused by the browser; inline event handlers
  (``onclick=``) are refused too. Styles allow ``'unsafe-inline'``: plotly.js sets
  element styles as it draws.
- ``X-Frame-Options: DENY`` (older browsers' frame-ancestors),
  ``X-Content-Type-Options: nosniff``, ``Referrer-Policy: same-origin``.
"""

from __future__ import annotations

import secrets
from contextvars import ContextVar

from starlette.types import ASGIApp, Message, Receive, Scope, Send

BASE_POLICY = (
    "default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; "
    "font-src 'self' data:; connect-src 'self'; object-src 'none'; base-uri 'self'; "
    "form-action 'self'; frame-ancestors 'none'"
)
STATIC_HEADERS = [
    (b"x-frame-options", b"DENY"),
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"same-origin"),
]
_NONCE: ContextVar[str] = ContextVar("csp_nonce", default="")


def csp_nonce() -> str:
    """The CSP nonce of the request being answered ("" outside a request, e.g. the CLI's
    ``screen --report``, whose file is opened with no policy at all)."""
    return _NONCE.get()


def with_nonce(html: str) -> str:
    """``html``, written by the service itself, with the request's nonce on its ``<script``
    elements (only those run); unchanged outside a request.

    Parameters
    ----------
    html : str
        A fragment the service made (a plotly figure's div and script, Swagger UI's page),
        never text from a user.
    """
    nonce = csp_nonce()
    return html.replace("<script", f'<script nonce="{nonce}"') if nonce else html


def policy_for(nonce: str) -> str:
    """The CSP of a response whose inline scripts carry ``nonce``."""
    return f"{BASE_POLICY}; script-src 'self' 'nonce-{nonce}'"


class SecurityHeadersMiddleware:
    """Add the headers above, with a fresh nonce per request (set before the app runs, so
    the templates and figures rendered for this request read it from :func:`csp_nonce`)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        nonce = secrets.token_urlsafe(18)
        token = _NONCE.set(nonce)
        csp = (b"content-security-policy", policy_for(nonce).encode())

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = [h for h in message.get("headers", []) if h[0] not in _OURS]
                message = {**message, "headers": [*headers, *STATIC_HEADERS, csp]}
            await send(message)

        try:
            await self.app(scope, receive, send_with_headers)
        finally:
            _NONCE.reset(token)


_OURS = frozenset({b"content-security-policy", *(name for name, _ in STATIC_HEADERS)})
