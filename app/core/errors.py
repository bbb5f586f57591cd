"""Errors the domain services raise; ``app.main`` turns them into ``{"detail": "..."}``.

Each message says what was wrong and how to fix it (which field, which
column, which limit), because a rig operator reads it, not a developer.
"""

from __future__ import annotations


class ServiceError(Exception):
    """A request that cannot be served as sent; ``status_code`` is the HTTP answer."""

    status_code = 400

    def __init__(self, detail: str, *, status_code: int | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        if status_code is not None:
            self.status_code = status_code


class NotFound(ServiceError):
    """An unknown lot, bearing, design or job (404)."""

    status_code = 404


class Conflict(ServiceError):
    """A duplicate (serial, lot code) or a state that forbids the request (409)."""

    status_code = 409


class Invalid(ServiceError):
    """A well-formed request whose content is not usable (422)."""

    status_code = 422


class TooLarge(ServiceError):
    """A body over BEARING_SCREEN_MAX_UPLOAD_MB (413)."""

    status_code = 413


class UnsupportedMediaType(ServiceError):
    """A Content-Type no parser reads (415)."""

    status_code = 415
