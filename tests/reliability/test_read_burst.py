"""200 concurrent reads against a live server neither deadlock nor 500.

Without database slots, 150 concurrent ``GET /api/v1/lots/{code}`` held every pooled connection
while waiting for a thread to validate their responses: 500s after 30-90 s and a
``/healthz`` that hung. Now a request takes a database slot first (app.core.capacity)
and /healthz has its own connection and threads (app.core.health).
"""

from __future__ import annotations

import asyncio
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx

from tests.servers import start_server, stop_server, token_header

BURST = 200
DEADLINE_S = 10.0


async def _one(client: httpx.AsyncClient, url: str, headers: dict) -> tuple[int, float]:
    t0 = time.monotonic()
    try:
        r = await client.get(url, headers=headers, timeout=DEADLINE_S + 5)
        return r.status_code, time.monotonic() - t0
    except httpx.HTTPError as exc:
        return -1, time.monotonic() - t0 if exc else 0.0


HEALTH_POLLER = """
import sys, time, http.client, urllib.parse
u = urllib.parse.urlsplit(sys.argv[1])
while True:
    t0 = time.monotonic()
    try:
        c = http.client.HTTPConnection(u.hostname, u.port, timeout=1.0)
        c.request("GET", "/healthz")
        ok = c.getresponse().status == 200
        c.close()
        print(time.monotonic() - t0 if ok else "nan", flush=True)
    except OSError:
        print("inf", flush=True)
    time.sleep(0.1)
"""
"""Polls /healthz every 100 ms and prints each answer's seconds: a process of its own, as
a `curl` in a shell loop would be, so what it measures is the server, not this test's busy client."""


def _start_health_poller(base: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", HEALTH_POLLER, base], stdout=subprocess.PIPE, text=True
    )


def _stop_health_poller(poller: subprocess.Popen) -> list[float]:
    """Seconds each /healthz took (inf: no answer within 1 s, nan: not a 200)."""
    poller.terminate()
    out, _ = poller.communicate(timeout=10)
    return [float(line) for line in out.split()]


async def _burst(base: str, headers: dict) -> list[tuple[int, float]]:
    limits = httpx.Limits(max_connections=None, max_keepalive_connections=None)
    async with httpx.AsyncClient(base_url=base, limits=limits) as client:
        return await asyncio.gather(
            *(_one(client, "/api/v1/lots/BURST", headers) for _ in range(BURST))
        )


def test_200_concurrent_reads_answer_200_or_503_within_10_s(tmp_path: Path) -> None:
    data = tmp_path / "data"
    server = start_server(data)
    try:
        qa, viewer = token_header(data, "qa"), token_header(data, "viewer")
        with httpx.Client(base_url=server.url, timeout=30) as c:
            assert c.post("/api/v1/lots", json={"code": "BURST"}, headers=qa).status_code == 201
        # In a thread of its own: another test's event loop (Playwright's) may run in this one.
        out: list = []
        runner = threading.Thread(
            target=lambda: out.append(asyncio.run(_burst(server.url, viewer)))
        )
        poller = _start_health_poller(server.url)
        time.sleep(0.3)
        runner.start()
        runner.join()
        health = _stop_health_poller(poller)
        results = out[0]
        codes = [code for code, _ in results]
        seconds = sorted(s for _, s in results)
        counts = {code: codes.count(code) for code in set(codes)}
        print(
            f"\nburst of {BURST}: status counts {counts}; latency p50 {seconds[BURST // 2]:.2f} s, "
            f"max {seconds[-1]:.2f} s; /healthz {len(health)} polls, max {max(health):.3f} s"
        )
        assert set(codes) <= {200, 503}, counts
        assert seconds[-1] < DEADLINE_S, seconds[-1]
        assert health and all(h == h for h in health), health  # every poll a 200
        assert max(health) < 1.0, health
        assert " 500 " not in server.log()
        # And the server is itself again at once.
        with httpx.Client(base_url=server.url, timeout=5) as c:
            assert c.get("/api/v1/lots/BURST", headers=viewer).status_code == 200
    finally:
        stop_server(server)
