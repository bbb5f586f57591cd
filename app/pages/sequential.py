"""The lot page's sequential section: each bearing's path, and the rig time saved.

For a lot screened sequentially (``app.lots.sequential``): the set points each bearing took
in order, where it stopped, its verdict and error probability, and the rig time the
bearings done took (``engine.sequential.path_rig_time_s``: a mounting per repeat, a set
point change when the speed or the mounting changes, each recording) against the fixed
plan's (``app.lots.sequential.fixed_plan_s``) at the same times. A lot on the fixed plan has
no section.

Every bearing to screen that has recordings counts, a page of :data:`PAGE_SIZE` of them
shown at a time (``seq_page``). The calls come from the lot's latest screening, which stores
the rule's call and path of each bearing (``app.lots.sequential_verdicts``): reading them is
one column of the screening (``screenings.sequential_json``), kept per process. Only a bearing recorded since that screening (or
every one, before the first) has its call made again here, by the rule on its recordings
(milliseconds apiece), at most :data:`MAX_REPLAYS` a request, this page's first; the rest are
listed as measured since the screening until the lot is screened again.
"""

from __future__ import annotations

import threading
import weakref
from collections import OrderedDict
from collections.abc import Mapping
from pathlib import Path
from typing import Any
from urllib.parse import urlencode

from sqlalchemy import Engine, func, select
from sqlalchemy.orm import Session

from app.core.bearing_roles import REFERENCE
from app.core.errors import Conflict, Invalid
from app.core.models import Bearing, Lot, Recording, Screening, SequentialPlan
from app.lots import sequential
from app.lots.reads import latest_screening_head
from app.lots.service import get_lot
from app.pages._parts import figure_card
from app.reports.figures import sequential_figure
from engine.sequential import path_rig_time_s

__all__ = ["MAX_REPLAYS", "PAGE_SIZE", "lot_sequential"]

PAGE_SIZE = 100
"""Bearings a page of the section's table shows."""
MAX_REPLAYS = 300
"""Bearings whose call one request makes again (recorded since the latest screening): the
rule takes milliseconds a bearing, so a lot of thousands is screened, not replayed."""
_FEW_REPLAYS = 20
"""Up to this many, each bearing's recordings are read on their own; more: the lot's at once."""

_STORED: weakref.WeakKeyDictionary[
    Engine, OrderedDict[int, tuple[int | None, dict[str, dict[str, Any]]]]
] = weakref.WeakKeyDictionary()
"""Per database, the stored paths of the screenings read lately (with the job that prepared
the plan they were made on), by screening id: a stored screening never changes."""
_STORED_KEPT = 8
_STORED_LOCK = threading.Lock()


def _stored_paths(
    session: Session, screening: Screening | None, job_id: int | None
) -> dict[str, dict[str, Any]]:
    """serial -> the call and path the latest screening stored for it (its
    ``sequential_json`` columns, ``app.lots.sequential_verdicts.SequentialCalls.columns``),
    when they were made on the plan prepared by ``job_id`` (another plan's are not this
    plan's)."""
    if screening is None:
        return {}
    bind = session.get_bind()
    kept = None
    if isinstance(bind, Engine):
        with _STORED_LOCK:
            kept = _STORED.setdefault(bind, OrderedDict())
            if screening.id in kept:
                kept.move_to_end(screening.id)
                made_on, out = kept[screening.id]
                return out if made_on == job_id else {}
    # Only the calls' columns: the screening's JSON is ten times their size.
    columns = (
        session.scalar(select(Screening.sequential_json).where(Screening.id == screening.id)) or {}
    )
    made_on = columns.get("plan_job_id")
    names = [n for n in columns if n not in ("plan_job_id", "serial")]
    out = {
        serial: {n: columns[n][i] for n in names}
        for i, serial in enumerate(columns.get("serial", []))
    }
    if kept is not None:
        with _STORED_LOCK:
            kept[screening.id] = (made_on, out)
            while len(kept) > _STORED_KEPT:
                kept.popitem(last=False)
    return out if made_on == job_id else {}


def _measured(session: Session, lot: Lot) -> list[tuple[str, int, int]]:
    """(serial, recordings, last recording id) of the lot's bearings to screen that have
    recordings, in the order registered."""
    rows = session.execute(
        select(Bearing.serial, func.count(Recording.id), func.max(Recording.id))
        .join(Recording, Recording.bearing_id == Bearing.id)
        .where(Bearing.lot_id == lot.id, Bearing.role != REFERENCE)
        .group_by(Bearing.id, Bearing.serial)
        .order_by(Bearing.id)
    ).all()
    return [(s, int(n), int(last)) for s, n, last in rows]


