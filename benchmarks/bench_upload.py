"""Upload throughput of the service against its compute limit, measured in one run.

The compute limit is what the machine's cores could store if they did only the work
every accepted recording needs, each step measured in this run: sha256 of the body,
``parse_recording``, ``engine.signals.recording_features`` (in this process), and the
HTTP of a bare endpoint that only reads the body (a uvicorn process started here,
benchmarks/_upload_bare.py; its CPU per recording from /proc):

    limit [recordings/s] = cores / (sha256 + parse + features + bare HTTP) [s]

The service is ``bearing-screen serve`` on a fresh data dir, on SQLite and on PostgreSQL
(a throwaway server from Debian's binaries, tests/pg.py, with fsync and synchronous
commit on), ``POST /api/v1/lots/{code}/bearings/{serial}/recordings`` with the raw body
as application/octet-stream (float32 LE): received, parsed, features computed, fsync'd,
stored once by sha256, committed, answered. The ratio is its rate over the limit.

16 client threads (``http.client``, one keep-alive connection each) post 1 MB
recordings (262 144 float32 samples of noise, all different) for a fixed time;
recordings/s are counted over the run, and the CPU time each server used (its process
and its children, the ingest pool, read from /proc), per recording. Each run is the
bare endpoint, then the service on each database, each on a fresh process (and data
dir); the section reports every run and the load average (``os.getloadavg``) before
each phase, since the machine may be shared. Usage:

    .venv/bin/python benchmarks/bench_upload.py [--seconds 15] [--clients 16] [--runs 2]
        [--databases sqlite,postgresql] [--ingest-workers N] [--also-threads] [--no-write]
    .venv/bin/python benchmarks/bench_upload.py --quick    # 1 s, 2 clients, 1 run; prints only
    .venv/bin/python benchmarks/bench_upload.py --baseline-tree /tmp/base   # also that tree's service

``--baseline-tree`` runs, after each service run, the service of another checkout of the
project (e.g. ``git archive <commit> | tar -x -C /tmp/base``) on the same database kind,
so a change is measured side by side with what it changes, in one run.

``--ingest-workers`` sets BEARING_SCREEN_INGEST_WORKERS for the service (default:
its own default, one process per core; 0: parse and features in the web
process's threads); ``--also-threads`` adds a run with 0 after each service run.

It writes its section of docs/PERFORMANCE.md (between ``<!-- bench_upload -->``
markers; benchmarks/_upload_report.py), leaving the other sections alone.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import http.client
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy.fft
from sqlalchemy import create_engine, func, select, text
from sqlalchemy.engine import make_url

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from app.core.db import make_engine, make_sessionmaker, session_scope  # noqa: E402
from app.core.models import Recording  # noqa: E402
from app.jobs.pool import ingest_worker_init  # noqa: E402
from app.lots import service as lots  # noqa: E402
from app.recordings.formats import parse_recording  # noqa: E402
from benchmarks._procstat import cpu_seconds, descendants, load_text, minor_faults  # noqa: E402
from benchmarks._upload_report import write_section  # noqa: E402
from engine.signals import recording_features  # noqa: E402
from tests import pg  # noqa: E402  (the throwaway PostgreSQL server)

SAMPLES = 262_144  # 1 MiB of float32 = 1.05 MB
PER_CLIENT = 40  # distinct bodies per client (the service answers a repeat from its dedup)
WARM_UP_S = 3.0  # not counted, before each measured run
BARE_SERVER = Path(__file__).resolve().parent / "_upload_bare.py"
PathFor = Callable[[int, int], str]  # (client, post) -> the URL path of that post


def free_port() -> int:
    """A TCP port on the loopback interface that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_up(port: int, path: str, proc: subprocess.Popen) -> None:
    """Wait (up to 60 s) until GET ``path`` answers below 500; raise if the server died."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError("server exited early")
        try:
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=2)
            conn.request("GET", path)
            if conn.getresponse().status < 500:
                return
        except OSError:
            pass
        time.sleep(0.2)
    raise RuntimeError(f"port {port} did not answer")


def stop(proc: subprocess.Popen) -> None:
    """SIGTERM the server's process group, SIGKILL after 20 s."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def tree_cpu_s(pid: int) -> dict[str, float]:
    """CPU time [s] of a server process and, separately, of its descendants (live ones)."""
    below = descendants(pid)
    return {
        "server": cpu_seconds(pid),
        "children": sum(cpu_seconds(p) for p in below),
        "server_minflt": minor_faults(pid),
        "children_minflt": sum(minor_faults(p) for p in below),
    }


