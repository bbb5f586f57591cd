"""The ISO 2859-1 switching state of each supplier and design, kept from the lots' decisions.

The state is :func:`engine.switching.run_switching` over the decisions on original
inspection (not an admin's override) of the supplier's lots of the design, in the
order they were first decided; lots on 100 % screening do not take part. It is
stored in ``switching_states`` (one row per supplier and design; supplier "" for
lots without one, ``design_key`` 0 for lots without a design) so a lot's plan reads
its severity, and the lot page its reason.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.models import Disposition, InspectionPlan, Lot, SwitchingState
from app.core.settings import Settings
from app.quality.schemas import SwitchingOut
from engine import sampling
from engine.switching import LotOutcome, run_switching

__all__ = ["SEVERITY_CLASSES", "design_states", "state_for", "state_out", "update"]

SEVERITY_CLASSES = {"normal": "pass", "reduced": "pass", "tightened": "fail"}
"""The verdict colour a switching state is shown in (discontinued: ``fail``)."""


def _design_key(design_id: int | None) -> int:
    """The row's key for a design: its id, 0 for none (a unique key cannot hold NULL)."""
    return design_id or 0


def state_for(session: Session, lot: Lot) -> SwitchingState | None:
    """The stored state of the lot's supplier and design, or None before any decision."""
    return session.scalar(
        select(SwitchingState).where(
            SwitchingState.supplier == (lot.supplier or ""),
            SwitchingState.design_key == _design_key(lot.design_id),
        )
    )


def _outcomes(session: Session, lot: Lot) -> tuple[list[LotOutcome], list[str]]:
    """The decided sampling lots of the lot's supplier and design, in decision order."""
    design = Lot.design_id.is_(None) if lot.design_id is None else Lot.design_id == lot.design_id
    supplier = Lot.supplier.is_(None) if not lot.supplier else Lot.supplier == lot.supplier
    rows = session.execute(
        select(Disposition, InspectionPlan, Lot.code)
        .join(InspectionPlan, InspectionPlan.id == Disposition.plan_id)
        .join(Lot, Lot.id == Disposition.lot_id)
        .where(
            design,
            supplier,
            Disposition.overrides_id.is_(None),
            Disposition.decision.in_(("accept", "reject")),
            InspectionPlan.mode == "sampling",
        )
        .order_by(Disposition.id)
    ).all()
    first: dict[str, int] = {}
    latest: dict[str, LotOutcome] = {}
    for disposition, plan, code in rows:
        first.setdefault(code, disposition.id)
        tighter = None
        if plan.severity == "normal" and plan.code_letter and plan.aql is not None:
            tighter = sampling.tighter_accept_number(plan.code_letter, plan.aql)
        latest[code] = LotOutcome(
            accepted=disposition.decision == "accept",
            accept_number=plan.accept or 0,
            nonconforming=disposition.nonconforming,
            tighter_accept_number=tighter,
        )
    codes = sorted(first, key=first.__getitem__)
    return [latest[c] for c in codes], codes


def update(session: Session, lot: Lot, settings: Settings) -> SwitchingState | None:
    """Recompute and store the state of the lot's supplier and design (None: nothing decided)."""
    outcomes, codes = _outcomes(session, lot)
    if not outcomes:
        return None
    states = run_switching(outcomes, reduced_allowed=settings.quality_reduced_allowed)
    last = states[-1]
    last_lot_id = session.scalar(select(Lot.id).where(Lot.code == codes[-1]))
    state_json = {
        "score": last.score,
        "recent": list(last.recent),
        "accepted_run": last.accepted_run,
        "not_accepted_on_tightened": last.not_accepted_on_tightened,
        "lots": [
            {"lot": code, "accepted": o.accepted, "severity_after": s.severity}
            for code, o, s in zip(codes, outcomes, states, strict=True)
        ],
    }
    row = state_for(session, lot)
    if row is None:
        row = SwitchingState(
            supplier=lot.supplier or "",
            design_id=lot.design_id,
            design_key=_design_key(lot.design_id),
        )
        session.add(row)
    row.severity = last.severity
    row.discontinued = last.discontinued
    row.reason = last.reason
    row.last_lot_id = last_lot_id
    row.state_json = state_json
    session.flush()
    return row


def state_out(session: Session, lot: Lot) -> SwitchingOut | None:
    """The API view of the lot's supplier and design state, or None before any decision."""
    row = state_for(session, lot)
    if row is None:
        return None
    return SwitchingOut(
        supplier=row.supplier or None,
        design_id=row.design_id,
        severity=row.severity,
        discontinued=row.discontinued,
        score=int(row.state_json.get("score", 0)),
        lots=len(row.state_json.get("lots", [])),
        reason=row.reason,
    )


def design_states(
    session: Session, design_id: int | None, supplier: str | None = None
) -> list[dict[str, Any]]:
    """The stored states of a design's suppliers (or of one), for the trends page.

    Parameters
    ----------
    session : Session
    design_id : int, optional
        The design (None: lots without a design).
    supplier : str, optional
        Only this supplier's state.

    Returns
    -------
    list of dict
        ``supplier``, ``severity``, ``discontinued``, ``reason``, ``css`` (the colour),
        ``decided`` and ``rejected`` (lot codes not accepted on original inspection), in
        that order: tightened or discontinued suppliers first, then by name.
    """
    query = select(SwitchingState).where(SwitchingState.design_key == _design_key(design_id))
    if supplier:
        query = query.where(SwitchingState.supplier == supplier)
    out = []
    for row in session.scalars(query):
        lots = row.state_json.get("lots", [])
        out.append(
            {
                "supplier": row.supplier or None,
                "severity": row.severity,
                "discontinued": row.discontinued,
                "reason": row.reason,
                "css": "fail" if row.discontinued else SEVERITY_CLASSES[row.severity],
                "decided": len(lots),
                "rejected": [x["lot"] for x in lots if not x["accepted"]],
            }
        )
    return sorted(out, key=lambda x: (x["css"] != "fail", x["supplier"] or ""))
