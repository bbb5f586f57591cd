"""A bearing's role in its lot: a reference of known grease, or a bearing to screen.

Not a user's role (rig, qa, viewer, admin: :mod:`app.auth.roles`). The role is stored
in ``bearings.role``, read from a lot zip's ``role`` column and answered by the REST
API, the pages and the CLI, always as one of these two words:

- ``reference`` (:data:`REFERENCE`): a bearing of known grease fraction (1.0 nominal,
  e.g. 0.5 or 0.25 under-lubricated on purpose), from which a criterion can be derived;
- ``unknown`` (:data:`TO_SCREEN`): a bearing to screen, whose grease is what the
  screening finds out. The word ``unknown`` stays what is stored, accepted and
  answered (the database, the REST contract, the manifest's ``role`` column, the CLI's
  output); the code calls it :data:`TO_SCREEN`, and the summaries headline these
  bearings as ``to_screen``.

Standard library only: the lot-zip parser (:mod:`app.recordings.formats`) and the
simulated lots use it as well.
"""

from __future__ import annotations

from typing import Final, Literal

TO_SCREEN: Final = "unknown"
"""The stored bearing role of a bearing to screen (its grease unknown)."""

REFERENCE: Final = "reference"
"""The stored bearing role of a reference bearing (its grease fraction known)."""

BEARING_ROLES: Final = (REFERENCE, TO_SCREEN)
"""Every bearing role, in the order the messages list them."""

BearingRole = Literal["unknown", "reference"]
"""The type of a bearing role (the REST schemas' choice: ``unknown`` or ``reference``)."""