def post_until(
    port: int, path_for: PathFor, headers: dict[str, str], bodies: list[bytes], i: int,
    start: threading.Barrier, stop_at: list[float], done: list[int], failures: list[str],
) -> None:  # fmt: skip
    """Client ``i``: post its bodies in turn on one keep-alive connection until time is up."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
    start.wait()
    k = 0
    while time.monotonic() < stop_at[0]:
        body = bodies[k % len(bodies)]
        conn.request(
            "POST", path_for(i, k), body=body,
            headers={**headers, "Content-Length": str(len(body))},
        )  # fmt: skip
        resp = conn.getresponse()
        resp.read()
        if resp.status not in (200, 201):
            failures.append(f"{resp.status}")
            break
        done[i] += 1
        k += 1
    conn.close()


def per_recording(
    n: int, size: int, elapsed: float, cpu0: dict, cpu1: dict, client_s: float,
    failures: list[str], load_before: str,
) -> dict:  # fmt: skip
    """Rates over the run and the CPU ms and page faults per recording."""
    per = 1e3 / max(n, 1)
    return {
        "recordings": n,
        "seconds": elapsed,
        "rec_per_s": n / elapsed,
        "mb_per_s": n * size / 1e6 / elapsed,
        "failures": failures[:5],
        "load_before": load_before,
        "server_cpu_ms": (cpu1["server"] - cpu0["server"]) * per,
        "children_cpu_ms": (cpu1["children"] - cpu0["children"]) * per,
        "client_cpu_ms": client_s * per,
        "server_faults_per_rec": (cpu1["server_minflt"] - cpu0["server_minflt"]) / max(n, 1),
        "children_faults_per_rec": (cpu1["children_minflt"] - cpu0["children_minflt"]) / max(n, 1),
    }


def run_clients(
    port: int, path_for: PathFor, headers: dict[str, str], bodies: list[list[bytes]],
    seconds: float, server_pid: int,
) -> dict:  # fmt: skip
    """Each thread posts its own bodies in turn until time is up; returns counts and the
    server's CPU time per recording (its own process and its children) [ms]."""
    done = [0] * len(bodies)
    failures: list[str] = []
    start = threading.Barrier(len(bodies) + 1)
    stop_at = [0.0]
    threads = [
        threading.Thread(
            target=post_until,
            args=(port, path_for, headers, bodies[i], i, start, stop_at, done, failures),
        )
        for i in range(len(bodies))
    ]
    for t in threads:
        t.start()
    load_before = load_text()
    cpu0, client0 = tree_cpu_s(server_pid), time.process_time()
    stop_at[0] = time.monotonic() + seconds
    t0 = time.monotonic()
    start.wait()
    for t in threads:
        t.join()
    elapsed = time.monotonic() - t0
    cpu1, client1 = tree_cpu_s(server_pid), time.process_time()
    return per_recording(
        sum(done), len(bodies[0][0]), elapsed, cpu0, cpu1, client1 - client0, failures, load_before
    )


def bare_run(bodies: list[list[bytes]], seconds: float) -> dict:
    """One run of the bare endpoint (a fresh uvicorn process)."""
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, str(BARE_SERVER), str(port)], cwd=ROOT, start_new_session=True
    )
    try:
        wait_up(port, "/", proc)
        headers = {"Content-Type": "application/octet-stream"}
        run_clients(port, lambda i, k: "/upload", headers, bodies, WARM_UP_S, proc.pid)
        return run_clients(port, lambda i, k: "/upload", headers, bodies, seconds, proc.pid)
    finally:
        stop(proc)


def bearing_screen(*args: str) -> list[str]:
    """The command line of ``bearing-screen ARGS``: this venv's console script.

    ``python -m app.cli`` (the same entry point) where the script is not installed.
    """
    script = Path(sys.executable).with_name("bearing-screen")
    return [str(script), *args] if script.exists() else [sys.executable, "-m", "app.cli", *args]


def rig_token(env: dict[str, str], tree: Path = ROOT) -> str:
    """A new rig token for the service's database (``bearing-screen token create``)."""
    out = subprocess.run(
        bearing_screen("token", "create", "--role", "rig", "--name", "bench"),
        cwd=tree, env=env, capture_output=True, text=True, check=True,
    )  # fmt: skip
    return out.stdout.strip().splitlines()[-1]


def start_service(env: dict[str, str], port: int, tree: Path = ROOT) -> subprocess.Popen:
    """``bearing-screen serve`` on ``port``, in its own process group (to stop its pool)."""
    return subprocess.Popen(
        bearing_screen("serve", "--port", str(port), "--log-level", "warning"),
        cwd=tree, env=env, start_new_session=True,
    )  # fmt: skip


def add_bench_lot(factory: object, n_bearings: int) -> None:
    """Lot BENCH with bearings B00, B01, ... (one per client) in the service's database."""
    with session_scope(factory) as s:
        lots.create_lot(s, code="BENCH", design_id=None, notes="", actor="bench")
        for i in range(n_bearings):
            lots.create_bearing(
                s, code="BENCH", serial=f"B{i:02d}", bearing_role="unknown", grease_fraction=None,
                actor="bench",
            )  # fmt: skip


