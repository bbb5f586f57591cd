"""Repeats allocated at once: eight different recordings posted together for one bearing
and speed get the repeats 1..8, and a repeat given twice is stored once (409 for the other).

Against a live ``bearing-screen serve`` on the run's database. On PostgreSQL without the
unique key and the bearing's row lock they got ``[1, 2, 2, 3, 3, 4, 4, 5]``.
"""

from __future__ import annotations

import threading
from pathlib import Path

import httpx

from tests.concurrency.helpers import F32, signal, token
from tests.servers import start_server, stop_server

POSTS = 8


def post_at_once(url: str, requests: list[tuple[str, bytes]], headers: dict) -> list:
    """POST every (path, body) from its own thread, all released together; the responses."""
    out: list = [None] * len(requests)
    start = threading.Barrier(len(requests))

    def one(i: int) -> None:
        path, body = requests[i]
        with httpx.Client(base_url=url, timeout=120) as c:
            start.wait()
            out[i] = c.post(path, content=body, headers=headers | F32)

    threads = [threading.Thread(target=one, args=(i,)) for i in range(len(requests))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return out


def test_concurrent_posts_get_distinct_repeats(tmp_path: Path) -> None:
    data = tmp_path / "data"
    server = start_server(data, env={"BEARING_SCREEN_INGEST_WORKERS": "2"})
    try:
        qa = token(data)
        with httpx.Client(base_url=server.url, timeout=30) as c:
            assert c.post("/api/v1/lots", json={"code": "R"}, headers=qa).status_code == 201
            r = c.post("/api/v1/lots/R/bearings", json={"serial": "B1"}, headers=qa)
            assert r.status_code == 201
        path = "/api/v1/lots/R/bearings/B1/recordings?speed_rpm=3800&sample_rate_hz=25600"
        got = post_at_once(server.url, [(path, signal(i)) for i in range(POSTS)], qa)
        assert [r.status_code for r in got] == [201] * POSTS, [r.text for r in got]
        repeats = sorted(r.json()["repeat"] for r in got)
        print(f"repeats of {POSTS} concurrent posts: {repeats}")
        assert repeats == list(range(1, POSTS + 1))
        # The same repeat given by four posts of other bytes: one stored, three refused.
        given = f"{path}&repeat=20"
        got = post_at_once(server.url, [(given, signal(100 + i)) for i in range(4)], qa)
        codes = sorted(r.status_code for r in got)
        assert codes == [201, 409, 409, 409], [r.text for r in got]
        assert all("repeat" in r.json()["detail"] for r in got if r.status_code == 409)
    finally:
        stop_server(server)
