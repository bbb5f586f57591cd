"""The demo's 12 lots across time are decided on ISO 2859-1 sampling plans, in date order,
so the period report counts accepted and rejected lots and each supplier's switching state
follows its lots: the drifting supplier ends rejected and on tightened inspection, while
the demo lot (DEMO-2026-01) keeps no plan and no decision, as before."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import pytest
from sqlalchemy import select

from app.core.db import make_engine, make_sessionmaker, session_scope
from app.core.models import Disposition, InspectionPlan, Lot, SwitchingState
from app.core.settings import Settings
from app.quality import service as quality
from app.reports import period
from app.simulation.demo import (
    DEMO_LOT,
    DRIFTING_SUPPLIER,
    SUPPLIERS,
    TREND_LOTS_INSPECTION_PLAN,
    prepare_data_dir,
    set_up_demo,
)
from engine.switching import LotOutcome, run_switching


@pytest.fixture(scope="module")
def demo_factory(tmp_path_factory: pytest.TempPathFactory):
    data_dir: Path = prepare_data_dir(tmp_path_factory.mktemp("demo-lots") / "data")
    set_up_demo(
        data_dir, n_unknown=3, n_references=2, repeats=2,
        speeds_rpm=(3700.0, 3800.0, 3900.0, 4000.0, 4100.0), workers=1,
        queue_background_jobs=False, password="demo-lots-pw", verbose=False,
    )  # fmt: skip
    settings = Settings(data_dir=data_dir, database_url="", workers=1, secret_key="k")
    return make_sessionmaker(make_engine(settings.resolved_database_url)), settings


def _decided(session) -> list[tuple[Lot, Disposition, InspectionPlan]]:
    return list(
        session.execute(
            select(Lot, Disposition, InspectionPlan)
            .join(Disposition, Disposition.lot_id == Lot.id)
            .join(InspectionPlan, InspectionPlan.id == Disposition.plan_id)
            .order_by(Disposition.id)
        )
    )


def test_every_lot_across_time_is_decided_on_its_sampling_plan_in_date_order(
    demo_factory,
) -> None:
    factory, settings = demo_factory
    with session_scope(factory, read_only=True) as session:
        rows = _decided(session)
        assert len(rows) == 12 and DEMO_LOT not in {lot.code for lot, _d, _p in rows}
        dates = [lot.created_at for lot, _d, _p in rows]
        assert dates == sorted(dates)  # decided in date order
        expected = TREND_LOTS_INSPECTION_PLAN
        for lot, decision, plan in rows:
            assert (plan.mode, plan.level, plan.aql, plan.lot_size) == (
                expected["mode"], expected["level"], expected["aql"], 16,
            )  # fmt: skip
            assert (plan.code_letter, plan.sample_size, plan.accept, plan.reject) == ("D", 8, 1, 2)
            assert plan.severity == "normal"  # the drift tightens only after the last lot
            assert decision.decided_by == "user:demo" and decision.decision in ("accept", "reject")
            assert decision.decided_at - lot.created_at <= dt.timedelta(hours=1)
            view = quality.disposition_view(session, lot.code, settings)
            assert view.proposed == decision.decision  # what the verdicts give, stored
            assert view.counts.nonconforming == decision.nonconforming
        demo_view = quality.disposition_view(session, DEMO_LOT, settings)
        assert demo_view.disposition is None and demo_view.plan.mode == "100%"


def test_switching_state_per_supplier_follows_its_decisions(demo_factory) -> None:
    factory, _settings = demo_factory
    with session_scope(factory, read_only=True) as session:
        rows = _decided(session)
        states = {s.supplier: s for s in session.scalars(select(SwitchingState))}
        assert set(states) == {name for name, _prefix in SUPPLIERS}
        for supplier, state in states.items():
            mine = [(d, p) for lot, d, p in rows if lot.supplier == supplier]
            outcomes = [
                LotOutcome(d.decision == "accept", p.accept, d.nonconforming, 1) for d, p in mine
            ]  # the tighter Ac only matters for reduced inspection, 30 points away
            assert state.severity == run_switching(outcomes)[-1].severity
        drifting = [d.decision for lot, d, _p in rows if lot.supplier == DRIFTING_SUPPLIER]
        assert drifting[-2:] == ["reject", "reject"]
        assert states[DRIFTING_SUPPLIER].severity == "tightened"
        assert "not accepted" in states[DRIFTING_SUPPLIER].reason
        steady = [d.decision for lot, d, _p in rows if lot.supplier != DRIFTING_SUPPLIER]
        assert set(steady) == {"accept"}
        assert {states[s].severity for s in states if s != DRIFTING_SUPPLIER} == {"normal"}
        today = dt.datetime.now(dt.UTC).date()
        data = period.period_data(session, today - dt.timedelta(days=92), today)
    totals = data["totals"]
    assert (totals["lots"], totals["accepted"], totals["rejected"], totals["undecided"]) == (
        13, 10, 2, 1,
    )  # fmt: skip  # the demo lot has no decision
