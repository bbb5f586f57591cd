"""A lot screened sequentially, in the service: what storing the calls costs and saves.

    .venv/bin/python benchmarks/bench_sequential_lot.py            # 1000 bearings, writes docs/PERFORMANCE.md
    .venv/bin/python benchmarks/bench_sequential_lot.py --quick    # 200 bearings, prints only

In one process, on one lot (the app under TestClient on a fresh SQLite file, the test lot's
model, FAST_PARAMS): the bearings to screen are the test lot's, each measured on the path the
sequential rule takes and copied under new serials up to ``--bearings``, posted as one lot
zip. Side by side, alternating rounds:

- the ``screen`` job of the lot with its sequential plan (each bearing's call made and
  stored, ``app.lots.sequential_verdicts``) against the same lot on the fixed plan;
- the lot page's sequential section as it is now (every bearing counted, the calls read from
  the screening's ``sequential_json`` columns, a page of 100 shown) against what a view cost
  before (the rule replayed on the recordings of the first 300 bearings, as each request did);
- the ``sequential`` job that prepares the plan with Wald's thresholds against the one that
  also calibrates them (``thresholds: calibrated``, 8 simulations of 2 x 400 bearings).
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.auth.service import create_token  # noqa: E402
from app.core.db import session_scope  # noqa: E402
from app.core.settings import Settings  # noqa: E402
from app.lots import sequential  # noqa: E402
from app.lots.service import get_lot  # noqa: E402
from app.main import create_app  # noqa: E402
from app.pages.sequential import lot_sequential  # noqa: E402
from app.simulation import FAST_PARAMS, SimulatedLot, lot_zip_bytes, make_test_lot  # noqa: E402
from app.simulation.rig import references_only, rig_bearings  # noqa: E402
from benchmarks.perfdoc import machine, replace_section  # noqa: E402
from engine.dynamics import params_to_json  # noqa: E402

CODE = "BENCH-SEQ"
RATES = {"false_accept_rate": 0.01, "false_reject_rate": 0.05}
OLD_SHOWN = 300
"""Bearings the section replayed per request before the calls were stored."""


def _job(c: TestClient, qa: dict[str, str], r: Any) -> float:
    """Wait for the job ``r`` started; its run time in the worker [s] (started -> finished)."""
    assert r.status_code == 202, r.text
    job = r.json()
    while job["status"] not in ("done", "failed"):
        time.sleep(0.05)
        job = c.get(f"/api/v1/jobs/{job['id']}", headers=qa).json()
    assert job["status"] == "done", job
    start, end = (dt.datetime.fromisoformat(job[k]) for k in ("started_at", "finished_at"))
    return (end - start).total_seconds()


def _set_up(c: TestClient, qa: dict[str, str], n: int) -> int:
    """The lot opted in, its references, and ``n`` bearings on the rule's paths; their count."""
    lot = make_test_lot(4, 4, 3, 2, repeats=2, seed=3)
    design = c.post("/api/v1/designs", json={"params": params_to_json(FAST_PARAMS)}, headers=qa)
    c.post("/api/v1/lots", json={"code": CODE, "design_id": design.json()["id"]}, headers=qa)
    zip_refs = lot_zip_bytes(references_only(lot), fmt="f32")
    _job(c, qa, c.post(f"/api/v1/lots/{CODE}/uploads", content=zip_refs,
                       headers=qa | {"Content-Type": "application/zip"}))  # fmt: skip
    _job(c, qa, c.put(f"/api/v1/lots/{CODE}/criterion", json={"source": "references"}, headers=qa))
    _job(c, qa, c.put(f"/api/v1/lots/{CODE}/sequential", json=RATES, headers=qa))
    paths = _paths(c, lot)
    copies = max(1, n // len(paths))
    bearings, recordings = [], []
    for serial, path in paths.items():
        for k in range(copies):
            bearings.append(replace(lot.bearing(serial), serial=f"{serial}-{k:05d}"))
            recordings += [replace(r, serial=f"{serial}-{k:05d}") for r in path]
    big = replace(lot, bearings=bearings, recordings=recordings)
    _job(c, qa, c.post(f"/api/v1/lots/{CODE}/uploads", content=lot_zip_bytes(big, fmt="f32"),
                       headers=qa | {"Content-Type": "application/zip"}))  # fmt: skip
    return len(bearings)


def _paths(c: TestClient, lot: SimulatedLot) -> dict[str, list[Any]]:
    """Each bearing to screen's recordings in the order the rule asks for them."""
    app = c.app
    with session_scope(app.state.sessionmaker, read_only=True) as s:  # type: ignore[attr-defined]
        row = get_lot(s, CODE)
        model = sequential.prepared(s, row, sequential.plan_of(s, row))  # type: ignore[arg-type]
    ms = {(m.serial, m.speed_rpm, m.repeat): m for m in lot.measurements()}
    recs = {(r.serial, r.speed_rpm, r.repeat): r for r in lot.recordings}
    out = {}
    for serial in rig_bearings(lot):
        taken, path = [], []
        while (step := sequential.rule_step_of(model, taken, CODE, serial)).action != "done":
            key = (serial, step.speed_rpm, step.repeat)
            taken.append(ms[key])
            path.append(recs[key])
        out[serial] = path
    return out


def _old_view(c: TestClient) -> float:
    """What a view cost before: the rule replayed on the first 300 bearings' recordings [s]."""
    app = c.app
    data_dir = app.state.settings.resolved_data_dir  # type: ignore[attr-defined]
    t0 = time.perf_counter()
    with session_scope(app.state.sessionmaker, read_only=True) as s:  # type: ignore[attr-defined]
        row = get_lot(s, CODE)
        model = sequential.prepared(s, row, sequential.plan_of(s, row))  # type: ignore[arg-type]
        taken: dict[str, list[Any]] = {}
        for m in sequential.measurements_so_far(s, row, data_dir):
            if m.role == "unknown":
                taken.setdefault(m.serial, []).append(m)
        for serial in list(taken)[:OLD_SHOWN]:
            sequential.rule_step_of(model, taken[serial], CODE, serial)
    return time.perf_counter() - t0


def _new_view(c: TestClient) -> tuple[float, int]:
    """The section now [s], and the bearings it counted."""
    app = c.app
    data_dir = app.state.settings.resolved_data_dir  # type: ignore[attr-defined]
    t0 = time.perf_counter()
    with session_scope(app.state.sessionmaker, read_only=True) as s:  # type: ignore[attr-defined]
        view = lot_sequential(s, CODE, data_dir)
    assert view is not None and {p["source"] for p in view["paths"]} == {"screening"}
    return time.perf_counter() - t0, int(view["totals"]["done"])


def _ms(values: list[float]) -> str:
    return f"{1000 * statistics.median(values):.0f} ms ({', '.join(f'{1000 * v:.0f}' for v in values)})"


def _s(values: list[float]) -> str:
    return f"{statistics.median(values):.2f} s ({', '.join(f'{v:.2f}' for v in values)})"


def run(n: int, rounds: int) -> str:
    """The benchmark (module docstring); its Markdown section."""
    load_start = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as d:
        data = Path(d) / "data"
        settings = Settings(data_dir=data, database_url="", workers=1, secret_key="bench",
                            max_upload_mb=200)  # fmt: skip
        with TestClient(create_app(settings)) as c:
            with session_scope(c.app.state.sessionmaker) as s:  # type: ignore[attr-defined]
                qa = {"Authorization": f"Bearer {create_token(s, role='qa', name='bench', actor='bench')[1]}"}  # fmt: skip
            n = _set_up(c, qa, n)
            screen: dict[str, list[float]] = {"sequential": [], "fixed": []}
            prepare: dict[str, list[float]] = {"wald": [], "calibrated": []}
            old, new, counted = [], [], 0
            for _ in range(rounds):
                _job(c, qa, c.put(f"/api/v1/lots/{CODE}/sequential", json=RATES, headers=qa))
                screen["sequential"].append(_job(c, qa, c.post(f"/api/v1/lots/{CODE}/screen", headers=qa)))  # fmt: skip
                for _ in range(2):
                    old.append(_old_view(c))
                    t, counted = _new_view(c)
                    new.append(t)
                c.delete(f"/api/v1/lots/{CODE}/sequential", headers=qa)
                screen["fixed"].append(_job(c, qa, c.post(f"/api/v1/lots/{CODE}/screen", headers=qa)))  # fmt: skip
                for kind in ("wald", "calibrated"):
                    body = {**RATES, "thresholds": kind}
                    prepare[kind].append(_job(c, qa, c.put(f"/api/v1/lots/{CODE}/sequential", json=body, headers=qa)))  # fmt: skip
    load_end = os.getloadavg()[0]
    seq, fixed = statistics.median(screen["sequential"]), statistics.median(screen["fixed"])
    lines = [
        "## A lot screened sequentially in the service (`benchmarks/bench_sequential_lot.py`)",
        "",
        f"Command: `.venv/bin/python benchmarks/bench_sequential_lot.py --bearings {n}`; "
        f"{rounds} alternating rounds in one process, medians (each run in brackets). Machine: "
        f"{machine()}, shared with other work (load {load_start:.1f} at the start, "
        f"{load_end:.1f} at the end: read the ratios).",
        "",
        f"A lot of {n} bearings to screen, each measured on the sequential rule's path (2 "
        "recordings: the test lot's bearings are clear), and 8 references on the fixed plan.",
        "",
        "| what | time | ratio |",
        "|---|---|---|",
        f"| `screen` job, the lot on its sequential plan (each call made and stored) | {_s(screen['sequential'])} | {seq / fixed:.2f} x |",
        f"| `screen` job, the same lot on the fixed plan | {_s(screen['fixed'])} | 1 |",
        f"| the lot page's sequential section now: all {counted} bearings counted from the stored calls, a page of 100 shown | {_ms(new)} | 1 |",
        f"| the section before: the rule replayed on the first {OLD_SHOWN} bearings per view | {_ms(old)} | {statistics.median(old) / statistics.median(new):.1f} x |",
        f"| `sequential` job, Wald's thresholds | {_s(prepare['wald'])} | 1 |",
        f"| `sequential` job, calibrated thresholds (8 x 2 x 400 simulated bearings) | {_s(prepare['calibrated'])} | {statistics.median(prepare['calibrated']) / statistics.median(prepare['wald']):.1f} x |",
        "",
        f"The calls cost the screening {1000 * (seq - fixed) / n:.1f} ms a bearing (one "
        "`engine.sequential.next_step` each; the rule has no batched replay of many bearings' "
        "recordings yet). The section's time is per view; its first view in a process also reads "
        "the screening's `sequential_json` (about 150 bytes a bearing, a tenth of the screening's "
        "JSON) and builds the plan's tables once: the first of each round's two views. The family's sweep is cached in the worker, so the `sequential` jobs here are the "
        "noise model, the tables and, when calibrated, the simulations.",
    ]  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run, print the section and (unless --quick) write it."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="200 bearings, 1 round; print only")
    ap.add_argument("--bearings", type=int, default=None, help="bearings to screen (default 1000)")
    ap.add_argument("--rounds", type=int, default=None, help="alternating rounds (default 2)")
    ap.add_argument("--write", action=argparse.BooleanOptionalAction, default=None,
                    help="write docs/PERFORMANCE.md's section (default: yes unless --quick)")  # fmt: skip
    args = ap.parse_args(argv)
    n = args.bearings or (200 if args.quick else 1000)
    text = run(n, args.rounds or (1 if args.quick else 2))
    print(text)
    if args.write if args.write is not None else not args.quick:
        replace_section("bench_sequential_lot", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
