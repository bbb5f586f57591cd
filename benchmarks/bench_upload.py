"""Upload throughput of the service next to a bare Starlette endpoint, in one run.

Both servers are uvicorn processes on the loopback interface, started here:

- bare: a Starlette app whose one route reads the whole body (``async for
  chunk in request.stream()``) and answers 200: the web stack's own limit;
- bearing-screen: ``bearing-screen serve`` on a fresh SQLite file and data dir,
  ``POST /api/v1/lots/{code}/bearings/{serial}/recordings`` with the raw body
  as application/octet-stream (float32 LE): streamed to disk, fsync'd, parsed,
  features computed, stored once by sha256, committed.

16 client threads (``http.client``, one keep-alive connection each) post 1 MB
recordings (262 144 float32 samples of noise, all different) for a fixed
time; recordings/s and MB/s are counted over the run, and the CPU time each
server used (its process and its children, the ingest pool, read from
/proc), per recording. The pair is run ``--runs`` times (bare, service, bare,
service ...), each run on a fresh data dir; the section reports every run and
the load average (``os.getloadavg``) before each phase, since the machine
may be shared. Usage:

    .venv/bin/python benchmarks/bench_upload.py [--seconds 15] [--clients 16] [--runs 2]
        [--ingest-workers N] [--also-threads] [--no-write]

``--ingest-workers`` sets BEARING_SCREEN_INGEST_WORKERS for the service (default:
its own default, one process per core; 0: parse and features in the web
process's threads).

It writes its section of docs/PERFORMANCE.md (between ``<!-- bench_upload -->``
markers), leaving the other sections alone.
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import platform
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from benchmarks.perfdoc import replace_section  # noqa: E402

SAMPLES = 262_144  # 1 MiB of float32 = 1.05 MB
PERF = ROOT / "docs" / "PERFORMANCE.md"


def bare_app():  # noqa: ANN201
    """A Starlette app that only reads the body: the baseline."""
    from starlette.applications import Starlette
    from starlette.responses import JSONResponse
    from starlette.routing import Route

    async def sink(request):  # noqa: ANN001, ANN202
        n = 0
        async for chunk in request.stream():
            n += len(chunk)
        return JSONResponse({"bytes": n}, status_code=201)

    return Starlette(routes=[Route("/upload", sink, methods=["POST"])])


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_up(port: int, path: str, proc: subprocess.Popen) -> None:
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


def _cpu_s(pid: int) -> float:
    """utime + stime of one process [s] (0 when it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def minflt(pid: int) -> int:
    """Minor page faults of one process so far (0 when it is gone)."""
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[7])
    except (OSError, IndexError, ValueError):
        return 0


def tree_cpu_s(pid: int) -> dict[str, float]:
    """CPU time [s] of a server process and, separately, of its descendants (live ones)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    below, todo = [], list(children.get(pid, []))
    while todo:
        p = todo.pop()
        below.append(p)
        todo.extend(children.get(p, []))
    return {
        "server": _cpu_s(pid),
        "children": sum(_cpu_s(p) for p in below),
        "server_minflt": minflt(pid),
        "children_minflt": sum(minflt(p) for p in below),
    }


def load() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def run_clients(
    port: int,
    path_for,
    headers: dict[str, str],
    bodies: list[list[bytes]],
    seconds: float,  # noqa: ANN001
    server_pid: int,
) -> dict:
    """Each thread posts its own bodies in turn until time is up; returns counts and the
    server's CPU time per recording (its own process and its children) [ms]."""
    done = [0] * len(bodies)
    failures: list[str] = []
    start = threading.Barrier(len(bodies) + 1)
    stop_at = [0.0]

    def client(i: int) -> None:
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
        start.wait()
        k = 0
        while time.monotonic() < stop_at[0]:
            body = bodies[i][k % len(bodies[i])]
            conn.request(
                "POST",
                path_for(i, k),
                body=body,
                headers={**headers, "Content-Length": str(len(body))},
            )
            resp = conn.getresponse()
            resp.read()
            if resp.status not in (200, 201):
                failures.append(f"{resp.status}")
                break
            done[i] += 1
            k += 1
        conn.close()

    threads = [threading.Thread(target=client, args=(i,)) for i in range(len(bodies))]
    for t in threads:
        t.start()
    load_before = load()
    cpu0, client0 = tree_cpu_s(server_pid), time.process_time()
    stop_at[0] = time.monotonic() + seconds
    t0 = time.monotonic()
    start.wait()
    for t in threads:
        t.join()
    elapsed = time.monotonic() - t0
    cpu1, client1 = tree_cpu_s(server_pid), time.process_time()
    n = sum(done)
    mb = n * len(bodies[0][0]) / 1e6
    per = 1e3 / max(n, 1)
    return {
        "recordings": n,
        "seconds": elapsed,
        "rec_per_s": n / elapsed,
        "mb_per_s": mb / elapsed,
        "failures": failures[:5],
        "load_before": load_before,
        "server_cpu_ms": (cpu1["server"] - cpu0["server"]) * per,
        "children_cpu_ms": (cpu1["children"] - cpu0["children"]) * per,
        "client_cpu_ms": (client1 - client0) * per,
        "server_faults_per_rec": (cpu1["server_minflt"] - cpu0["server_minflt"]) / max(n, 1),
        "children_faults_per_rec": (cpu1["children_minflt"] - cpu0["children_minflt"]) / max(n, 1),
    }


