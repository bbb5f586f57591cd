"""The lot page, report and CSV of lots of 1000 and 10 000 bearings x 12 speeds x 3 repeats:
server time, the page's render in headless Chromium, and the screening job's time.

Run from the repository root::

    .venv/bin/python benchmarks/bench_pages.py               # 100, 1000 and 10 000, writes docs/PERFORMANCE.md
    .venv/bin/python benchmarks/bench_pages.py --quick       # 100 bearings, prints only
    .venv/bin/python benchmarks/bench_pages.py --bearings 10000 --no-write

Each lot is stored in a real SQLite file as ingest leaves it: the lot and the user by the
app's own functions (``lots.create_lot``, ``auth.create_user``), then the bearings and the
recording rows (rms and features; no raw files: no page reads them) straight into the
database in a few bulk ``INSERT`` statements of the app's tables, because storing 360 000
uploads through the API would take an hour and measure ingest, not the pages. The rms curves
peak near 3800 rpm (nominal) or 4000 rpm (under-lubricated) plus scatter. The lot is screened
by the jobs' own code (``criterion`` from the references, then ``screen``, each run in this
process as a worker runs it): the screening's wall and CPU time are reported.

Then the app (``create_app``, no worker pool) answers in this process over ASGI (httpx through
Starlette's TestClient: the server's time plus microseconds of in-process transport):

- ``GET /lots/{code}`` once cold (the first view after the screening, in a process that has
  served a page before: what the screening stored for it read, the figures drawn) and
  ``--repeats`` times warm (what the process kept), then once cold as a screening stored
  before migration 0008 is viewed (nothing stored for it: the recordings counted, the whole
  JSON read), and a filtered, sorted later page of the table, and the same page of the
  paged results API (``/api/v1/lots/{code}/results/bearings``),
- ``GET /api/v1/lots/{code}/report`` (the self-contained HTML, plotly.js inlined) and
  ``/report.csv``, and ``GET /lots``.

Last, the same database is served by ``bearing-screen serve`` and Debian's chromium
(Playwright, ``executable_path``; never a downloaded browser) opens the lot page: the time
from the navigation to the figures drawn (``.main-svg`` in each) and the load event.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import resource
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import TypedDict

import numpy as np
from fastapi import FastAPI
from fastapi.testclient import TestClient
from sqlalchemy import insert, select, update
from sqlalchemy.orm import Session, sessionmaker

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.auth import service as auth  # noqa: E402
from app.core.db import make_engine, make_sessionmaker, session_scope  # noqa: E402
from app.core.migrate import upgrade  # noqa: E402
from app.core.models import Bearing, Blob, Lot, Recording, Screening, utcnow  # noqa: E402
from app.core.settings import Settings  # noqa: E402
from app.lots import service as lots  # noqa: E402
from app.main import create_app  # noqa: E402
from app.pages import service as pages  # noqa: E402
from app.simulation.demo import run_job_here as _run_job_here  # noqa: E402
from benchmarks._pages_browser import BrowserTiming, browser_render  # noqa: E402
from benchmarks.perfdoc import replace_section  # noqa: E402

DOC = ROOT / "docs" / "PERFORMANCE.md"
MARK_BEGIN, MARK_END = "<!-- bench_pages -->", "<!-- /bench_pages -->"
SPEEDS = np.arange(3450.0, 4551.0, 100.0)  # 12 set points around both peaks
REPEATS = 3
CHUNK = 20_000  # rows an INSERT statement
USER, PASSWORD = "bench", "bench-password"


def log(msg: str) -> None:
    """Print ``msg`` to stderr, marked as this benchmark's."""
    print(f"[bench_pages {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def lot_code(n_bearings: int) -> str:
    """The benchmark lot's code."""
    return f"BENCH-{n_bearings}"


def lot_roles(n_bearings: int) -> tuple[list[str], list[float | None]]:
    """Role and grease fraction per bearing: 2 % nominal and 2 % under-lubricated references."""
    n_ref = max(2, n_bearings // 50)
    roles = (["reference"] * (2 * n_ref)) + ["unknown"] * (n_bearings - 2 * n_ref)
    grease = [1.0] * n_ref + [0.5] * n_ref + [None] * (n_bearings - 2 * n_ref)
    return roles, grease


def add_bearings(
    session: Session, lot_id: int, roles: list[str], grease: list[float | None]
) -> list[int]:
    """Insert bearings S00000, S00001, ... of the lot in one statement; their ids in order."""
    now = utcnow()
    session.execute(
        insert(Bearing),
        [
            {
                "lot_id": lot_id,
                "serial": f"S{i:05d}",
                "role": role,
                "grease_fraction": grease[i],
                "created_at": now,
                "created_by": "cli:bench",
            }
            for i, role in enumerate(roles)
        ],
    )
    return list(
        session.scalars(select(Bearing.id).where(Bearing.lot_id == lot_id).order_by(Bearing.id))
    )


def rms_curves(grease: list[float | None], rng: np.random.Generator) -> np.ndarray:
    """Per bearing, the rms at each of SPEEDS before scatter [m/s^2], shape (n, len(SPEEDS)).

    A peak near 3800 rpm (nominal) or 4000 rpm (under-lubricated: the references with
    grease < 1 and a fifth of the unknowns), scattered by 15 rpm, and a mounting gain.
    """
    n_bearings = len(grease)
    under = np.array([g is not None and g < 1 for g in grease])
    under |= np.array([g is None for g in grease]) & (rng.random(n_bearings) < 0.2)
    peak = np.where(under, 4000.0, 3800.0) + rng.normal(0, 15, n_bearings)
    gain = np.exp(0.1 * rng.standard_normal(n_bearings))
    return gain[:, None] * (1e-3 + 1e-2 / (1 + ((SPEEDS[None, :] - peak[:, None]) / 60.0) ** 2))


def add_recordings(
    session: Session, ids: list[int], base: np.ndarray, rng: np.random.Generator
) -> None:
    """Insert REPEATS recordings per bearing and speed, rms scattered by 5 %, and their
    blobs, in statements of CHUNK rows."""
    now = utcnow()
    rms = base[:, :, None] * np.exp(0.05 * rng.standard_normal((len(ids), len(SPEEDS), REPEATS)))
    blobs: list[dict[str, object]] = []
    recs: list[dict[str, object]] = []

    def flush() -> None:
        if blobs:
            session.execute(insert(Blob), blobs)
            session.execute(insert(Recording), recs)
            blobs.clear()
            recs.clear()

    k = 0
    for i, bearing_id in enumerate(ids):
        for j, speed in enumerate(SPEEDS):
            for r in range(REPEATS):
                k += 1
                sha = f"{k:064x}"
                value = float(rms[i, j, r])
                blobs.append(
                    {
                        "sha256": sha,
                        "size_bytes": 4 * 25600,
                        "path": f"raw/{sha}",
                        "created_at": now,
                    }
                )
                recs.append(
                    {
                        "bearing_id": bearing_id,
                        "speed_rpm": float(speed),
                        "repeat": r + 1,
                        "sample_rate_hz": 25600.0,
                        "units": "m/s^2",
                        "sha256": sha,
                        "filename": f"S{i:05d}_{speed:.0f}_{r + 1}.f32",
                        "source_format": "f32",
                        "n_samples": 25600,
                        "rms_m_s2": value,
                        "rig": "rig-07",
                        "features_json": {
                            "rms_m_s2": value,
                            "crest_factor": 3.1,
                            "kurtosis": 0.1,
                            "band_velocity_rms_mm_s": {"low": 0.1, "medium": 0.2, "high": 0.05},
                        },
                        "created_at": now,
                        "created_by": "token:rig-07",
                    }
                )
                if len(recs) >= CHUNK:
                    flush()
    flush()


class JobTime(TypedDict):
    """Wall and CPU seconds of one job run in this process."""

    wall: float
    cpu: float


def run_job(factory: sessionmaker[Session], settings: Settings, job_id: int) -> JobTime:
    """Run a committed job here, as a worker does; its wall and CPU time."""
    cpu0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    _run_job_here(factory, settings, job_id)
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
    return {"wall": time.perf_counter() - t0, "cpu": cpu}


def screen_lot(factory: sessionmaker[Session], settings: Settings, code: str) -> JobTime:
    """The criterion from the references, then the screening, by the jobs' own code; the
    screening job's time."""
    with session_scope(factory) as session:
        crit = lots.start_criterion_job(
            session, code, source="references", threshold=None, actor="cli:bench"
        ).id
    run_job(factory, settings, crit)
    with session_scope(factory) as session:
        screen = lots.start_screen_job(session, code, actor="cli:bench").id
    return run_job(factory, settings, screen)


def build_lot(data_dir: Path, n_bearings: int, seed: int = 1) -> tuple[Settings, JobTime]:
    """A migrated database with one screened lot; the settings and the screening's time."""
    settings = Settings(data_dir=data_dir, database_url="", workers=1, secret_key="bench")
    upgrade(settings.resolved_database_url)
    engine = make_engine(settings.resolved_database_url)
    factory = make_sessionmaker(engine)
    rng = np.random.default_rng(seed)
    roles, grease = lot_roles(n_bearings)
    t0 = time.perf_counter()
    with session_scope(factory) as session:
        auth.create_user(session, name=USER, role="qa", password=PASSWORD, actor="cli:bench")
        lot = lots.create_lot(
            session, code=lot_code(n_bearings), design_id=None, notes="benchmark lot",
            actor="cli:bench",
        )  # fmt: skip
        ids = add_bearings(session, lot.id, roles, grease)
        add_recordings(session, ids, rms_curves(grease, rng), rng)
    log(f"{n_bearings} bearings, {n_bearings * len(SPEEDS) * REPEATS} recordings stored in "
        f"{time.perf_counter() - t0:.1f} s")  # fmt: skip
    screening = screen_lot(factory, settings, lot_code(n_bearings))
    log(f"screened in {screening['wall']:.1f} s (CPU {screening['cpu']:.1f} s)")
    engine.dispose()
    return settings, screening


Timing = tuple[float, float, int]
"""(best s, median s, response bytes) of one URL."""


def time_get(client: TestClient, url: str, repeats: int) -> tuple[float, Timing]:
    """The first GET's seconds, then (best, median) of ``repeats`` more and the size."""
    t0 = time.perf_counter()
    r = client.get(url)
    first = time.perf_counter() - t0
    assert r.status_code == 200, (url, r.status_code, r.text[:300])
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = client.get(url)
        times.append(time.perf_counter() - t0)
        assert r.status_code == 200
    return first, (min(times), statistics.median(times), len(r.content))


def legacy_first_view(app: FastAPI, client: TestClient, code: str) -> float:
    """The lot page's first view of the same screening as one stored before migration 0008
    reads it (no stored counts nor compact view: the recordings counted, the whole JSON
    read, the figures' data made from it), in the same process just after the stored one;
    the screening's stored forms are put back after."""
    factory = app.state.sessionmaker
    with session_scope(factory) as session:
        lot_id = session.scalar(select(Lot.id).where(Lot.code == code))
        row = session.scalars(
            select(Screening).where(Screening.lot_id == lot_id).order_by(Screening.id.desc())
        ).first()
        assert row is not None
        sid, kept = row.id, (row.recordings_json, row.view_json)
        row.recordings_json = row.view_json = None
    pages.forget_kept()
    t0 = time.perf_counter()
    r = client.get(f"/lots/{code}")
    seconds = time.perf_counter() - t0
    assert r.status_code == 200, r.text[:300]
    with session_scope(factory) as session:
        session.execute(
            update(Screening)
            .where(Screening.id == sid)
            .values(recordings_json=kept[0], view_json=kept[1])
        )
    pages.forget_kept()
    return seconds


class PagesRun(TypedDict):
    """What :func:`run` measured, and of what."""

    n: int
    recordings: int
    screening: JobTime
    page_first: float
    page: Timing
    legacy_first: float
    paged_first: float
    paged: Timing
    api_first: float
    api: Timing
    report_first: float
    report: Timing
    csv_first: float
    csv: Timing
    lots: Timing
    browser: BrowserTiming | None
    repeats: int
    load: float


def run(n_bearings: int, repeats: int, browser_runs: int) -> PagesRun:
    """Store and screen the lot, then time the pages; the timings and the run's facts."""
    load = os.getloadavg()[0]
    code = lot_code(n_bearings)
    tmp = Path(tempfile.mkdtemp(prefix="bench-pages-"))
    try:
        settings, screening = build_lot(tmp, n_bearings)
        app = create_app(settings, migrate=False, start_workers=False)
        with TestClient(app) as client:
            r = client.post(
                "/login", data={"username": USER, "password": PASSWORD}, follow_redirects=False
            )
            assert r.status_code == 303, r.text
            client.get(f"/lots/{code}")  # the process's first page: templates compiled
            pages.forget_kept()  # then the first view of this screening, as after it ended
            page_first, page = time_get(client, f"/lots/{code}", repeats)
            later = 2 if n_bearings >= 1000 else 1  # a fifth of the lot fails
            paged_first, paged = time_get(
                client, f"/lots/{code}?verdict=fail&sort=ratio&order=desc&page={later}", repeats
            )
            api_first, api = time_get(
                client,
                f"/api/v1/lots/{code}/results/bearings?verdict=fail&sort=ratio&order=desc"
                f"&page={later}",
                repeats,
            )
            legacy_first = legacy_first_view(app, client, code)
            report_first, report = time_get(client, f"/api/v1/lots/{code}/report", repeats)
            csv_first, csv = time_get(client, f"/api/v1/lots/{code}/report.csv", repeats)
            _, lots_page = time_get(client, "/lots", repeats)
        log(f"{n_bearings}: page {page_first:.2f} s cold ({legacy_first:.2f} s without the "
            f"stored view), {page[1]:.3f} s warm; report "
            f"{report_first:.2f} s; CSV {csv_first:.2f} s")  # fmt: skip
        browser = None
        if browser_runs:
            try:
                browser = browser_render(tmp, code, browser_runs, USER, PASSWORD)
            except Exception as exc:  # noqa: BLE001 - the server's figures stand without it
                log(f"{n_bearings}: the browser render was not measured: {exc!r}"[:300])
        if browser:
            log(f"{n_bearings}: drawn in chromium in {browser['drawn_median']:.2f} s")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {
        "n": n_bearings,
        "recordings": n_bearings * len(SPEEDS) * REPEATS,
        "screening": screening,
        "page_first": page_first,
        "page": page,
        "legacy_first": legacy_first,
        "paged_first": paged_first,
        "paged": paged,
        "api_first": api_first,
        "api": api,
        "report_first": report_first,
        "report": report,
        "csv_first": csv_first,
        "csv": csv,
        "lots": lots_page,
        "browser": browser,
        "repeats": repeats,
        "load": load,
    }


LIMITS = {"page": 1.0, "paged": 1.0, "api": 1.0, "report": 3.0, "csv": 3.0, "lots": 1.0}
"""Seconds each GET must stay under; the browser's drawing 2 s, the screening 60 s."""


def _ms(seconds: float) -> str:
    return f"{1000 * seconds:.0f}"


NAMES = {
    "page": "`/lots/{code}` (the page: figures, first 100 rows)",
    "paged": "`/lots/{code}?verdict=fail&sort=ratio&order=desc&page=2`",
    "api": "`/api/v1/lots/{code}/results/bearings?verdict=fail&sort=ratio&order=desc&page=2`",
    "report": "`/api/v1/lots/{code}/report` (HTML, plotly.js inlined)",
    "csv": "`/api/v1/lots/{code}/report.csv`",
}
"""The timed GETs, as the section's table names them."""


def _server_rows(runs: list[PagesRun]) -> list[str]:
    """The rows of the section's table of GETs."""
    lines = []
    for r in runs:
        for key, name in NAMES.items():
            first = r[f"{key}_first"]  # type: ignore[literal-required]
            best, med, size = r[key]  # type: ignore[literal-required]
            ok = "yes" if max(first, med) < LIMITS[key] else "**no**"
            lines.append(
                f"| {r['n']} | {name} | {_ms(first)} | {_ms(best)} | {_ms(med)} | "
                f"{size / 1e6:.2f} | < {LIMITS[key]:g} s: {ok} |"
            )
            if key == "page":
                lines.append(
                    f"| {r['n']} | the same, a screening stored before migration 0008 | "
                    f"{_ms(r['legacy_first'])} ({r['legacy_first'] / r['page_first']:.1f} x) | "
                    "| | | |"
                )
        best, med, size = r["lots"]
        lines.append(f"| {r['n']} | `/lots` | | {_ms(best)} | {_ms(med)} | {size / 1e6:.2f} | |")
    return lines


def section(runs: list[PagesRun]) -> str:
    """The Markdown of this benchmark's section."""
    head = runs[0]
    lines = [
        "## Lot page, report, CSV and screening of big lots (`benchmarks/bench_pages.py`)",
        "",
        "```",
        ".venv/bin/python benchmarks/bench_pages.py   # 100, 1000 and 10 000 bearings",
        "```",
        "",
        f"Lots of {', '.join(str(r['n']) for r in runs)} bearings x {len(SPEEDS)} speeds x "
        f"{REPEATS} repeats in SQLite, stored in bulk and screened by the jobs' own code; each "
        "GET over in-process ASGI: the first after the screening (cold: what the screening "
        "stored for its first view read, the lot's recordings as it counted them and the "
        "compact form of its table and figures' data, the figures drawn) and, warm, the best "
        f"and median of {head['repeats']} more (what the process keeps: a stored screening "
        "never changes, a recording is only ever added). Beside it, in the same process just "
        "after, the first view of the same screening as one stored before migration 0008 "
        "(nothing stored for it: the recordings counted, the whole JSON read, the figures' data "
        "and the table made from it). "
        f"{dt.date.today().isoformat()}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()}; load average "
        + ", ".join(f"{r['load']:.1f}" for r in runs)
        + " at the start of each lot (above about 1 on these 2 cores, other work shared the "
        "machine and lengthened every time here).",
        "",
        "| lot | what | cold [ms] | warm best [ms] | warm median [ms] | size [MB] | limit |",
        "| --- | --- | ---: | ---: | ---: | ---: | --- |",
    ]
    lines += _server_rows(runs)
    lines += [
        "",
        "| lot | screening job: wall [s] | CPU [s] | wall under 60 s | chromium: page drawn, "
        "best / median [ms] | load event, median [ms] | rows in the table |",
        "| --- | ---: | ---: | --- | ---: | ---: | ---: |",
    ]
    base = head["browser"]["drawn_median"] if head["browser"] else None
    for r in runs:
        sc, b = r["screening"], r["browser"]
        drawn = f"{_ms(b['drawn_best'])} / {_ms(b['drawn_median'])}" if b else "not measured"
        if b and base:
            drawn += f" ({b['drawn_median'] / base:.2f} x the {head['n']}-bearing lot's)"
        lines.append(
            f"| {r['n']} | {sc['wall']:.1f} | {sc['cpu']:.1f} | "
            f"{'yes' if sc['wall'] < 60 else '**no**'} | {drawn} | "
            f"{_ms(b['load_median']) if b else ''} | {b['rows'] if b else ''} |"
        )
    lines += [
        "",
        "Chromium: Debian's, headless (tests/browser's flags), 1366 x 900, logged in, the page "
        "opened once first; then from the navigation to the three main figures drawn (an SVG "
        f"in each), {head['browser']['runs'] if head['browser'] else 0} runs. The table is paged "
        "on the server (100 rows a page by default, 10 to 500), searched, filtered and sorted "
        "over the whole lot there; the figures aggregate (box statistics per group and speed; "
        "above 2000 bearings R and k/k_b are boxes per group too, not a marker per bearing). "
        "The report's size is mostly plotly.js (4.8 MB), inlined so that it opens offline; "
        "it keeps the whole table (it is the lot's record).",
        "",
    ]
    return "\n".join(lines)


def write_section(text: str) -> None:
    """Replace this benchmark's section of docs/PERFORMANCE.md."""
    replace_section("bench_pages", text)


def main(argv: list[str] | None = None) -> int:
    """Run, print the section and (unless --quick) write it; 1 when a limit was missed."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="100 bearings; print only")
    ap.add_argument(
        "--bearings", type=int, nargs="+", default=None, help="lot sizes (default 100 1000 10000)"
    )
    ap.add_argument("--repeats", type=int, default=5, help="warm requests per URL")
    ap.add_argument("--browser-runs", type=int, default=3, help="chromium runs (0: none)")
    ap.add_argument(
        "--write",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="write docs/PERFORMANCE.md's section (default: yes unless --quick)",
    )
    args = ap.parse_args(argv)
    sizes = args.bearings or ([100] if args.quick else [100, 1000, 10_000])
    runs = [run(n, args.repeats, args.browser_runs) for n in sizes]
    text = section(runs)
    print(text)
    if args.write if args.write is not None else not args.quick:
        write_section(text)
        log(f"wrote {DOC}")
    missed = [
        (r["n"], key)
        for r in runs
        for key in ("page", "paged", "api", "report", "csv")
        if max(r[f"{key}_first"], r[key][1]) >= LIMITS[key]  # type: ignore[literal-required]
    ]
    missed += [(r["n"], "screening") for r in runs if r["screening"]["wall"] >= 60]
    missed += [
        (r["n"], "browser") for r in runs if r["browser"] and r["browser"]["drawn_median"] >= 2
    ]
    if missed:
        log(f"over the limit: {missed}")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
