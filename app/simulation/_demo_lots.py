"""The demo's lots across time: 12 small lots of 3 suppliers over the last 3 months, one
supplier drifting (``bearing-screen demo``; the trends page shows them at once).

Each lot is drawn from the demo lot's family of curves (:func:`app.simulation._family_lots.
lot_from_family`: no model run), measured at the demo criterion's two speeds only, and
goes the way a real lot goes: created with its supplier, its zip ingested by the ingest
job, the criterion put in force by hand (the demo lot's speeds) and screened by the
screening job. Only its date is set back (``created_at``), so the lots spread over the
months. The drifting supplier's share of under-lubricated bearings rises lot after lot
(:data:`DRIFT_SHARES`) until its fraction failed leaves the p-chart's limits, its
last two lots are rejected and its inspection is tightened (ISO 2859-1 9.3.2: two of
five consecutive lots not accepted).
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.core.db import session_scope
from app.core.settings import Settings
from app.lots import service as lots
from app.quality import service as quality
from app.recordings.service import check_lot_zip, queue_lot_zip
from app.recordings.store import BlobStore
from app.simulation._family_lots import lot_from_family
from app.simulation._lot import SimulatedLot
from app.simulation._zip import lot_zip_bytes

__all__ = [
    "DRIFT_SHARES",
    "DRIFTING_SUPPLIER",
    "PLAN",
    "STEADY_SHARES",
    "SUPPLIERS",
    "TrendLotSpec",
    "seed_lots_across_time",
    "trend_lot_specs",
]

SUPPLIERS = (("Nordlager AG", "NRD"), ("Kasai Seiko", "KSI"), ("Brightway Ltd", "BRW"))
"""The demo's suppliers and their lot-code prefixes."""
DRIFTING_SUPPLIER = "Brightway Ltd"
"""The supplier whose lots get worse."""
DRIFT_SHARES = (0.05, 0.1, 0.3, 0.7)
"""Under-lubricated share of the drifting supplier's bearings to screen, lot by lot."""
STEADY_SHARES = (0.05, 0.1, 0.05, 0.1)
"""The same for the two steady suppliers."""
N_LOTS = 12
DAYS = 90
N_UNKNOWN = 16
N_NOMINAL_REFS = 3
N_UNDER_REFS = 0  # the criterion is put in force by hand: no under-lubricated reference needed
PLAN = {"mode": "sampling", "level": "II", "aql": 6.5}
"""Each lot's inspection plan: ISO 2859-1 single sampling, level II, AQL 6.5 %. For the
16 bearings to screen: code letter C, whose arrow at AQL 6.5 leads to D (Table 2-A):
n = 8, Ac 1, Re 2 on normal inspection."""


@dataclass(frozen=True)
class TrendLotSpec:
    """One lot across time: its code, supplier, date and share of under-lubricated bearings."""

    code: str
    supplier: str
    created_at: dt.datetime
    under_share: float
    seed: int


def trend_lot_specs(now: dt.datetime, seed: int) -> list[TrendLotSpec]:
    """The 12 lots: the suppliers in turn, one every 7.5 days up to ``now``.

    Parameters
    ----------
    now : datetime
        The last lot's date (UTC).
    seed : int
        The first lot's random seed (the others follow).

    Returns
    -------
    list of TrendLotSpec
        Oldest first.
    """
    out = []
    for i in range(N_LOTS):
        supplier, prefix = SUPPLIERS[i % len(SUPPLIERS)]
        k = i // len(SUPPLIERS)
        when = now - dt.timedelta(days=DAYS * (N_LOTS - 1 - i) / N_LOTS)
        shares = DRIFT_SHARES if supplier == DRIFTING_SUPPLIER else STEADY_SHARES
        code = f"{prefix}-{when:%y%m}-{k + 1:02d}"
        out.append(TrendLotSpec(code, supplier, when, shares[k], seed + 101 * (i + 1)))
    return out


@dataclass(frozen=True)
class _Where:
    """Where the lots go and who makes them."""

    factory: sessionmaker[Session]
    store: BlobStore
    data_dir: Path
    design_id: int
    actor: str
    run_job: Callable[[int], dict[str, Any]]
    settings: Settings


