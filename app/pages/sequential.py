"""The lot page's sequential section: each bearing's path, and the rig time saved.

For a lot screened sequentially (``app.lots.sequential``): the set points each bearing took
in order, where it stopped, its verdict and error probability (the rule replayed on its
recordings, as ``GET .../bearings/{serial}/next`` answers), and the rig time the bearings
done took (``engine.sequential.path_rig_time_s``: a mounting per repeat, a set point
change when the speed or the mounting changes, each recording) against the fixed plan's
(``engine.advisor.RigPlan.rig_time_s``) at the same times. A lot on the fixed plan has
no section.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.bearing_roles import REFERENCE
from app.core.errors import Conflict
from app.core.models import Bearing, Recording
from app.lots import sequential
from app.lots.service import get_lot
from app.pages._parts import figure_card
from app.reports.figures import sequential_figure
from engine.screening import Measurement
from engine.sequential import path_rig_time_s

__all__ = ["PAGE_PATHS", "lot_sequential"]

PAGE_PATHS = 300
"""Bearings whose path the section shows (the first measured): the rule is replayed for each
(milliseconds apiece), so a lot of thousands shows its first ones and says how many more."""


def _path(
    serial: str, recs: list[Any], step: Any, taken: list[Measurement], rule: Any
) -> dict[str, Any]:
    steps = [(float(r.speed_rpm), int(r.repeat or 1)) for r in recs]
    done = step is not None and step.action == "done"
    return {
        "serial": serial,
        "steps": steps,
        "recordings": len(steps),
        "done": done,
        "verdict": step.verdict if done else None,
        "error_probability": step.error_probability if done else None,
        "next": None if done or step is None else (step.speed_rpm, step.repeat),
        "stopped_at": recs[-1].created_at if done else None,
        "rig_time_s": None if rule is None else path_rig_time_s(rule, taken),
    }


def lot_sequential(session: Session, code: str, data_dir: Path) -> dict[str, Any] | None:
    """The section's context, or None for a lot on the fixed plan.

    Parameters
    ----------
    session : Session
    code : str
        The lot.
    data_dir : Path
        The raw files (a criterion with a band reads its rms from them).

    Returns
    -------
    dict or None
        ``plan`` (``GET /lots/{code}/sequential``'s), ``paths`` (one per bearing to screen
        measured: ``steps`` [(speed_rpm, repeat)], ``recordings``, ``done``, ``verdict``,
        ``error_probability``, ``next``, ``stopped_at``, ``rig_time_s``), ``fixed``
        (recordings and rig time per bearing), ``totals`` (of the bearings done), ``figure``
        ``problem`` (why no verdicts are shown, or None) and ``more`` (bearings measured
        beyond the :data:`PAGE_PATHS` shown).
    """
    lot = get_lot(session, code)
    plan = sequential.plan_of(session, lot)
    if plan is None:
        return None
    rows = session.execute(
        select(Bearing.serial, Recording.speed_rpm, Recording.repeat, Recording.created_at)
        .join(Recording, Recording.bearing_id == Bearing.id)
        .where(Bearing.lot_id == lot.id, Bearing.role != REFERENCE)
        .order_by(Bearing.id, Recording.id)
    ).all()  # fmt: skip
    problem, prepared = None, None
    try:
        prepared = sequential.prepared(session, lot, plan)
    except Conflict as exc:
        problem = exc.detail
    taken: dict[str, list[Measurement]] = {}
    if prepared is not None:
        for m in sequential.measurements_so_far(session, lot, data_dir):
            taken.setdefault(m.serial, []).append(m)
    by_bearing: dict[str, list[Any]] = {}
    for row in rows:
        by_bearing.setdefault(row.serial, []).append(row)
    more = max(0, len(by_bearing) - PAGE_PATHS)
    by_bearing = dict(list(by_bearing.items())[:PAGE_PATHS])
    paths = []
    for serial, recs in by_bearing.items():
        step = None
        if prepared is not None:
            try:
                step = sequential.rule_step_of(prepared, taken.get(serial, []), code, serial)
            except Conflict:
                step = None  # recorded off the plan's set points: shown without a verdict
        rule = prepared.rule if prepared is not None else None
        paths.append(_path(serial, recs, step, taken.get(serial, []), rule))
    done = [p for p in paths if p["done"]]
    n_fixed = sequential.fixed_plan_recordings(plan)
    fixed_s = sequential.fixed_plan_s(plan, prepared)
    totals = {
        "done": len(done),
        "recordings": sum(p["recordings"] for p in done),
        "fixed_recordings": n_fixed * len(done),
        "rig_time_s": sum(p["rig_time_s"] or 0.0 for p in done),
        "fixed_rig_time_s": fixed_s * len(done),
    }
    totals["saved"] = 1.0 - totals["rig_time_s"] / totals["fixed_rig_time_s"] if done else None
    figure = (
        figure_card(sequential_figure(paths, n_fixed), "fig-sequential", 320) if paths else None
    )
    return {
        "plan": sequential.plan_out(session, plan, code),
        "paths": paths,
        "fixed": {"recordings": n_fixed, "rig_time_s": fixed_s},
        "totals": totals,
        "figure": figure,
        "problem": problem,
        "more": more,
    }
