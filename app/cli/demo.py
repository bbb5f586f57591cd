"""`bearing-screen demo`: a fresh database with a screened demo lot, served with a printed login.

What it does, in order (DESIGN.md "CLI"; under a minute once packages are installed):

1. a fresh data directory (the given one, or a temp one) and its database,
   upgraded to the Alembic head;
2. a demo user (role qa) with a random password, a design (MODEL.md Table 1)
   and a lot;
3. the lot simulated by the engine in ONE batch (``app.simulation``: nominal and
   under-lubricated references, bearings to screen, two borderline ones; stiffness
   scatter in a few levels per group, damping per level, gain per bearing and
   repeat, measurement noise), written as a lot zip;
4. the zip ingested, the criterion derived from the references, and the lot
   screened, each as the job the REST API would queue, run here by the same
   worker code (``app.jobs.tasks.run_job``);
5. a simulated sweep and a calibration of the design queued for the worker
   pool, which runs them once the server is up (the design page shows them);
6. the login and the URL printed, and the app served by uvicorn.

The data directory is wiped only if an earlier demo made it (it holds the
marker file ``.bearing-screen-demo``); any other non-empty directory is refused.
"""

from __future__ import annotations

import argparse
import hashlib
import multiprocessing
import secrets
import shutil
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

MARKER = ".bearing-screen-demo"
DEMO_USER = "demo"
DEMO_LOT = "DEMO-2026-01"
DEMO_DESIGN = "608 fan bearing (MODEL.md Table 1)"
DEMO_SPEEDS_RPM = (3600.0, 3700.0, 3800.0, 3900.0, 4000.0, 4100.0, 4200.0)
SCATTER_LEVELS = 6
"""Stiffness levels per grease group (``app.simulation.Scatter.levels``): the batch stays
small whatever the lot size, while bearings still peak at different speeds."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register `demo`."""
    p = sub.add_parser(
        "demo",
        help="a screened demo lot simulated by the model, served with a printed login",
        description="Create a fresh database, simulate and screen a demo lot, print the login "
        "and serve the dashboard.",
    )
    p.add_argument(
        "--data-dir",
        type=Path,
        default=None,
        help="where the database and recordings go (default: a new temp directory); "
        "an earlier demo's directory is wiped first",
    )
    p.add_argument("--host", default="127.0.0.1", help="interface to serve on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port to serve on (default 8000)")
    p.add_argument(
        "--no-serve", action="store_true", help="set everything up, print the login, exit"
    )
    p.add_argument(
        "--bearings",
        type=int,
        default=24,
        help="bearings to screen in the demo lot (default 24; plus 2 borderline ones and "
        "12 references: 38 bearings in all)",
    )
    p.add_argument("--seed", type=int, default=2026, help="random seed of the simulated lot")
    p.set_defaults(func=demo_command)


class DemoError(Exception):
    """The demo cannot start (e.g. the data directory holds something else)."""


def prepare_data_dir(path: Path | None) -> Path:
    """A fresh, empty data directory marked as the demo's."""
    if path is None:
        path = Path(tempfile.mkdtemp(prefix="bearing-screen-demo-"))
    path = path.expanduser().resolve()
    if path.exists() and any(path.iterdir()):
        if not (path / MARKER).exists():
            raise DemoError(
                f"{path} is not empty and was not made by `bearing-screen demo`; "
                "give an empty or new directory with --data-dir"
            )
        shutil.rmtree(path)
    path.mkdir(parents=True, exist_ok=True)
    (path / MARKER).write_text("made by `bearing-screen demo`; deleted by the next demo run\n")
    return path


@dataclass
class DemoSetup:
    """What the demo made."""

    data_dir: Path
    database_url: str
    username: str
    password: str
    lot_code: str
    design_id: int
    summary: dict[str, Any]
    seconds: float


def _run_job_here(factory: Any, settings: Any, job_id: int) -> dict[str, Any]:
    """Claim a committed job and run it in this process with the worker's own code."""
    from app.core.db import session_scope
    from app.core.models import Job
    from app.jobs import service as jobs
    from app.jobs.tasks import run_job

    with session_scope(factory) as session:
        attempt = jobs.claim(session, job_id)
    if attempt is None:
        raise DemoError(f"job {job_id} was taken by someone else")
    status = run_job(
        job_id, settings.resolved_database_url, str(settings.resolved_data_dir), attempt
    )
    with session_scope(factory, read_only=True) as session:
        job = session.get(Job, job_id)
        assert job is not None
        if status != "done":
            raise DemoError(f"the demo's {job.kind} job failed: {job.error}")
        return dict(job.result_json or {})


def _say(text: str) -> None:
    print(text, flush=True)


