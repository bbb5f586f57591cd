"""The FastAPI dependencies and path types every router shares.

``SessionDep`` is the request's session (``app.core.db.get_session``): committed
before the response is sent, rolled back on an error. ``IdPath`` is a numeric id in
a URL: ids start at 1 and fit SQLite's INTEGER, so anything else is a 422 naming
the parameter, never a 500. Who may call a route is the auth room's business
(``app.auth.deps``: ``CurrentUser``, ``Reader``, ``RigWriter``, ``QAWriter``,
``AdminOnly``); it needs the token and session tables, so it is not here.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Path

from app.core.db import SessionDep
from app.core.errors import MAX_ID

__all__ = ["IdPath", "SessionDep"]

IdPath = Annotated[int, Path(ge=1, le=MAX_ID)]
"""A row id in the path: 1 to ``MAX_ID`` (SQLite's largest INTEGER)."""
