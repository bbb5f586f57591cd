"""An upload's lot and bearing: looked for before its body is read, and in its write.

Lots and bearings are never deleted, nor their codes and serials changed, so an id once
found is remembered per database (:func:`known_ids`): a rig's uploads to one bearing ask
for it once, not twice per upload (a thread hop and a query before the body, a query in
the write transaction). A target not found is asked again every time.
"""

from __future__ import annotations

import weakref
from typing import Any

from sqlalchemy import Connection, bindparam, select
from sqlalchemy.orm import Session, sessionmaker

from app.core.bearing_roles import REFERENCE
from app.core.db import read_connection, session_scope
from app.core.errors import Invalid
from app.core.models import Bearing, Lot
from app.lots.service import CODE_RE, get_bearing, get_lot

# Built once: building a select() costs more CPU than SQLite takes to run it.
_BEARING_ID = (
    select(Bearing.id)
    .join(Lot, Bearing.lot_id == Lot.id)
    .where(Lot.code == bindparam("code"), Bearing.serial == bindparam("serial"))
)
_LOT_ID = select(Lot.id).where(Lot.code == bindparam("code"))

MAX_KNOWN_IDS = 100_000
"""The lots and bearings remembered per database, at most (:func:`known_ids`)."""
_KNOWN_IDS: weakref.WeakKeyDictionary[Any, dict[tuple[str, str | None], int]] = (
    weakref.WeakKeyDictionary()
)  # engine -> (lot code, serial) -> bearing id, and (lot code, None) -> lot id


def known_ids(engine: Any) -> dict[tuple[str, str | None], int]:
    """The ids of lots and bearings found in ``engine``'s database before, remembered:
    lots and bearings are never deleted, nor their codes and serials changed, so an id once
    found holds (only ids of rows already committed are put here, never one made in a
    transaction that may yet roll back). Every upload asks for its bearing twice (before
    its body is read, and in its write transaction): a thread hop and two queries fewer."""
    known = _KNOWN_IDS.get(engine)
    if known is None:
        known = _KNOWN_IDS.setdefault(engine, {})
    if len(known) >= MAX_KNOWN_IDS:
        known.clear()  # bounded: start again
    return known


def bearing_id_of(db: Session | Connection, lot_code: str, serial: str) -> int | None:
    """The id of a lot's bearing, or None: one indexed Core query (every upload asks), once
    per database and bearing (:func:`known_ids`)."""
    conn = db.connection() if isinstance(db, Session) else db
    known = known_ids(conn.engine)
    found = known.get((lot_code, serial))
    if found is None:
        found = conn.scalar(_BEARING_ID, {"code": lot_code, "serial": serial})
        if found is not None:
            known[(lot_code, serial)] = found
    return found


def known_upload_target(
    session_factory: sessionmaker[Session], lot_code: str, serial: str | None
) -> bool:
    """Whether the lot (and bearing) was found before (:func:`known_ids`): the upload's
    look before its body is read needs no thread hop."""
    return (lot_code, serial) in _KNOWN_IDS.get(session_factory.kw["bind"], ())


def check_upload_target(
    session_factory: sessionmaker[Session], lot_code: str, serial: str | None
) -> None:
    """404 unless the lot (and the bearing, given ``serial``) exists: a look before an
    upload's body is read, so that a wrong URL fails fast without streaming megabytes.

    One Core query on a plain read-only connection, once per database and target
    (:func:`known_ids`); the ORM look-up only to word the 404. The write transaction
    checks again.
    """
    known = known_ids(session_factory.kw["bind"])
    if (lot_code, serial) in known:
        return
    with read_connection(session_factory) as conn:
        if serial is None:
            found = conn.scalar(_LOT_ID, {"code": lot_code})
        else:
            found = conn.scalar(_BEARING_ID, {"code": lot_code, "serial": serial})
    if found is not None:
        known[(lot_code, serial)] = found
        return
    with session_scope(session_factory, read_only=True) as session:
        if serial is None:
            get_lot(session, lot_code)
        else:
            get_bearing(session, lot_code, serial)


def check_new_bearing_target(
    session_factory: sessionmaker[Session],
    lot_code: str,
    serial: str,
    bearing_role: str | None,
    grease_fraction: float | None,
) -> tuple[str, float | None] | None:
    """The look before a recording's body is read, when the client may name a new bearing.

    Parameters
    ----------
    session_factory : sessionmaker
        The app's sessions.
    lot_code, serial : str
        The upload's lot and bearing.
    bearing_role : {"unknown", "reference"} or None
        (:data:`~app.core.bearing_roles.TO_SCREEN`, :data:`~app.core.bearing_roles.REFERENCE`)
        The role of the bearing to create if it does not exist yet; None: it must exist.
    grease_fraction : float or None
        The known grease fraction of a new reference bearing.

    Returns
    -------
    (str, float or None) or None
        ``RecordingMeta.new_bearing``: the bearing is made in the recording's own
        transaction, so a refused upload leaves none. 404 for an unknown lot (or, without
        ``bearing_role``, an unknown bearing); 422 for a reference without its grease.
    """
    if bearing_role is None:
        if grease_fraction is not None:
            raise Invalid("grease_fraction: goes with bearing_role=reference; give both or neither")
        check_upload_target(session_factory, lot_code, serial)
        return None
    if bearing_role == REFERENCE and grease_fraction is None:
        raise Invalid(
            "grease_fraction: a new reference bearing needs its known grease fraction "
            "(1.0 nominal; e.g. 0.5 or 0.25 under-lubricated)"
        )
    if bearing_role != REFERENCE and grease_fraction is not None:
        raise Invalid("grease_fraction: only a reference bearing has one; leave it out")
    if not CODE_RE.match(serial):
        raise Invalid(
            f"serial: {serial!r} is not allowed; use 1-100 letters, digits, '.', '_' or '-' "
            "(it appears in URLs), starting with a letter or digit"
        )
    check_upload_target(session_factory, lot_code, None)
    return bearing_role, grease_fraction