def set_up_demo(
    data_dir: Path,
    *,
    n_unknown: int = 24,
    n_references: int = 6,
    repeats: int = 2,
    speeds_rpm: tuple[float, ...] = DEMO_SPEEDS_RPM,
    seed: int = 2026,
    workers: int | None = None,
    queue_background_jobs: bool = True,
    password: str | None = None,
    verbose: bool = True,
) -> DemoSetup:
    """Build the demo in ``data_dir`` (fresh): database, user, design, a screened lot.

    The same service functions and job code as the REST API; the simulation is one
    batch split over ``workers`` processes.
    """
    from app.auth import service as auth
    from app.core.db import make_engine, make_sessionmaker, session_scope
    from app.core.migrate import upgrade
    from app.core.models import Blob
    from app.core.settings import Settings
    from app.designs import service as designs
    from app.jobs.service import create_job
    from app.lots import service as lots
    from app.recordings.service import check_lot_zip
    from app.recordings.store import BlobStore
    from app.simulation import Scatter, lot_zip_bytes, simulate_lot
    from engine.design import design_from_json
    from engine.dynamics import default_process_count, params_from_json

    say = _say if verbose else (lambda _t: None)
    t0 = time.monotonic()
    settings = Settings(data_dir=data_dir, database_url="")
    url = settings.resolved_database_url
    upgrade(url)
    engine = make_engine(url)
    factory = make_sessionmaker(engine)
    actor = "cli:demo"
    password = password or secrets.token_urlsafe(9)
    with session_scope(factory) as session:
        user = auth.create_user(session, name=DEMO_USER, role="qa", password=password, actor=actor)
        user_actor = f"user:{user.name}"
        row = designs.create_design(
            session, name=DEMO_DESIGN, design=None, params=None, actor=actor
        )
        design_id = row.id
        design_json, params_json = row.design_json, row.params_json
        lots.create_lot(
            session,
            code=DEMO_LOT,
            design_id=design_id,
            actor=user_actor,
            notes="Simulated by the model: 6 nominal and 6 under-lubricated (grease 0.5) "
            "references, bearings to screen with 30 % under-lubricated, two borderline.",
        )
    say(f"[demo] database {url}")

    design = design_from_json(design_json)
    params = params_from_json(params_json, design)
    n_bearings = 2 * n_references + n_unknown + 2
    n_scenarios = 3 * SCATTER_LEVELS * len(speeds_rpm)
    say(
        f"[demo] simulating {n_bearings} bearings at {len(speeds_rpm)} speeds: one batch of at most "
        f"{n_scenarios} scenarios ({SCATTER_LEVELS} stiffness levels per grease group) ..."
    )
    workers = workers or default_process_count()
    last = [0.0]

    tty = sys.stdout.isatty()

    def progress(fraction: float) -> None:
        if verbose and (fraction - last[0] >= 0.1 or fraction >= 1.0):
            last[0] = fraction
            if tty:
                print(
                    f"\r[demo]   {100 * fraction:5.1f} %",
                    end="" if fraction < 1.0 else "\n",
                    flush=True,
                )
            else:
                print(f"[demo]   {100 * fraction:5.1f} %", flush=True)

    kwargs: dict[str, Any] = dict(
        speeds_rpm=speeds_rpm,
        n_nominal_refs=n_references,
        n_under_refs=n_references,
        n_unknown=n_unknown,
        n_borderline=2,
        repeats=repeats,
        seed=seed,
        scatter=Scatter(levels=SCATTER_LEVELS),
        missing=[("B0003", 4000.0)] if n_unknown >= 3 else [],
        progress=progress,
    )
    if workers > 1:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            lot = simulate_lot(design, params, executor=pool, **kwargs)
    else:
        lot = simulate_lot(design, params, **kwargs)
    say(
        f"[demo] {len(lot.recordings)} recordings of {len(lot.bearings)} bearings simulated "
        f"({time.monotonic() - t0:.1f} s)"
    )

    # The lot zip goes the way of POST /lots/{code}/uploads: checked, kept as a blob, a job.
    zip_bytes = lot_zip_bytes(lot, fmt="f32")
    zip_path = data_dir / f"{DEMO_LOT}.zip"
    zip_path.write_bytes(zip_bytes)
    summary = check_lot_zip(zip_path)
    store = BlobStore(settings.resolved_data_dir)
    sha, _new = store.put_bytes(zip_bytes)
    assert sha == hashlib.sha256(zip_bytes).hexdigest()
    with session_scope(factory) as session:
        lot_row = lots.get_lot(session, DEMO_LOT)
        if session.get(Blob, sha) is None:
            session.add(Blob(sha256=sha, size_bytes=len(zip_bytes), path=store.relative_path(sha)))
        ingest = create_job(
            session,
            "ingest_zip",
            {
                "lot": DEMO_LOT,
                "zip_sha256": sha,
                "recordings": summary["recordings"],
                "warnings": summary["warnings"],
                "filename": zip_path.name,
            },
            actor=user_actor,
            lot_id=lot_row.id,
        )
        ingest_id = ingest.id
    ingested = _run_job_here(factory, settings, ingest_id)
    say(
        f"[demo] ingested {ingested.get('recordings_created')} recordings "
        f"({time.monotonic() - t0:.1f} s)"
    )

    with session_scope(factory) as session:
        crit_id = lots.start_criterion_job(
            session, DEMO_LOT, source="references", threshold=None, actor=user_actor
        ).id
    criterion = _run_job_here(factory, settings, crit_id).get("criterion", {})
    with session_scope(factory) as session:
        screen_id = lots.start_screen_job(session, DEMO_LOT, actor=user_actor).id
    screened = _run_job_here(factory, settings, screen_id).get("summary", {})
    say(f"[demo] criterion {criterion.get('description', '')}")

    _demo_impact_test(factory, store, design_id, design, params, seed, user_actor)
    say("[demo] impact test of the fixture analysed")

    if queue_background_jobs:
        from app.reports.calibration import start_calibration_job

        with session_scope(factory) as session:
            designs.start_simulation(
                session, design_id, speeds="3456:4224:24", factors=[1.0, 1.5], actor=user_actor
            )
            start_calibration_job(session, design_id, DEMO_LOT, actor=user_actor)
    engine.dispose()
    return DemoSetup(
        data_dir=data_dir,
        database_url=url,
        username=DEMO_USER,
        password=password,
        lot_code=DEMO_LOT,
        design_id=design_id,
        summary=screened,
        seconds=time.monotonic() - t0,
    )


