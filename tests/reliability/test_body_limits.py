"""Every body bounded before it is read (app.core.limits); every zip attack refused
or bounded, with the live server's memory measured (psutil, every 20 ms)."""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import httpx
import pytest

from tests.reliability import bombs
from tests.reliability.helpers import rss_bytes
from tests.reliability.memory import PeakRss, send_huge_body
from tests.servers import LiveServer, start_server, stop_server, token_header

Live = tuple[LiveServer, dict, dict]
"""The module's server, its qa header and its rig header."""

ZIP = {"Content-Type": "application/zip"}
BODY_MB = 600
GROWTH_LIMIT_MB = 50


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Live]:
    data = tmp_path_factory.mktemp("limits") / "data"
    server = start_server(data, env={"BEARING_SCREEN_MAX_LOT_MIB": "10"})
    try:
        qa, rig = token_header(data, "qa"), token_header(data, "rig")
        with httpx.Client(base_url=server.url, timeout=30) as c:
            assert c.post("/api/v1/lots", json={"code": "Z"}, headers=qa).status_code == 201
            # One real lot first: the job worker starts (and loads its model) before any
            # measurement, so a peak below is what the attack costs, not a process start.
            warm = bombs.valid_lot(data.parent / "warm.zip").read_bytes()
            r = c.post("/api/v1/lots/Z/uploads", content=warm, headers=rig | ZIP)
            assert r.status_code == 202, r.text
            assert _wait_job(server, r.json()["id"], rig)["status"] == "done"
        yield server, qa, rig
    finally:
        stop_server(server)


@pytest.mark.parametrize("chunked", [True, False], ids=["chunked", "content-length"])
@pytest.mark.parametrize("who", ["nobody", "qa"])
def test_600_mb_json_body_is_refused_before_it_is_read(live: Live, who: str, chunked: bool) -> None:
    server, qa, _ = live
    headers = qa if who == "qa" else {}
    before = rss_bytes(server.process.pid)
    with PeakRss(server.process.pid) as peak:
        status, sent, seconds = send_huge_body(
            server.url, "/api/v1/lots", BODY_MB * 10**6, headers, chunked=chunked
        )
    growth = peak.web_growth_mb(before)
    print(
        f"\n{who}, {'chunked' if chunked else 'Content-Length'}: {status} after "
        f"{sent / 1e6:.1f} MB sent in {seconds:.2f} s; web process grew {growth:.1f} MB"
    )
    assert status == (401 if who == "nobody" else 413)
    assert growth <= GROWTH_LIMIT_MB
    assert sent < 50 * 10**6  # refused long before the end of the body


def test_json_limit_names_its_setting(live: Live) -> None:
    server, qa, _ = live
    r = httpx.post(
        server.url + "/api/v1/lots",
        content=b'{"code": "' + b"A" * 2_000_000 + b'"}',
        headers=qa | {"Content-Type": "application/json"},
    )
    assert r.status_code == 413
    assert "BEARING_SCREEN_MAX_JSON_KB" in r.json()["detail"]


def _lying_member(path: Path) -> Path:
    """A recording declared 16 KiB that inflates to 512 MiB (accepted; bounded in the job)."""
    return bombs.patch_sizes(bombs.big_member(path, 512 << 20), "big.f32", 16384)


ATTACKS: list[tuple[str, Callable[[Path], Path], int, str]] = [
    ("512 MiB .f32 member", lambda p: bombs.big_member(p, 512 << 20), 413, "MAX_MEMBER_MIB"),
    ("manifest declared 57 B, 1 GB", lambda p: bombs.lying_manifest(p, 10**9), 422, "CRC"),
    ("manifest of 3.1 M lines", lambda p: bombs.long_manifest(p, 3_100_000), 413, "MANIFEST_MIB"),
    ("manifest of 150 k lines", lambda p: bombs.long_manifest(p, 150_000), 413, "MANIFEST_LINES"),
    ("32 MiB of zeros, 1000:1", bombs.ratio_bomb, 413, "MAX_ZIP_RATIO"),
    ("bzip2 member", bombs.bzip2_member, 422, "deflate"),
    ("one 1 MiB file on 20 lines", lambda p: bombs.one_file_many_lines(p, 20), 413, "MAX_LOT_MIB"),
    ("member declared 16 KiB, 512 MiB", _lying_member, 202, ""),
]


def _stored(data_dir: Path) -> tuple[int, int]:
    con = sqlite3.connect(data_dir / "bearing-screen.sqlite3")
    try:
        jobs = con.execute("SELECT count(*) FROM jobs").fetchone()[0]
    finally:
        con.close()
    return jobs, sum(1 for p in (data_dir / "raw").rglob("*") if p.is_file())


def _wait_job(server: LiveServer, job_id: int, headers: dict) -> dict:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        job = httpx.get(f"{server.url}/api/v1/jobs/{job_id}", headers=headers).json()
        if job["status"] in ("done", "failed"):
            return job
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} did not finish: {job}")


@pytest.mark.parametrize(
    ("name", "recipe", "status", "fragment"), ATTACKS, ids=[a[0] for a in ATTACKS]
)
def test_zip_attack_is_refused_or_bounded(
    live: Live,
    tmp_path: Path,
    name: str,
    recipe: Callable[[Path], Path],
    status: int,
    fragment: str,
) -> None:
    server, _, rig = live
    path = recipe(tmp_path / "attack.zip")
    before = _stored(server.data_dir)
    with PeakRss(server.process.pid) as peak:
        with path.open("rb") as body:
            r = httpx.post(
                f"{server.url}/api/v1/lots/Z/uploads",
                content=body,
                headers=rig | {"Content-Type": "application/zip"},
                timeout=60,
            )
        job = _wait_job(server, r.json()["id"], rig) if r.status_code == 202 else None
    print(
        f"\n{name}: {path.stat().st_size / 1e6:.2f} MB zip -> {r.status_code}; peak growth of "
        f"the server and its workers {peak.growth_mb:.1f} MB; {r.text[:160]}"
    )
    assert r.status_code == status, r.text
    assert peak.growth_mb < 300
    if job is None:
        assert fragment in r.json()["detail"]
        assert _stored(server.data_dir) == before  # no job, no file
    else:  # accepted: the job refused the recording, having inflated at most 1 MiB past 16 KiB
        assert job["status"] == "done", job
        assert job["result"]["recordings_created"] == 0
        assert "CRC" in str(job["result"]["errors"]), job["result"]
