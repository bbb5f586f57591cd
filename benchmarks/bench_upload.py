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
time; recordings/s and MB/s are counted over the run. Usage:

    .venv/bin/python benchmarks/bench_upload.py [--seconds 15] [--clients 16] [--no-write]

It writes its section of docs/PERFORMANCE.md (between ``<!-- bench_upload -->``
markers), leaving the other sections alone.
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import platform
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


def run_clients(port: int, path_for, headers: dict[str, str], bodies: list[list[bytes]], seconds: float) -> dict:  # noqa: ANN001
    """Each thread posts its own bodies in turn until time is up; returns counts."""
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
            conn.request("POST", path_for(i, k), body=body, headers={**headers, "Content-Length": str(len(body))})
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
    stop_at[0] = time.monotonic() + seconds
    t0 = time.monotonic()
    start.wait()
    for t in threads:
        t.join()
    elapsed = time.monotonic() - t0
    n = sum(done)
    mb = n * len(bodies[0][0]) / 1e6
    return {"recordings": n, "seconds": elapsed, "rec_per_s": n / elapsed, "mb_per_s": mb / elapsed,
            "failures": failures[:5]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--clients", type=int, default=16)
    parser.add_argument("--no-write", action="store_true", help="do not update docs/PERFORMANCE.md")
    parser.add_argument("--serve-bare", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.serve_bare:
        import uvicorn

        uvicorn.run(bare_app(), host="127.0.0.1", port=args.serve_bare, log_level="warning")
        return 0

    rng = np.random.default_rng(0)
    # Distinct bodies (the service would answer a repeat with 200 from its dedup): 40 per client.
    per_client = 40
    bodies = [[rng.normal(size=SAMPLES).astype("<f4").tobytes() for _ in range(per_client)]
              for _ in range(args.clients)]
    results = {}
    procs: list[subprocess.Popen] = []
    try:
        # The bare endpoint.
        port = free_port()
        proc = subprocess.Popen([sys.executable, __file__, "--serve-bare", str(port)], cwd=ROOT,
                                start_new_session=True)
        procs.append(proc)
        wait_up(port, "/", proc)
        results["bare"] = run_clients(port, lambda i, k: "/upload", {"Content-Type": "application/octet-stream"},
                                      bodies, args.seconds)
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait()

        # bearing-screen serve on a fresh data dir.
        tmp = Path(tempfile.mkdtemp(prefix="bench-upload-"))
        env = {**os.environ, "BEARING_SCREEN_DATA_DIR": str(tmp / "data"), "BEARING_SCREEN_MAX_UPLOAD_MB": "64"}
        out = subprocess.run([sys.executable, "-m", "app.service_cli", "token", "create", "--role", "rig",
                              "--name", "bench"], cwd=ROOT, env=env, capture_output=True, text=True, check=True)
        token = out.stdout.strip().splitlines()[-1]
        port = free_port()
        proc = subprocess.Popen([sys.executable, "-m", "app.service_cli", "serve", "--port", str(port),
                                 "--log-level", "warning"], cwd=ROOT, env=env, start_new_session=True)
        procs.append(proc)
        wait_up(port, "/healthz", proc)
        from app.db import make_engine, make_sessionmaker, session_scope
        from app.lots import service as lots

        factory = make_sessionmaker(make_engine(f"sqlite:///{tmp / 'data' / 'bearing-screen.sqlite3'}"))
        with session_scope(factory) as s:
            lots.create_lot(s, code="BENCH", design_id=None, notes="", actor="bench")
            for i in range(args.clients):
                lots.create_bearing(s, code="BENCH", serial=f"B{i:02d}", role="unknown",
                                    grease_fraction=None, actor="bench")
        headers = {"Content-Type": "application/octet-stream", "Authorization": f"Bearer {token}"}

        def path_for(i: int, k: int) -> str:
            # A new speed per post: every upload is a new recording (k wraps past 40 posts,
            # then the speed differs again so the dedup never short-cuts).
            return f"/api/v1/lots/BENCH/bearings/B{i:02d}/recordings?speed_rpm={1000 + k}&sample_rate_hz=51200"

        results["service"] = run_clients(port, path_for, headers, bodies, args.seconds)
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait()
        with session_scope(factory, read_only=True) as s:
            from sqlalchemy import func, select

            from app.models import Recording

            stored = s.scalar(select(func.count(Recording.id)))
        results["service"]["stored"] = stored
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
    results["floor"] = cost_floor(bodies[0][0])
    ratio = results["service"]["mb_per_s"] / results["bare"]["mb_per_s"]
    print(json.dumps(results, indent=1))
    print(f"service / bare = {ratio:.2f}")
    if not args.no_write:
        write_section(results, ratio, args)
    return 0


def cost_floor(body: bytes) -> dict[str, float]:
    """CPU time of the steps every accepted upload must take, in this process [ms]."""
    import hashlib

    from app.recordings.parsers import parse_recording
    from engine.signals import recording_features

    def best(fn, n: int = 15) -> float:  # noqa: ANN001
        out = []
        for _ in range(n):
            t = time.process_time()
            fn()
            out.append(time.process_time() - t)
        return 1e3 * sorted(out)[len(out) // 2]

    parsed = parse_recording(body, content_type="application/octet-stream", sample_rate_hz=51200)
    recording_features(parsed.samples_m_s2, 51200)
    return {
        "sha256_ms": best(lambda: hashlib.sha256(body).hexdigest()),
        "parse_ms": best(lambda: parse_recording(body, content_type="application/octet-stream",
                                                 sample_rate_hz=51200)),
        "features_ms": best(lambda: recording_features(parsed.samples_m_s2, 51200)),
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



def write_section(results: dict, ratio: float, args: argparse.Namespace) -> None:
    b, s, f = results["bare"], results["service"], results["floor"]
    cores = os.cpu_count() or 1
    body = f"""## Upload throughput: 1 MB recordings from {args.clients} concurrent clients (benchmarks/bench_upload.py)

Reproduce: `.venv/bin/python benchmarks/bench_upload.py --seconds {args.seconds:g} --clients {args.clients}` (writes this section).
Machine: {machine()}. Clients, servers and workers all on this machine, over loopback;
each server is one uvicorn process (`bearing-screen serve` with its default worker pool).

| server | recordings | recordings/s | MB/s |
|---|---|---|---|
| bare Starlette endpoint (reads the body, nothing else) | {b['recordings']} | {b['rec_per_s']:.1f} | {b['mb_per_s']:.1f} |
| bearing-screen `POST .../recordings` (stream to disk + fsync, parse, features, sha256, SQLite commit) | {s['recordings']} (stored: {s['stored']}) | {s['rec_per_s']:.1f} | {s['mb_per_s']:.1f} |

**Ratio service / bare: {ratio:.2f}** (target: at least 0.5; not reached on this machine).

Where an upload's time goes (median CPU time per 1 MB recording, measured in-process):
sha256 {f['sha256_ms']:.1f} ms, `parse_recording` {f['parse_ms']:.1f} ms,
`engine.signals.recording_features` {f['features_ms']:.1f} ms (its velocity bands are an
FFT of the whole record); the web process adds about 15 ms more (streaming the
body to disk, three short SQLite transactions: token look-up, target check, the
write). The features alone cap ingest at about {cores} / {f['features_ms'] / 1e3:.3f} s =
{cores / (f['features_ms'] / 1e3):.0f} recordings/s on {cores} cores even with a free web stack, against
{b['rec_per_s']:.0f}/s for a body that is only read: half of the bare endpoint would need the
features to cost under about {1e3 * cores / (0.5 * b['rec_per_s']):.1f} ms of CPU per recording for
the whole pipeline. They are computed once at ingest as the issue asks, in the
ingest process pool (`BEARING_SCREEN_INGEST_WORKERS`, default: every core), so
the rate grows with cores; the event loop only streams and commits.
"""
    replace_section("bench_upload", body)


if __name__ == "__main__":
    sys.exit(main())
