"""Server time of the lot page and the lot report for a lot of 1000 bearings x 12 speeds x 3 repeats.

Run from the repository root::

    .venv/bin/python benchmarks/bench_pages.py            # full run, writes docs/PERFORMANCE.md
    .venv/bin/python benchmarks/bench_pages.py --quick    # 100 bearings, prints only

The lot is stored in a real SQLite file as ingest leaves it (bearings, 36 000
recording rows with their rms and features; no raw files: neither page reads
them), with rms curves that peak near 3800 rpm (nominal) or 4000 rpm
(under-lubricated) plus scatter. It is screened by the ``screen`` job's own
code (criterion from the references, then the screening). Then the app
(``create_app``, no worker pool) answers, in this process over ASGI (httpx
through Starlette's TestClient, so the time is the server's plus a few
microseconds of in-process transport):

- ``GET /lots/{code}`` (the page: three figures from box statistics and
  medians, the 1000-row table), and
- ``GET /api/v1/lots/{code}/report`` (the self-contained HTML, plotly.js inlined),

each ``--repeats`` times after one warm-up; the best and the median are
reported, with the response sizes. Target: under one second each.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Literal, TypedDict

import numpy as np
from fastapi.testclient import TestClient
from sqlalchemy import insert
from sqlalchemy.orm import Session, sessionmaker

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.auth import service as auth  # noqa: E402
from app.core.db import make_engine, make_sessionmaker, session_scope  # noqa: E402
from app.core.migrate import upgrade  # noqa: E402
from app.core.models import Bearing, Blob, Recording, utcnow  # noqa: E402
from app.core.settings import Settings  # noqa: E402
from app.lots import service as lots  # noqa: E402
from app.main import create_app  # noqa: E402
from app.simulation.demo import run_job_here as _run_job_here  # noqa: E402
from benchmarks.perfdoc import replace_section  # noqa: E402

DOC = ROOT / "docs" / "PERFORMANCE.md"
MARK_BEGIN, MARK_END = "<!-- bench_pages -->", "<!-- /bench_pages -->"
SPEEDS = np.arange(3450.0, 4551.0, 100.0)  # 12 set points around both peaks
CODE = "BENCH-1000"


def log(msg: str) -> None:
    """Print ``msg`` to stderr, marked as this benchmark's."""
    print(f"[bench_pages] {msg}", file=sys.stderr, flush=True)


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
    return [
        b.id for b in session.query(Bearing).filter(Bearing.lot_id == lot_id).order_by(Bearing.id)
    ]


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


def recording_row(
    bearing_id: int, i: int, speed: float, repeat: int, sha: str, rms: float, now: dt.datetime
) -> dict[str, object]:
    """One Recording row as ingest leaves it (rms and features; the raw file not written)."""
    return {
        "bearing_id": bearing_id,
        "speed_rpm": float(speed),
        "repeat": repeat,
        "sample_rate_hz": 25600.0,
        "units": "m/s^2",
        "sha256": sha,
        "filename": f"S{i:05d}_{speed:.0f}_{repeat}.f32",
        "source_format": "f32",
        "n_samples": 25600,
        "rms_m_s2": rms,
        "rig": "rig-07",
        "features_json": {
            "rms_m_s2": rms,
            "crest_factor": 3.1,
            "kurtosis": 0.1,
            "band_velocity_rms_mm_s": {"low": 0.1, "medium": 0.2, "high": 0.05},
        },
        "created_at": now,
        "created_by": "token:rig-07",
    }


def add_recordings(
    session: Session, ids: list[int], base: np.ndarray, repeats: int, rng: np.random.Generator
) -> None:
    """Insert ``repeats`` recordings per bearing and speed, rms scattered by 5 %, and blobs."""
    now = utcnow()
    blobs, recs = [], []
    k = 0
    for i, bearing_id in enumerate(ids):
        for j, speed in enumerate(SPEEDS):
            for r in range(repeats):
                k += 1
                sha = f"{k:064x}"
                rms = float(base[i, j] * np.exp(0.05 * rng.standard_normal()))
                blobs.append(
                    {
                        "sha256": sha,
                        "size_bytes": 4 * 25600,
                        "path": f"raw/{sha}",
                        "created_at": now,
                    }
                )
                recs.append(recording_row(bearing_id, i, speed, r + 1, sha, rms, now))
    session.execute(insert(Blob), blobs)
    session.execute(insert(Recording), recs)


def screen_lot(factory: sessionmaker[Session], settings: Settings) -> None:
    """The criterion from the references, then the screening, by the jobs' own code."""
    with session_scope(factory) as session:
        crit = lots.start_criterion_job(
            session, CODE, source="references", threshold=None, actor="cli:bench"
        ).id
    _run_job_here(factory, settings, crit)
    with session_scope(factory) as session:
        screen = lots.start_screen_job(session, CODE, actor="cli:bench").id
    _run_job_here(factory, settings, screen)


