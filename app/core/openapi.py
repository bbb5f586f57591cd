"""OpenAPI fragments the routers share: where the REST API lives, the documented auth errors
and a file body.

``API_PREFIX`` is the path every REST route is under; ``app.main`` mounts the routers
there (their own paths start after it).

``AUTH_ERRORS`` is the 401/403 every authenticated route documents; a router adds
its own 404/409/422 to it (``{**AUTH_ERRORS, 404: ...}``). :func:`file_body_doc`
is the ``openapi_extra`` of a route that receives a file as its raw body or as the
multipart part ``file``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

__all__ = [
    "API_PREFIX",
    "AUTH_ERRORS",
    "COOKIE_AUTH_ERRORS",
    "UPLOAD_ERRORS",
    "Responses",
    "file_body_doc",
]

API_PREFIX = "/api/v1"
"""The path of the REST API, version 1: every router of a room is included under it."""

Responses = dict[int | str, dict[str, Any]]
"""A route's ``responses``: status code to its OpenAPI response object."""

AUTH_ERRORS: Responses = {
    401: {"description": "no or bad credentials"},
    403: {"description": "the caller's role may not do this"},
}
"""No or bad credentials (401); a role that may not call the route (403)."""

COOKIE_AUTH_ERRORS: Responses = {
    **AUTH_ERRORS,
    403: {
        "description": "the caller's role may not do this, or a cookie request without its CSRF token"
    },
}
"""``AUTH_ERRORS`` of the routes that a browser's session cookie may call too."""

UPLOAD_ERRORS: Responses = {
    **AUTH_ERRORS,
    404: {"description": "unknown lot or bearing"},
    409: {
        "description": "Idempotency-Key reused for another request, or the repeat number is taken"
    },
    413: {"description": "body over BEARING_SCREEN_MAX_UPLOAD_MB"},
    415: {"description": "unsupported Content-Type"},
    422: {"description": "bad parameter or unreadable file; `detail` says which and why"},
}
"""The errors of the routes that receive a recording (and of the design routes)."""

_BINARY = {"type": "string", "format": "binary"}


def file_body_doc(description: str, content_types: Iterable[str]) -> dict[str, Any]:
    """The ``openapi_extra`` of a route whose body is a file.

    Parameters
    ----------
    description : str
        What the body is.
    content_types : iterable of str
        The Content-Types of a raw body; multipart/form-data with the part ``file``
        is added.

    Returns
    -------
    dict
        ``{"requestBody": ...}``, required, each raw type a binary string.
    """
    return {
        "requestBody": {
            "description": description,
            "required": True,
            "content": {ct: {"schema": dict(_BINARY)} for ct in content_types}
            | {
                "multipart/form-data": {
                    "schema": {
                        "type": "object",
                        "properties": {"file": dict(_BINARY)},
                        "required": ["file"],
                    }
                }
            },
        }
    }