def recording_paths(base: int) -> PathFor:
    """Client i's k-th post goes to bearing B{i} at speed base + k.

    A new speed per post: every upload is a new recording (the bodies repeat after
    PER_CLIENT posts, the speed does not, so the repeat check never short-cuts).
    """
    return lambda i, k: (
        f"/api/v1/lots/BENCH/bearings/B{i:02d}/recordings?speed_rpm={base + k}&sample_rate_hz=51200"
    )


def service_env(
    data_dir: Path, ingest_workers: int | None, database_url: str = "", tree: Path = ROOT
) -> dict[str, str]:
    """The service's environment: a fresh data dir (and database), 64 MB uploads, the
    ingest placement, the code of ``tree`` first on the path."""
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(tree), os.environ.get("PYTHONPATH", "")]),
        "BEARING_SCREEN_DATA_DIR": str(data_dir),
        "BEARING_SCREEN_MAX_UPLOAD_MB": "64",
        "BEARING_SCREEN_DATABASE_URL": database_url,
    }
    if ingest_workers is not None:
        env["BEARING_SCREEN_INGEST_WORKERS"] = str(ingest_workers)
    return env


def service_run(
    bodies: list[list[bytes]], seconds: float, ingest_workers: int | None, pg_server: str = "",
    tree: Path = ROOT,
) -> dict:  # fmt: skip
    """One run of ``bearing-screen serve`` (of ``tree``'s code) on a fresh data dir (and,
    given ``pg_server``, a fresh PostgreSQL database on it); counts the stored rows after."""
    tmp = Path(tempfile.mkdtemp(prefix="bench-upload-"))
    database_url = new_pg_database(pg_server) if pg_server else ""
    env = service_env(tmp / "data", ingest_workers, database_url, tree)
    headers = {
        "Content-Type": "application/octet-stream",
        "Authorization": f"Bearer {rig_token(env, tree)}",
    }
    port = free_port()
    proc = start_service(env, port, tree)
    try:
        wait_up(port, "/healthz", proc)
        factory = make_sessionmaker(
            make_engine(database_url or f"sqlite:///{tmp / 'data' / 'bearing-screen.sqlite3'}")
        )
        add_bench_lot(factory, len(bodies))
        # Warm-up, not counted: the ingest pool's processes import numpy/scipy on their
        # first task (seconds under load); then the measured run at other speeds.
        run_clients(port, recording_paths(50_000), headers, bodies, WARM_UP_S, proc.pid)
        result = run_clients(port, recording_paths(1000), headers, bodies, seconds, proc.pid)
    finally:
        stop(proc)
    with session_scope(factory, read_only=True) as s:
        result["stored"] = s.scalar(select(func.count(Recording.id)))
    factory.kw["bind"].dispose()
    shutil.rmtree(tmp, ignore_errors=True)  # about 1 MB per stored recording
    return result


def new_pg_database(server_url: str) -> str:
    """A fresh database on the benchmark's PostgreSQL server; its URL."""
    name = f"bench_upload_{int(time.time() * 1e3)}"
    engine = create_engine(server_url, isolation_level="AUTOCOMMIT")
    with engine.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    engine.dispose()
    return make_url(server_url).set(database=name).render_as_string(hide_password=False)