def build_lot(
    data_dir: Path, n_bearings: int, repeats: int, seed: int = 1
) -> tuple[Settings, str, str]:
    """A migrated database with one screened lot; returns (settings, username, password)."""
    settings = Settings(data_dir=data_dir, database_url="", workers=1, secret_key="bench")
    upgrade(settings.resolved_database_url)
    engine = make_engine(settings.resolved_database_url)
    factory = make_sessionmaker(engine)
    rng = np.random.default_rng(seed)
    roles, grease = lot_roles(n_bearings)
    with session_scope(factory) as session:
        auth.create_user(
            session, name="bench", role="qa", password="bench-password", actor="cli:bench"
        )
        lot = lots.create_lot(
            session, code=CODE, design_id=None, notes="benchmark lot", actor="cli:bench"
        )
        ids = add_bearings(session, lot.id, roles, grease)
        add_recordings(session, ids, rms_curves(grease, rng), repeats, rng)
    screen_lot(factory, settings)
    engine.dispose()
    return settings, "bench", "bench-password"


Timing = tuple[float, float, int]
"""(best s, median s, response bytes) of one URL."""


class PagesRun(TypedDict):
    """What :func:`run` measured, and of what."""

    n: int
    recordings: int
    page: Timing
    report: Timing
    lots: Timing
    csv: Timing
    repeats: int
    load: float


def time_get(client: TestClient, url: str, repeats: int) -> Timing:
    """(best, median) seconds of GET url, and the response size in bytes."""
    r = client.get(url)
    assert r.status_code == 200, (url, r.status_code, r.text[:300])
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = client.get(url)
        times.append(time.perf_counter() - t0)
        assert r.status_code == 200
    return min(times), statistics.median(times), len(r.content)


def run(n_bearings: int, repeats: int) -> PagesRun:
    """Store and screen the lot, then time the pages; the timings and the run's facts."""
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        settings, user, password = build_lot(Path(tmp), n_bearings, 3)
        log(
            f"lot of {n_bearings} bearings x {len(SPEEDS)} speeds x 3 repeats stored and screened "
            f"in {time.perf_counter() - t0:.1f} s"
        )
        app = create_app(settings, migrate=False, start_workers=False)
        with TestClient(app) as client:
            r = client.post(
                "/login", data={"username": user, "password": password}, follow_redirects=False
            )
            assert r.status_code == 303, r.text
            page = time_get(client, f"/lots/{CODE}", repeats)
            report = time_get(client, f"/api/v1/lots/{CODE}/report", repeats)
            lots = time_get(client, "/lots", repeats)
            csv = time_get(client, f"/api/v1/lots/{CODE}/report.csv", repeats)
    return {
        "n": n_bearings,
        "recordings": n_bearings * len(SPEEDS) * 3,
        "page": page,
        "report": report,
        "lots": lots,
        "csv": csv,
        "repeats": repeats,
        "load": load,
    }


def section(res: PagesRun) -> str:
    """The Markdown of this benchmark's section."""

    def row(name: str, key: Literal["page", "report", "lots", "csv"]) -> str:
        best, med, size = res[key]
        verdict = "yes" if med < 1.0 else "**no**"
        return f"| {name} | {1000 * best:.0f} | {1000 * med:.0f} | {size / 1e6:.2f} | {verdict} |"

    return "\n".join(
        [
            "## Dashboard: lot page and lot report (`benchmarks/bench_pages.py`)",
            "",
            "```",
            ".venv/bin/python benchmarks/bench_pages.py",
            "```",
            "",
            f"A lot of {res['n']} bearings x {len(SPEEDS)} speeds x 3 repeats ({res['recordings']} "
            "recordings) in SQLite, screened; server time of each GET over in-process ASGI, "
            f"best and median of {res['repeats']} after a warm-up. "
            f"{dt.date.today().isoformat()}, {platform.processor() or platform.machine()}, "
            f"{os.cpu_count()} cores, Python {platform.python_version()}, load average "
            f"{res['load']:.1f} at the start (other jobs share the machine).",
            "",
            "| GET | best [ms] | median [ms] | size [MB] | under 1 s |",
            "| --- | ---: | ---: | ---: | --- |",
            row(f"`/lots/{CODE}` (page: 3 figures, {res['n']}-row table)", "page"),
            row(f"`/api/v1/lots/{CODE}/report` (self-contained HTML, plotly.js inlined)", "report"),
            row("`/lots` (the lots table)", "lots"),
            row(f"`/api/v1/lots/{CODE}/report.csv`", "csv"),
            "",
            "The figures aggregate: box statistics and medians per group and speed (a few dozen "
            "boxes, whatever the lot size) and one point per bearing for R; the report's size is "
            "mostly plotly.js (4.8 MB), inlined so that it opens offline.",
            "",
        ]
    )


def write_section(text: str) -> None:
    """Replace this benchmark's section of docs/PERFORMANCE.md."""
    replace_section("bench_pages", text)


def main(argv: list[str] | None = None) -> int:
    """Run, print the section and (unless --quick) write it; 1 when a page took 1 s or more."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="100 bearings; print only")
    ap.add_argument("--bearings", type=int, default=None, help="lot size (default 1000, quick 100)")
    ap.add_argument("--repeats", type=int, default=5, help="timed requests per page")
    ap.add_argument(
        "--write",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="write docs/PERFORMANCE.md's section (default: yes unless --quick)",
    )
    args = ap.parse_args(argv)
    n = args.bearings or (100 if args.quick else 1000)
    res = run(n, args.repeats)
    text = section(res)
    print(text)
    if args.write if args.write is not None else not args.quick:
        write_section(text)
        log(f"wrote {DOC}")
    page_med, report_med = res["page"][1], res["report"][1]
    return 0 if page_med < 1.0 and report_med < 1.0 else 1


if __name__ == "__main__":
    sys.exit(main())
