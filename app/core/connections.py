"""Connections with deadlines and shares: what uvicorn's HTTP protocols do not bound.

uvicorn closes an idle keep-alive connection after ``timeout_keep_alive``, but a
connection that never completes its request head (a slowloris, or one that sends
nothing) is held for as long as the client likes; and its ``limit_concurrency`` counts
*connections*, so 150 idle sockets at a limit of 150 turn every request, ``/healthz``
included, into its ``text/plain`` 503. :class:`GuardedHttpToolsProtocol` (uvicorn's
httptools protocol; ``bearing-screen serve`` names it: :func:`app.core.limits.uvicorn_options`)
and :class:`GuardedH11Protocol` (uvicorn's pure-Python h11 one, the same bounds) add:

- a head deadline: a request head (request line and headers) must arrive within
  ``BEARING_SCREEN_HEADER_TIMEOUT_S`` of the connection's opening or of the previous
  answer, else the connection is closed (a 408 in JSON first when part of a head came);
- a head size: a request head over :data:`MAX_HEAD_BYTES` is a 400 and the connection
  closed (h11 bounds its buffer itself; httptools does not, so it is counted here);
- shares: one client address holds at most ``BEARING_SCREEN_MAX_CONNECTIONS_PER_CLIENT``
  connections and all clients ``BEARING_SCREEN_MAX_CONNECTIONS``; past either, the
  oldest *idle* connection (no request in flight: waiting for a head, or kept alive) of
  that client, or of anyone for the total, is closed to make room, so idle sockets can
  never lock out a request (only one that has waited a second: a burst's connections
  have not had the time to send their heads). When none may go, the new connection's
  request is answered 503 in JSON with ``Retry-After`` if it comes within 2 s, and
  the connection closed (a ``/healthz`` on it is still answered);
- requests in flight past ``BEARING_SCREEN_MAX_CONNECTIONS`` answered 503 in JSON with
  ``Retry-After`` (uvicorn's own limit is switched off), except ``/healthz``, which
  has its own threads and connection and is how a load balancer sees the service.

httptools is the default because it is C: for a 1 MB upload uvicorn's h11 protocol
spends about 0.5 ms more of the event loop's CPU (docs/PERFORMANCE.md, uploads).
A reverse proxy in front still does this better (docs/DEPLOY.md): these bounds are
what the service keeps when it is exposed without one.
"""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import dataclass
from typing import Any

from uvicorn.protocols.http.h11_impl import H11Protocol
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol  # uvicorn[standard]

from app.core.capacity import RETRY_AFTER_S

HEALTH_PATHS = frozenset({"/healthz", "/api/v1/healthz"})
"""Answered whatever the number of requests in flight."""
EVICTABLE_AFTER_S = 1.0
"""A connection waiting this long for its request head may be closed to make room (a
younger one is a client that has not had the time to send it yet) [s]."""
MAX_HEAD_BYTES = 16 * 1024
"""The longest request head (request line and headers) taken [bytes]; h11's
``max_incomplete_event_size`` of the same value (app.core.limits.uvicorn_options)."""
REFUSED_HEAD_S = 2.0
"""The head deadline of a connection over the limit: its request, if it comes at once, is
answered 503; else the connection is closed [s]."""


@dataclass(frozen=True)
class ConnectionLimits:
    """The bounds of :class:`GuardedH11Protocol` (from the settings)."""

    header_timeout_s: float = 10.0
    per_client: int = 100
    total: int = 1000


_LIMITS: list[ConnectionLimits] = []  # the configured bounds (a list: set once per process)


def configure(settings: Any) -> None:
    """Take the bounds from ``settings`` (``app.core.settings.Settings``: ``header_timeout_s``,
    ``max_connections_per_client``, ``max_connections``) for this process's connections."""
    _LIMITS[:] = [
        ConnectionLimits(
            header_timeout_s=settings.header_timeout_s,
            per_client=settings.max_connections_per_client,
            total=settings.max_connections,
        )
    ]


def _limits() -> ConnectionLimits:
    if not _LIMITS:  # a process of `serve --workers N`: from the same environment
        from app.core.settings import get_settings  # lazy: only when not configured

        configure(get_settings())
    return _LIMITS[0]


