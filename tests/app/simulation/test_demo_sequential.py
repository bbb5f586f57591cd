"""The demo's lot screened sequentially: a simulated rig over REST against the demo's app,
served for it on a free port, beside the fixed-plan lot."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import func, select

from app.core.db import make_engine, make_sessionmaker, session_scope
from app.core.models import Bearing, Lot, Recording, SequentialPlan
from app.core.settings import Settings
from app.lots.service import latest_screening_of
from app.main import create_app
from app.simulation.demo import SEQUENTIAL_LOT, prepare_data_dir, set_up_demo


def test_the_demo_screens_a_lot_sequentially_beside_the_fixed_plan_one(
    tmp_path_factory: pytest.TempPathFactory, capsys: pytest.CaptureFixture[str]
) -> None:
    data_dir: Path = prepare_data_dir(tmp_path_factory.mktemp("demo-seq") / "data")
    settings = Settings(data_dir=data_dir, database_url="", workers=1, secret_key="k")
    setup = set_up_demo(
        data_dir, n_unknown=4, n_references=2, repeats=2,
        speeds_rpm=(3700.0, 3800.0, 3900.0, 4000.0, 4100.0), workers=1,
        queue_background_jobs=False, lots_across_time=False, password="demo-seq-pw",
        rig_app=lambda: create_app(settings, migrate=False),
    )  # fmt: skip
    assert setup.sequential_lot == SEQUENTIAL_LOT
    out = capsys.readouterr().out
    assert out.count("[demo]   rig: ") == 6, out  # a line per bearing, the 2 borderline too
    assert f"{SEQUENTIAL_LOT}: 6 bearings screened sequentially" in out, out
    engine = make_engine(settings.resolved_database_url)
    with session_scope(make_sessionmaker(engine), read_only=True) as s:
        lot = s.scalar(select(Lot).where(Lot.code == SEQUENTIAL_LOT))
        assert lot is not None and lot.design_id == setup.design_id
        plan = s.scalar(select(SequentialPlan).where(SequentialPlan.lot_id == lot.id))
        assert plan is not None and plan.family_json is not None
        taken = s.scalar(
            select(func.count(Recording.id))
            .join(Bearing)
            .where(Bearing.lot_id == lot.id, Bearing.role == "unknown")
        )
        screening = latest_screening_of(s, lot)
        assert screening is not None  # the rig's calls stored as the lot's verdicts
        called = [b for b in screening.result_json["bearings"] if b["role"] == "unknown"]
    engine.dispose()
    assert len(called) == 6 and all(b["sequential"]["action"] == "done" for b in called)
    assert all(b["verdict"] in ("pass", "fail", "marginal") for b in called), called
    assert all(0 <= b["error_probability"] <= 0.5 for b in called), called
    assert 6 <= taken < 6 * len(plan.speeds_rpm) * plan.max_repeats