def _replayed(
    session: Session, lot: Lot, model: sequential.Prepared, serials: list[str], data_dir: Path
) -> dict[str, dict[str, Any]]:
    """The rule's call and path of each of ``serials``, made now on its recordings (the shape
    of ``app.lots.sequential_verdicts``' paths)."""
    if not serials:
        return {}
    wanted = set(serials)
    taken: dict[str, list[Any]] = {}
    if len(serials) <= _FEW_REPLAYS:
        for serial in serials:
            taken[serial] = sequential.measurements_so_far(session, lot, data_dir, serial)
    else:
        for m in sequential.measurements_so_far(session, lot, data_dir):
            if m.serial in wanted:
                taken.setdefault(m.serial, []).append(m)
    order = (
        [x for serial in serials for x in sequential.recordings_in_order(session, lot, serial)]
        if len(serials) <= _FEW_REPLAYS
        else sequential.recordings_in_order(session, lot)
    )
    recs: dict[str, list[tuple[float, int, int, Any]]] = {}
    for serial, v, r, rid, at in order:
        if serial in wanted:
            recs.setdefault(serial, []).append((v, r, rid, at))
    out = {}
    for serial in serials:
        ms, steps = taken.get(serial, []), recs.get(serial, [])
        path: dict[str, Any] = {
            "recordings": len(ms),
            "steps": [[v, r] for v, r, _, _ in steps],
            "rig_time_s": path_rig_time_s(model.rule, ms),
            "action": "off_plan", "verdict": None, "error_probability": None,
            "next": None, "stopped_at": None,
        }  # fmt: skip
        try:
            step = sequential.rule_step_of(model, ms, lot.code, serial)
        except Conflict:
            out[serial] = path  # recorded off the plan's set points: shown without a verdict
            continue
        done = step.action == "done"
        out[serial] = {
            **path,
            "action": step.action,
            "verdict": step.verdict,
            "error_probability": step.error_probability,
            "next": None if done else [step.speed_rpm, step.repeat],
            "stopped_at": steps[-1][3] if done and steps else None,
        }
    return out


def _row(serial: str, n: int, path: dict[str, Any] | None, source: str) -> dict[str, Any]:
    if path is None:
        return {"serial": serial, "steps": [], "recordings": n, "done": False, "verdict": None,
                "error_probability": None, "next": None, "stopped_at": None,
                "rig_time_s": None, "source": "unscreened", "off_plan": False}  # fmt: skip
    done = path.get("action") == "done"
    return {
        "serial": serial,
        "steps": [(float(v), int(r)) for v, r in path.get("steps", [])],
        "recordings": int(path.get("recordings", n)),
        "done": done,
        "verdict": path.get("verdict") if done else None,
        "error_probability": path.get("error_probability") if done else None,
        "next": tuple(path["next"]) if path.get("next") else None,
        "stopped_at": path.get("stopped_at") if done else None,
        "rig_time_s": path.get("rig_time_s"),
        "source": source,
        "off_plan": path.get("action") == "off_plan",
    }


def _rows(
    session: Session,
    lot: Lot,
    plan: SequentialPlan,
    model: sequential.Prepared | None,
    measured: list[tuple[str, int, int]],
    on_page: set[str],
    data_dir: Path,
) -> dict[str, dict[str, Any]]:
    """serial -> row of every measured bearing: the stored call while the bearing has no later
    recording, else made now (this page's first, at most :data:`MAX_REPLAYS`), else none."""
    paths: dict[str, dict[str, Any]] = {}
    source: dict[str, str] = {}
    if model is not None:
        stored = _stored_paths(session, latest_screening_head(session, lot), plan.job_id)
        stale = []
        for serial, _, last in measured:
            kept = stored.get(serial)
            if kept is not None and kept.get("last_recording_id") == last:
                paths[serial], source[serial] = kept, "screening"
            else:
                stale.append(serial)
        stale.sort(key=lambda s: s not in on_page)  # this page's first (a stable sort)
        now = _replayed(session, lot, model, stale[:MAX_REPLAYS], data_dir)
        paths.update(now)
        source.update(dict.fromkeys(now, "now"))
    return {s: _row(s, n, paths.get(s), source.get(s, "unscreened")) for s, n, _ in measured}