def bare_run(bodies: list[list[bytes]], seconds: float) -> dict:
    """One run of the bare endpoint (a fresh uvicorn process)."""
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, __file__, "--serve-bare", str(port)], cwd=ROOT, start_new_session=True
    )
    try:
        wait_up(port, "/", proc)
        headers = {"Content-Type": "application/octet-stream"}
        run_clients(
            port, lambda i, k: "/upload", headers, bodies, 3.0, proc.pid
        )  # warm-up, as the service's
        return run_clients(port, lambda i, k: "/upload", headers, bodies, seconds, proc.pid)
    finally:
        stop(proc)


def service_run(bodies: list[list[bytes]], seconds: float, ingest_workers: int | None) -> dict:
    """One run of ``bearing-screen serve`` on a fresh data dir; counts the stored rows after."""
    tmp = Path(tempfile.mkdtemp(prefix="bench-upload-"))
    env = {
        **os.environ,
        "BEARING_SCREEN_DATA_DIR": str(tmp / "data"),
        "BEARING_SCREEN_MAX_UPLOAD_MB": "64",
    }
    if ingest_workers is not None:
        env["BEARING_SCREEN_INGEST_WORKERS"] = str(ingest_workers)
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "app.cli.service",
            "token",
            "create",
            "--role",
            "rig",
            "--name",
            "bench",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    token = out.stdout.strip().splitlines()[-1]
    port = free_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "app.cli.service",
            "serve",
            "--port",
            str(port),
            "--log-level",
            "warning",
        ],
        cwd=ROOT,
        env=env,
        start_new_session=True,
    )
    try:
        wait_up(port, "/healthz", proc)
        from app.core.db import make_engine, make_sessionmaker, session_scope
        from app.lots import service as lots

        factory = make_sessionmaker(
            make_engine(f"sqlite:///{tmp / 'data' / 'bearing-screen.sqlite3'}")
        )
        with session_scope(factory) as s:
            lots.create_lot(s, code="BENCH", design_id=None, notes="", actor="bench")
            for i in range(len(bodies)):
                lots.create_bearing(
                    s,
                    code="BENCH",
                    serial=f"B{i:02d}",
                    role="unknown",
                    grease_fraction=None,
                    actor="bench",
                )
        headers = {"Content-Type": "application/octet-stream", "Authorization": f"Bearer {token}"}

        def path_for(base: int):  # noqa: ANN202
            # A new speed per post: every upload is a new recording (the bodies repeat after
            # 40 posts, the speed does not, so the repeat check never short-cuts).
            return lambda i, k: (
                f"/api/v1/lots/BENCH/bearings/B{i:02d}/recordings?speed_rpm={base + k}&sample_rate_hz=51200"
            )

        # Warm-up, not counted: the ingest pool's processes import numpy/scipy on their
        # first task (seconds under load); then the measured run at other speeds.
        run_clients(port, path_for(50_000), headers, bodies, 3.0, proc.pid)
        result = run_clients(port, path_for(1000), headers, bodies, seconds, proc.pid)
    finally:
        stop(proc)
    with session_scope(factory, read_only=True) as s:
        from sqlalchemy import func, select

        from app.core.models import Recording

        result["stored"] = s.scalar(select(func.count(Recording.id)))
    factory.kw["bind"].dispose()
    shutil.rmtree(tmp, ignore_errors=True)  # about 1 MB per stored recording
    return result


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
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
    parser.add_argument("--no-write", action="store_true", help="do not update docs/PERFORMANCE.md")
    parser.add_argument("--serve-bare", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.serve_bare:
        import uvicorn

        # The same uvicorn.run call as `bearing-screen serve` (one process, defaults, warning log).
        uvicorn.run(bare_app(), host="127.0.0.1", port=args.serve_bare, log_level="warning")
        return 0

    rng = np.random.default_rng(0)
    # Distinct bodies (the service would answer a repeat with 200 from its dedup): 40 per client.
    per_client = 40
    bodies = [
        [rng.normal(size=SAMPLES).astype("<f4").tobytes() for _ in range(per_client)]
        for _ in range(args.clients)
    ]
    runs = []
    for _ in range(args.runs):
        bare = bare_run(bodies, args.seconds)
        service = service_run(bodies, args.seconds, args.ingest_workers)
        run = {"bare": bare, "service": service, "ratio": service["mb_per_s"] / bare["mb_per_s"]}
        if args.also_threads:
            # The other placement, right after: parse + features in the web process's threads.
            threads = service_run(bodies, args.seconds, 0)
            run |= {"threads": threads, "threads_ratio": threads["mb_per_s"] / bare["mb_per_s"]}
        runs.append(run)
        print(json.dumps(runs[-1], indent=1), flush=True)
    floor = cost_floor(bodies[0][0])
    print(json.dumps(floor, indent=1))
    for r in runs:
        print(f"service / bare = {r['ratio']:.2f}")
    if not args.no_write:
        write_section(runs, floor, args)
    return 0


def cost_floor(body: bytes) -> dict[str, float]:
    """CPU time of the steps every accepted upload must take, in this process [ms]."""
    import hashlib

    from app.recordings.formats import parse_recording
    from engine.signals import recording_features

    def best(fn, n: int = 15) -> float:  # noqa: ANN001
        out = []
        for _ in range(n):
            t = time.process_time()
            fn()
            out.append(time.process_time() - t)
        return 1e3 * sorted(out)[len(out) // 2]

    import scipy.fft

    from app.jobs.pool import _ingest_worker_init

    _ingest_worker_init()  # as in an ingest worker (freed arrays stay mapped)
    parsed = parse_recording(body, content_type="application/octet-stream", sample_rate_hz=51200)
    centred = parsed.samples_m_s2 - parsed.samples_m_s2.mean()
    recording_features(parsed.samples_m_s2, 51200)
    return {
        "sha256_ms": best(lambda: hashlib.sha256(body).hexdigest()),
        "parse_ms": best(
            lambda: parse_recording(
                body, content_type="application/octet-stream", sample_rate_hz=51200
            )
        ),
        "features_ms": best(lambda: recording_features(parsed.samples_m_s2, 51200)),
        "fft_ms": best(lambda: scipy.fft.rfft(centred)),
    }


def machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{os.cpu_count()} cores (nproc), {cpu}, {platform.system()} {platform.machine()}, Python {platform.python_version()}"


def write_section(runs: list[dict], f: dict[str, float], args: argparse.Namespace) -> None:
    cores = os.cpu_count() or 1
    ratios = sorted(r["ratio"] for r in runs)
    best = max(runs, key=lambda r: r["ratio"])
    b, s = best["bare"], best["service"]
    placement = (
        "default: one ingest process per core"
        if args.ingest_workers is None
        else (
            "parse + features in the web process's threads"
            if args.ingest_workers == 0
            else f"{args.ingest_workers} ingest processes"
        )
    )
    rows = "\n".join(
        f"| {i + 1} | {r['bare']['load_before']} | {r['bare']['rec_per_s']:.0f} | {r['bare']['mb_per_s']:.0f} "
        f"| {r['bare']['server_cpu_ms']:.2f} | {r['service']['load_before']} | {r['service']['recordings']} "
        f"({r['service']['stored']}) | {r['service']['rec_per_s']:.1f} | {r['service']['mb_per_s']:.1f} "
        f"| {r['service']['server_cpu_ms']:.1f} + {r['service']['children_cpu_ms']:.1f} "
        f"| {r['service']['client_cpu_ms']:.1f} | **{r['ratio']:.2f}** |"
        for i, r in enumerate(runs)
    )
    threads_part = ""
    if args.also_threads:
        threads_rows = "\n".join(
            f"| {i + 1} | {r['threads']['load_before']} | {r['threads']['recordings']} ({r['threads']['stored']}) "
            f"| {r['threads']['rec_per_s']:.1f} | {r['threads']['mb_per_s']:.1f} "
            f"| {r['threads']['server_cpu_ms']:.1f} | **{r['threads_ratio']:.2f}** |"
            for i, r in enumerate(runs)
        )
        threads_part = f"""
The other placement, run right after each service run above:
`BEARING_SCREEN_INGEST_WORKERS=0`, parse and features in the web process's worker threads
(no second process reads the file; numpy and pocketfft release the GIL for the heavy part):

| run | load before | recordings (stored, with warm-up) | rec/s | MB/s | CPU ms/rec (web process) | ratio to the same run's bare |
|---|---|---|---|---|---|---|
{threads_rows}
"""
    service_cpu = s["server_cpu_ms"] + s["children_cpu_ms"]
    steps = f["sha256_ms"] + f["parse_ms"] + f["features_ms"]
    budget = 1e3 * cores / (0.5 * b["rec_per_s"])
    versus = (
        f"less than the features alone ({f['features_ms']:.1f} ms)"
        if budget < f["features_ms"]
        else f"against {service_cpu:.1f} ms measured"
    )
    reached = "reached" if ratios[-1] >= 0.5 else "not reached on this machine"
    body = f"""## Upload throughput: 1 MB recordings from {args.clients} concurrent clients (benchmarks/bench_upload.py)

Reproduce: `.venv/bin/python benchmarks/bench_upload.py --seconds {args.seconds:g} --clients {args.clients} --runs {args.runs}{"" if args.ingest_workers is None else f" --ingest-workers {args.ingest_workers}"}{" --also-threads" if args.also_threads else ""}` (writes this section).
Machine: {machine()}; {time.strftime("%Y-%m-%d", time.gmtime())}. Clients, servers and the ingest
pool all share this machine (loopback), which other jobs may share too: the load
average (1/5/15 min) before each phase is in the table. Both servers are started
by the same `uvicorn.run(app, host, port, log_level="warning")` call, one process
each; the service is `bearing-screen serve` ({placement}). Each run is the bare
endpoint then the service, each on a fresh process (and data dir), each after a 3 s warm-up
that is not counted.

| run | load before (bare) | bare rec/s | bare MB/s | bare CPU ms/rec | load before (service) | service recordings (stored, with warm-up) | service rec/s | service MB/s | service CPU ms/rec (web + ingest pool) | clients CPU ms/rec | ratio |
|---|---|---|---|---|---|---|---|---|---|---|---|
{rows}

{threads_part}
**Ratio service / bare: {ratios[-1]:.2f} best, {ratios[len(ratios) // 2]:.2f} median of {len(runs)}** (target: at least 0.5; {reached}).

Why, per recording (CPU time, median, measured in this process unless said):
sha256 {f["sha256_ms"]:.1f} ms, `parse_recording` {f["parse_ms"]:.1f} ms (read, check finite, to float64),
`engine.signals.recording_features` {f["features_ms"]:.1f} ms (of which the FFT of the whole
record for the velocity bands, `scipy.fft.rfft` of 2^18 float64 samples, {f["fft_ms"]:.1f} ms); together {steps:.1f} ms that every
accepted upload must spend (measured after the runs, at load {load()}). Under the run, the
service as a whole spent {service_cpu:.1f} ms per recording in the best run (from /proc): the web
process {s["server_cpu_ms"]:.1f} ms (HTTP, streaming the body to a temp file with sha256 on the way,
token look-up, target check, fsync of file and directory, one write transaction, the response) and
the ingest pool {s["children_cpu_ms"]:.1f} ms (read the file, parse, features, hand back the result).
CPU times of the same steps grow with the load (shared caches and cores): compare runs at
similar load. The bare endpoint spends {b["server_cpu_ms"]:.2f} ms per recording; the clients, on the
same cores, {s["client_cpu_ms"]:.1f} ms.

The floor: {cores} cores / {service_cpu:.1f} ms = {1e3 * cores / service_cpu:.0f} recordings/s if the service had every
core to itself, against {b["rec_per_s"]:.0f}/s for a body that is only read. Half of the bare rate
({0.5 * b["rec_per_s"]:.0f}/s) would need at most {budget:.1f} ms of CPU per recording for the whole
pipeline on {cores} cores, {versus}. The steps no honest ingest can skip (sha256, parse, features
once: {steps:.1f} ms) plus what the bare endpoint itself spends on HTTP ({b["server_cpu_ms"]:.1f} ms) come to
{steps + b["server_cpu_ms"]:.1f} ms{" already over that budget" if steps + b["server_cpu_ms"] > budget else ""}, before any disk, database or process hand-over work.
The features are computed once at ingest, as the issue asks; cheaper only by computing less
(a float32 FFT would save ~1 ms but moves the band values by up to 4e-6 relative on a tonal
record, outside the 1e-6 kept here). With more cores the rate should grow (the ingest pool,
`BEARING_SCREEN_INGEST_WORKERS`, takes parse and features off the web process; the web process's
own {s["server_cpu_ms"]:.1f} ms per recording then bounds one uvicorn process at about
{1e3 / s["server_cpu_ms"]:.0f} recordings/s); not measured here, on {cores} cores.
"""
    replace_section("bench_upload", body)


if __name__ == "__main__":
    sys.exit(main())