def tap_recording(
    natural_frequency_hz: float,
    damping_ratio: float,
    *,
    sample_rate_hz: float = 51_200.0,
    seconds: float = 0.5,
    noise: float = 0.002,
    seed: int = 0,
) -> np.ndarray:
    """A simulated impact test: a short pre-trigger, then a free decay of one mode, plus noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * sample_rate_hz)) / sample_rate_hz
    wn = 2 * np.pi * natural_frequency_hz
    wd = wn * np.sqrt(1 - damping_ratio**2)
    start = int(0.02 * sample_rate_hz)
    x = np.zeros_like(t)
    tau = t[start:] - t[start]
    x[start:] = np.exp(-damping_ratio * wn * tau) * np.sin(wd * tau)
    return (x + noise * rng.standard_normal(t.size)).astype(np.float64)


def _demo_impact_test(
    factory: Any, store: Any, design_id: int, design: Any, params: Any, seed: int, actor: str
) -> None:
    """Analyse a simulated tap on the fixture (the design page's impact-test result)."""
    import io

    from app.core.db import session_scope
    from app.core.models import Blob
    from app.designs import service as designs
    from engine.dynamics import in_phase_mode_frequency_hz

    rate = 51_200.0
    samples = tap_recording(
        in_phase_mode_frequency_hz(design, params), 0.02, sample_rate_hz=rate, seed=seed
    )
    buf = io.BytesIO()
    np.save(buf, samples)
    sha, _new = store.put_bytes(buf.getvalue())
    with session_scope(factory) as session:
        if session.get(Blob, sha) is None:
            session.add(
                Blob(sha256=sha, size_bytes=len(buf.getvalue()), path=store.relative_path(sha))
            )
            session.flush()
        designs.analyse_impact(
            session,
            design_id,
            samples_m_s2=samples,
            sample_rate_hz=rate,
            sha256=sha,
            mass_g=None,
            band_hz=None,
            actor=actor,
        )


def demo_command(args: argparse.Namespace) -> int:
    """Set up the demo, print the login and URL, serve."""
    from app.cli.service import ConfigError, load_settings
    from app.reports.wording import summary_line

    if args.bearings < 0:
        print(
            f"error: --bearings {args.bearings}: give 0 or more bearings to screen", file=sys.stderr
        )
        return 2
    try:
        # A bad BEARING_SCREEN_* variable is named before anything is made or wiped.
        load_settings(data_dir=args.data_dir or Path("."), database_url="")
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        data_dir = prepare_data_dir(args.data_dir)
        setup = set_up_demo(data_dir, n_unknown=args.bearings, seed=args.seed)
    except DemoError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    url = f"http://{args.host}:{args.port}"
    print()
    print(f"  lot {setup.lot_code}: {summary_line(setup.summary)}")
    print(f"  ready in {setup.seconds:.1f} s; data in {setup.data_dir}")
    print()
    print(f"  open      {url}/lots/{setup.lot_code}")
    print(f"  username  {setup.username}")
    print(f"  password  {setup.password}")
    print()
    if args.no_serve:
        print(
            "  (--no-serve: not serving; `bearing-screen serve` with "
            f"BEARING_SCREEN_DATA_DIR={setup.data_dir} serves it)"
        )
        return 0
    import uvicorn

    from app.core.settings import Settings
    from app.main import create_app

    settings = Settings(data_dir=setup.data_dir, database_url="")
    uvicorn.run(
        create_app(settings, migrate=False), host=args.host, port=args.port, log_level="warning"
    )
    return 0