def median_ms(fn: Callable[[], object], n: int = 15) -> float:
    """Median CPU time of ``n`` calls of ``fn`` [ms]."""
    out = []
    for _ in range(n):
        t = time.process_time()
        fn()
        out.append(time.process_time() - t)
    return 1e3 * sorted(out)[len(out) // 2]


def cost_floor(body: bytes) -> dict[str, float]:
    """CPU time of the steps every accepted upload must take, in this process [ms]."""
    ingest_worker_init()  # as in an ingest worker (freed arrays stay mapped)
    parsed = parse_recording(body, content_type="application/octet-stream", sample_rate_hz=51200)
    centred = parsed.samples_m_s2 - parsed.samples_m_s2.mean()
    recording_features(parsed.samples_m_s2, 51200)
    return {
        "sha256_ms": median_ms(lambda: hashlib.sha256(body).hexdigest()),
        "parse_ms": median_ms(
            lambda: parse_recording(
                body, content_type="application/octet-stream", sample_rate_hz=51200
            )
        ),
        "features_ms": median_ms(lambda: recording_features(parsed.samples_m_s2, 51200)),
        "fft_ms": median_ms(lambda: scipy.fft.rfft(centred)),
    }


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The command line; ``--quick`` is 1 s, 2 clients, 1 run, and writes nothing."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="smoke run: --seconds 1 --clients 2 --runs 1 --no-write")  # fmt: skip
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--clients", type=int, default=16)
    parser.add_argument("--runs", type=int, default=2, help="bare + service pairs (default 2)")
    parser.add_argument(
        "--ingest-workers", type=int, help="BEARING_SCREEN_INGEST_WORKERS of the service"
    )
    parser.add_argument(
        "--also-threads",
        action="store_true",
        help="after each service run, one with BEARING_SCREEN_INGEST_WORKERS=0 (features in threads)",
    )
    parser.add_argument(
        "--databases",
        default="sqlite,postgresql",
        help="the service's databases, comma-separated (default: sqlite,postgresql)",
    )
    parser.add_argument("--no-write", action="store_true", help="do not update docs/PERFORMANCE.md")
    parser.add_argument(
        "--baseline-tree",
        type=Path,
        help="another checkout of the project: its service runs after each service run",
    )
    parser.add_argument(
        "--baseline-label", default="", help="what the baseline tree is (e.g. 'main at 0aa75f0')"
    )
    args = parser.parse_args(argv)
    if args.quick:
        args.seconds, args.clients, args.runs, args.no_write = 1.0, 2, 1, True
    args.databases = [d.strip() for d in args.databases.split(",") if d.strip()]
    unknown = set(args.databases) - {"sqlite", "postgresql"}
    if unknown:
        parser.error(f"--databases: unknown {sorted(unknown)}; use sqlite and/or postgresql")
    return args


def one_run(bodies: list[list[bytes]], args: argparse.Namespace, pg_server: str) -> dict:
    """The bare endpoint, then the service on each database (and, with --also-threads,
    the service with parse and features in the web process's threads)."""
    run: dict = {
        "bare": bare_run(bodies, args.seconds), "service": {}, "threads": {}, "baseline": {},
    }  # fmt: skip
    for db in args.databases:
        server = pg_server if db == "postgresql" else ""
        run["service"][db] = service_run(bodies, args.seconds, args.ingest_workers, server)
        if args.also_threads:
            run["threads"][db] = service_run(bodies, args.seconds, 0, server)
        if args.baseline_tree:
            run["baseline"][db] = service_run(
                bodies, args.seconds, args.ingest_workers, server, args.baseline_tree.resolve()
            )
    return run


def add_limits(runs: list[dict], floor: dict[str, float], cores: int) -> None:
    """Each run's compute limit (this run's bare HTTP CPU, the measured steps) and the
    ratio of every service rate to it."""
    steps = floor["sha256_ms"] + floor["parse_ms"] + floor["features_ms"]
    for run in runs:
        necessary_ms = steps + run["bare"]["server_cpu_ms"]
        run["necessary_ms"] = necessary_ms
        run["limit"] = 1e3 * cores / necessary_ms
        for kind in ("service", "threads", "baseline"):
            for result in run.get(kind, {}).values():
                result["ratio"] = result["rec_per_s"] / run["limit"]
                spent = result["server_cpu_ms"] + result["children_cpu_ms"]
                result["cpu_ratio"] = necessary_ms / spent if spent else 0.0


def main(argv: list[str] | None = None) -> int:
    """Run, measure the necessary CPU, print the ratios and (unless --no-write) write the
    section."""
    args = parse_args(argv)
    rng = np.random.default_rng(0)
    bodies = [
        [rng.normal(size=SAMPLES).astype("<f4").tobytes() for _ in range(PER_CLIENT)]
        for _ in range(args.clients)
    ]
    cores = len(os.sched_getaffinity(0))
    with contextlib.ExitStack() as stack:
        pg_server = ""
        if "postgresql" in args.databases:
            if pg.postgres_bin_dir() is None:
                print("postgresql: skipped, initdb not found (apt-get install postgresql)")
                args.databases.remove("postgresql")
            else:
                pg_server = stack.enter_context(pg.throwaway_server(durable=True))
        runs = []
        for _ in range(args.runs):
            runs.append(one_run(bodies, args, pg_server))
            print(json.dumps(runs[-1], indent=1), flush=True)
    floor = cost_floor(bodies[0][0])
    add_limits(runs, floor, cores)
    print(json.dumps(floor, indent=1))
    for i, r in enumerate(runs):
        for kind in ("service", "threads", "baseline"):
            for db, s in r[kind].items():
                print(
                    f"run {i + 1} {kind} {db}: {s['rec_per_s']:.1f} rec/s, limit "
                    f"{r['limit']:.0f}/s ({cores} cores x {r['necessary_ms']:.2f} ms): ratio "
                    f"{s['ratio']:.2f}, CPU ratio {s['cpu_ratio']:.2f}, web + pool CPU "
                    f"{s['server_cpu_ms']:.2f} + {s['children_cpu_ms']:.2f} ms"
                )
    if not args.no_write:
        write_section(runs, floor, args, cores)
    return 0


if __name__ == "__main__":
    sys.exit(main())