def _page_link(query: Mapping[str, str], page: int) -> str:
    kept = [(k, v) for k, v in query.items() if k != "seq_page"]
    if page != 1:
        kept.append(("seq_page", str(page)))
    return f"?{urlencode(kept)}#sequential"


def lot_sequential(
    session: Session,
    code: str,
    data_dir: Path,
    page: int | None = None,
    query: Mapping[str, str] | None = None,
) -> dict[str, Any] | None:
    """The section's context, or None for a lot on the fixed plan.

    Parameters
    ----------
    session : Session
    code : str
        The lot.
    data_dir : Path
        The raw files (a criterion with a band reads its rms from them).
    page : int, optional
        The table's page, from 1 (a page past the last: 422).
    query : mapping, optional
        The page's URL query, kept in the table's page links.

    Returns
    -------
    dict or None
        ``plan`` (``GET /lots/{code}/sequential``'s), ``paths`` (this page's bearings:
        ``steps`` [(speed_rpm, repeat)], ``recordings``, ``done``, ``verdict``,
        ``error_probability``, ``next``, ``stopped_at``, ``rig_time_s``, ``source``:
        ``screening`` (the latest screening's call), ``now`` (made for this view) or
        ``unscreened`` (recorded since the screening, beyond :data:`MAX_REPLAYS`)),
        ``fixed`` (recordings and rig time per bearing), ``totals`` (of every bearing done:
        ``done``, ``measuring``, ``unscreened``, ``recordings``, ``fixed_recordings``,
        ``rig_time_s``, ``fixed_rig_time_s``, ``saved``), ``figure`` (this page's bearings),
        ``problem`` (why no verdicts are shown, or None) and ``pages`` (``page``, ``of``,
        ``size``, ``measured``, ``first``/``last`` (1-based bearings shown), ``prev``/``next``
        links or None).
    """
    if page is not None and page < 1:
        raise Invalid(f"seq_page {page}: pages of the sequential section are numbered from 1")
    lot = get_lot(session, code)
    plan = sequential.plan_of(session, lot)
    if plan is None:
        return None
    problem, model = None, None
    try:
        model = sequential.prepared(session, lot, plan)
    except Conflict as exc:
        problem = exc.detail
    measured = _measured(session, lot)
    n_pages = max(1, -(-len(measured) // PAGE_SIZE))
    page = page or 1
    if page > n_pages:
        raise Invalid(
            f"seq_page {page}: the sequential section has {n_pages} page"
            f"{'s' if n_pages != 1 else ''} of {PAGE_SIZE} bearings"
        )
    start = (page - 1) * PAGE_SIZE
    shown = measured[start : start + PAGE_SIZE]
    rows = _rows(session, lot, plan, model, measured, {s for s, _, _ in shown}, data_dir)
    done = [r for r in rows.values() if r["done"]]
    n_fixed = sequential.fixed_plan_recordings(plan)
    fixed_s = sequential.fixed_plan_s(plan, model)
    totals: dict[str, Any] = {
        "done": len(done),
        "measuring": sum(
            1
            for r in rows.values()
            if r["source"] != "unscreened" and not r["done"] and not r["off_plan"]
        ),
        "unscreened": sum(1 for r in rows.values() if r["source"] == "unscreened") if model else 0,
        "recordings": sum(r["recordings"] for r in done),
        "fixed_recordings": n_fixed * len(done),
        "rig_time_s": sum(r["rig_time_s"] or 0.0 for r in done),
        "fixed_rig_time_s": fixed_s * len(done),
    }
    totals["saved"] = 1.0 - totals["rig_time_s"] / totals["fixed_rig_time_s"] if done else None
    page_rows = [rows[s] for s, _, _ in shown]
    figure = (
        figure_card(sequential_figure(page_rows, n_fixed), "fig-sequential", 320)
        if page_rows
        else None
    )
    query = query or {}
    return {
        "plan": sequential.plan_out(session, plan, code),
        "paths": page_rows,
        "fixed": {"recordings": n_fixed, "rig_time_s": fixed_s},
        "totals": totals,
        "figure": figure,
        "problem": problem,
        "pages": {
            "page": page,
            "of": n_pages,
            "size": PAGE_SIZE,
            "measured": len(measured),
            "first": start + 1 if shown else 0,
            "last": start + len(shown),
            "prev": _page_link(query, page - 1) if page > 1 else None,
            "next": _page_link(query, page + 1) if page < n_pages else None,
        },
    }
