"""Who may make a bearing a reference: only qa and admin.

Reference bearings steer a criterion derived "from the references", so a rig token,
which only records, may not add one (neither by ``POST /lots/{code}/bearings`` nor by a
lot zip's ``role`` column): a 403 that says which token to use instead.
"""

from __future__ import annotations

from app.auth.roles import may_add_reference
from app.core.bearing_roles import REFERENCE
from app.core.errors import ServiceError


def reference_refusal(user_role: str, where: str) -> ServiceError:
    """The 403 of a reference bearing sent by a token of ``user_role``."""
    return ServiceError(
        f"{where}: role 'reference' needs a qa or admin token (this one is {user_role}): "
        "reference bearings steer the criterion derived from the references; send it with a "
        "qa token, or leave the role out (unknown)",
        status_code=403,
    )


def require_reference_right(user_role: str, bearing_role: str | None) -> None:
    """Refuse (403) a reference bearing from a token that may not add one.

    Parameters
    ----------
    user_role
        The caller's user role (rig, qa, viewer, admin).
    bearing_role
        The role asked for the bearing (``reference`` or ``unknown``).

    Raises
    ------
    ServiceError
        403 when ``bearing_role`` is ``reference`` and the caller is neither qa nor admin.
    """
    if bearing_role == REFERENCE and not may_add_reference(user_role):
        raise reference_refusal(user_role, "role (body)")