def _ingest(where: _Where, spec: TrendLotSpec, lot: SimulatedLot) -> None:
    """The lot created (dated back) and its zip ingested by the ingest job."""
    zip_bytes = lot_zip_bytes(lot, fmt="f32")
    zip_path = where.data_dir / f"{spec.code}.zip"
    zip_path.write_bytes(zip_bytes)
    try:
        summary = check_lot_zip(zip_path)
    finally:
        zip_path.unlink()
    sha, _new = where.store.put_bytes(zip_bytes)
    with session_scope(where.factory) as session:
        row = lots.create_lot(
            session,
            code=spec.code,
            design_id=where.design_id,
            notes=f"Demo lot across time ({spec.supplier}), drawn from the demo lot's curves.",
            actor=where.actor,
            supplier=spec.supplier,
            batch=spec.code.rsplit("-", 1)[-1],
            date_code=f"{spec.created_at:%y%W}",
        )
        row.created_at = spec.created_at  # the demo's lots spread over months
        job_id = queue_lot_zip(
            session,
            where.store,
            lot=row,
            sha256=sha,
            size=len(zip_bytes),
            filename=zip_path.name,
            summary=summary,
            actor=where.actor,
        ).id
    where.run_job(job_id)


def _screen(where: _Where, code: str, criterion: tuple[float, float]) -> None:
    """The demo lot's criterion put in force by hand, and the screening job run."""
    with session_scope(where.factory) as session:
        lots.set_criterion(
            session,
            code,
            reference_speed_rpm=criterion[0],
            fault_speed_rpm=criterion[1],
            threshold=1.0,
            source="manual",
            details=None,
            actor=where.actor,
        )
        job_id = lots.start_screen_job(session, code, actor=where.actor).id
    where.run_job(job_id)


def _set_plan(where: _Where, spec: TrendLotSpec) -> None:
    """The lot's plan (:data:`PLAN`) stored, dated with the lot; its severity is the
    supplier's switching state after the lots decided so far."""
    with session_scope(where.factory) as session:
        plan = quality.set_inspection_plan(
            session, spec.code, where.settings, dict(PLAN), actor=where.actor
        )
        plan.created_at = spec.created_at


def _decide(where: _Where, spec: TrendLotSpec) -> str:
    """The lot decided on its plan from its screening (dated with the lot); the decision."""
    with session_scope(where.factory) as session:
        row = quality.decide_lot(session, spec.code, where.settings, actor=where.actor)
        row.decided_at = min(spec.created_at + dt.timedelta(hours=1), dt.datetime.now(dt.UTC))
        return row.decision


def seed_lots_across_time(
    family: SimulatedLot,
    criterion_speeds_rpm: tuple[float, float],
    *,
    factory: sessionmaker[Session],
    store: BlobStore,
    data_dir: Path,
    design_id: int,
    actor: str,
    run_job: Callable[[int], dict[str, Any]],
    settings: Settings,
    now: dt.datetime,
    seed: int,
) -> list[TrendLotSpec]:
    """Make, ingest, screen and decide the 12 lots across time (module docstring).

    Parameters
    ----------
    family : SimulatedLot
        The demo lot, whose curves the lots reuse.
    criterion_speeds_rpm : (float, float)
        s_ref and s_fault [rpm] (the demo lot's criterion): the two speeds measured.
    factory, store, data_dir
        The demo's database sessions, blob store and data directory.
    design_id : int
        The lots' design.
    actor : str
        Who makes them (audit).
    run_job : callable
        Runs a committed job by id and returns its result (the demo's worker code).
    settings : Settings
        The demo's settings (how a marginal verdict counts, whether reduced inspection
        is allowed).
    now : datetime
        The newest lot's date.
    seed : int

    Returns
    -------
    list of TrendLotSpec
        The lots made, oldest first.
    """
    where = _Where(factory, store, data_dir, design_id, actor, run_job, settings)
    specs = trend_lot_specs(now, seed)
    for spec in specs:
        lot = lot_from_family(
            family,
            speeds_rpm=criterion_speeds_rpm,
            n_nominal_refs=N_NOMINAL_REFS,
            n_under_refs=N_UNDER_REFS,
            n_unknown=N_UNKNOWN,
            under_share_unknown=spec.under_share,
            seed=spec.seed,
        )
        _ingest(where, spec, lot)
        _set_plan(where, spec)
        _screen(where, spec.code, criterion_speeds_rpm)
        _decide(where, spec)
    return specs