def json_answer(status: int, detail: str, *, close: bool = True) -> bytes:
    """A whole HTTP/1.1 response with ``{"detail": ...}`` and ``Retry-After``, as bytes
    (for a connection whose request head is not complete: h11 sends nothing then)."""
    body = json.dumps({"detail": detail}).encode()
    reason = {408: "Request Timeout", 503: "Service Unavailable"}.get(status, "Error")
    head = (
        f"HTTP/1.1 {status} {reason}\r\ncontent-type: application/json\r\n"
        f"content-length: {len(body)}\r\nretry-after: {RETRY_AFTER_S}\r\n"
        + ("connection: close\r\n" if close else "")
        + "\r\n"
    )
    return head.encode("latin-1") + body


def _refusal_app(detail: str) -> Any:
    async def refuse(scope: Any, receive: Any, send: Any) -> None:
        body = json.dumps({"detail": detail}).encode()
        headers = [
            (b"content-type", b"application/json"),
            (b"content-length", str(len(body)).encode()),
            (b"retry-after", str(RETRY_AFTER_S).encode()),
            (b"connection", b"close"),
        ]
        await send({"type": "http.response.start", "status": 503, "headers": headers})
        await send({"type": "http.response.body", "body": body})

    return refuse


class _Guard:
    """The deadline, the shares and the refusals, for either of uvicorn's protocols (the
    module docstring); mixed in before the protocol class, whose methods it extends."""

    # Set by the protocol classes (uvicorn's), named here for the type checker.
    app: Any
    loop: asyncio.AbstractEventLoop
    transport: asyncio.Transport
    cycle: Any
    client: tuple[str, int] | None
    connections: set[Any]
    tasks: set[Any]

    def _guard_init(self) -> None:
        self.limits = _limits()
        self._served_app = self.app
        self.app = self._guarded_app
        self._refusal: str | None = None  # why this connection's requests are refused
        self._head_timer: asyncio.TimerHandle | None = None
        self._head_bytes = 0  # bytes received while waiting for a head
        self._last_cycle: object = None
        self.waiting_since = time.monotonic()  # for a request head, since then

    # --- the head deadline ----------------------------------------------------------
    def _arm(self, within_s: float | None = None) -> None:
        self._disarm()
        self._head_bytes = 0
        self.waiting_since = time.monotonic()
        limit = self.limits.header_timeout_s if within_s is None else within_s
        self._head_timer = self.loop.call_later(limit, self._head_late)

    def _disarm(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def _head_late(self) -> None:
        self._head_timer = None
        if self.transport.is_closing() or self.busy:
            return
        if self._head_bytes:  # part of a head came: say why the connection ends
            self.transport.write(
                json_answer(
                    408,
                    f"the request head did not arrive within {self.limits.header_timeout_s:g} s "
                    "(BEARING_SCREEN_HEADER_TIMEOUT_S); send it again",
                )
            )
        self.transport.close()

    @property
    def busy(self) -> bool:
        """A request is in flight on this connection (its head came, its answer is not done)."""
        return self.cycle is not None and not self.cycle.response_complete

    @property
    def client_host(self) -> str:
        """The peer's address (the proxy's, behind one)."""
        return self.client[0] if self.client else ""

    # --- uvicorn's protocol interface -----------------------------------------------
    def connection_made(self, transport: Any) -> None:  # an asyncio.Transport
        super().connection_made(transport)  # type: ignore[misc]
        self._arm()
        self._make_room()

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        super().connection_lost(exc)  # type: ignore[misc]

    def _count_head_bytes(self, data: bytes) -> None:
        if self._head_timer is not None:
            self._head_bytes += len(data)

    def _head_came(self) -> None:
        if self.cycle is not self._last_cycle:  # a head came: a request is in flight
            self._last_cycle = self.cycle
            self._disarm()

    def on_response_complete(self) -> None:
        super().on_response_complete()  # type: ignore[misc]
        if not self.transport.is_closing() and not self.busy:
            self._arm()  # the next head's deadline (kept-alive connections)

    # --- shares -----------------------------------------------------------------------
    def _make_room(self) -> None:
        others = [c for c in list(self.connections) if c is not self]
        guarded = [c for c in others if isinstance(c, _Guard)]
        mine = [c for c in guarded if c.client_host == self.client_host]
        if len(mine) + 1 > self.limits.per_client and not self._close_oldest_idle(mine):
            self._refuse(
                f"this address holds {len(mine)} connections with requests in flight, the most "
                f"one client may (BEARING_SCREEN_MAX_CONNECTIONS_PER_CLIENT="
                f"{self.limits.per_client}); retry in {RETRY_AFTER_S} s"
            )
            return
        if len(others) + 1 > self.limits.total and not self._close_oldest_idle(guarded):
            self._refuse(
                f"the service holds {len(others)} connections with requests in flight, its limit "
                f"(BEARING_SCREEN_MAX_CONNECTIONS={self.limits.total}); retry in {RETRY_AFTER_S} s"
            )
            return

    def _close_oldest_idle(self, candidates: list[_Guard]) -> bool:
        """Close the connection that has waited longest for a request head, if one has
        waited :data:`EVICTABLE_AFTER_S`; whether one was closed."""
        now = time.monotonic()
        idle = [
            c
            for c in candidates
            if not c.busy
            and not c.transport.is_closing()
            and now - c.waiting_since >= EVICTABLE_AFTER_S
        ]
        if not idle:
            return False
        oldest = min(idle, key=lambda c: c.waiting_since)
        oldest.transport.close()
        oldest.connections.discard(oldest)  # counted out now; connection_lost follows
        return True

    def _refuse(self, detail: str) -> None:
        self._refusal = detail
        self._arm(within_s=min(REFUSED_HEAD_S, self.limits.header_timeout_s))

    async def _guarded_app(self, scope: Any, receive: Any, send: Any) -> None:
        if scope.get("type") != "http" or scope.get("path") in HEALTH_PATHS:
            await self._served_app(scope, receive, send)
            return
        in_flight = len(self.tasks)  # this request's task is among them
        if self._refusal is None and in_flight > self.limits.total:
            self._refusal = (
                f"the service has {in_flight - 1} requests in flight, its limit "
                f"(BEARING_SCREEN_MAX_CONNECTIONS={self.limits.total}); retry in {RETRY_AFTER_S} s"
            )
        if self._refusal is not None:
            await _refusal_app(self._refusal)(scope, receive, send)
            return
        await self._served_app(scope, receive, send)


class GuardedH11Protocol(_Guard, H11Protocol):
    """uvicorn's h11 protocol with a head deadline and connection shares (module docstring);
    h11 bounds the head's size itself (``h11_max_incomplete_event_size``)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._guard_init()

    def data_received(self, data: bytes) -> None:
        self._count_head_bytes(data)
        super().data_received(data)

    def handle_events(self) -> None:
        super().handle_events()
        self._head_came()


class _HeadTooLarge(Exception):
    """A request head over :data:`MAX_HEAD_BYTES` (raised in a parser callback)."""


class GuardedHttpToolsProtocol(_Guard, HttpToolsProtocol):
    """uvicorn's httptools protocol with a head deadline, connection shares and the
    head's size bounded (module docstring).

    httptools keeps an unfinished header line in memory however long it grows, so
    the bytes of a head still unfinished at the end of a received chunk are counted
    (the chunk less what the parser took in it as a body or a complete head), and a
    complete head's request line and headers are summed in the parser's callbacks.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._guard_init()
        self._in_head = False  # a head's first byte came, its end not yet
        self._head_partial = 0  # bytes of the unfinished head in earlier chunks
        self._head_fields = 0  # the request line's and headers' bytes so far
        self._chunk_taken = 0  # bytes of this chunk that were a body or a whole head

    def data_received(self, data: bytes) -> None:
        self._count_head_bytes(data)
        self._chunk_taken = 0
        super().data_received(data)
        if self._in_head and self.parser is not None and not self.transport.is_closing():
            self._head_partial += max(0, len(data) - self._chunk_taken)
            if self._head_partial > MAX_HEAD_BYTES:
                self.send_400_response("Request head too large.")

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._in_head = True
        self._head_partial = self._head_fields = 0

    def on_url(self, url: bytes) -> None:
        self._head_fields += len(url) + 16  # the method, the version, the CRLF
        super().on_url(url)

    def on_header(self, name: bytes, value: bytes) -> None:
        self._head_fields += len(name) + len(value) + 4  # ": " and the CRLF
        if self._head_fields > MAX_HEAD_BYTES:
            raise _HeadTooLarge  # httptools turns it into a 400 (HttpParserError)
        super().on_header(name, value)

    def on_headers_complete(self) -> None:
        self._in_head = False
        self._chunk_taken += self._head_fields + 2  # the blank line
        super().on_headers_complete()
        self._head_came()

    def on_body(self, body: bytes) -> None:
        self._chunk_taken += len(body)
        super().on_body(body)
