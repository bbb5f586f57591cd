"""What the concurrency tests share: request headers, a bearer token, a recording's bytes,
waiting for jobs, and two live servers started at once.

A helper module, not a test module: the tests import it, never each other.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import httpx
import numpy as np

from tests.servers import LiveServer, start_server, stop_server, token_header

F32 = {"Content-Type": "application/octet-stream"}
"""The Content-Type of a raw ``.f32`` recording posted as the body."""

ZIP = {"Content-Type": "application/zip"}
"""The Content-Type of a lot zip posted to ``/lots/{code}/uploads``."""


def token(data_dir: Path, role: str = "qa") -> dict[str, str]:
    """A bearer header of a new token of user role ``role`` (qa unless said)."""
    return token_header(data_dir, role, name=f"conc-{role}")


def signal(seed: int) -> bytes:
    """A recording's bytes (8192 float32 samples, different for each seed)."""
    return np.random.default_rng(seed).normal(size=8192).astype("<f4").tobytes()


def wait_jobs(
    url: str, ids: list[int], headers: dict[str, str], timeout_s: float = 120
) -> list[dict]:
    """Poll GET /jobs/{id} until each is done or failed; the jobs."""
    deadline = time.monotonic() + timeout_s
    out = []
    with httpx.Client(base_url=url, timeout=30) as c:
        for job_id in ids:
            while (job := c.get(f"/api/v1/jobs/{job_id}", headers=headers).json())[
                "status"
            ] not in (
                "done",
                "failed",
            ):
                assert time.monotonic() < deadline, job
                time.sleep(0.1)
            out.append(job)
    return out


def start_two(data: Path, env: dict[str, str] | None = None) -> list[LiveServer]:
    """Two servers on one data dir and database, started at once (both migrate)."""
    servers: list[LiveServer | None] = [None, None]
    errors: list[BaseException] = []

    def start(i: int) -> None:
        try:
            servers[i] = start_server(data, env=env)
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=start, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        for server in servers:
            if server is not None:
                stop_server(server)
        raise errors[0]
    return [server for server in servers if server is not None]
