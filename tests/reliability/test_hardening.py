"""Security headers, OPTIONS/Allow, server timeouts, private data files,
and reference bearings for qa/admin only, against a live ``bearing-screen serve``."""

from __future__ import annotations

import io
import re
import socket
import stat
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import urlsplit

import httpx
import numpy as np
import pytest

from app.core.headers import policy_for
from tests.pg import database_url_for
from tests.servers import LiveServer, start_server, stop_server, token_header

Live = tuple[LiveServer, dict, dict]
"""The module's server, its qa header and its rig header."""


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Live]:
    # The service makes its data directory (the harness's own would keep its mode).
    data = tmp_path_factory.mktemp("hardening") / "data" / "made-by-serve"
    env = {
        "BEARING_SCREEN_BODY_IDLE_S": "1",
        "BEARING_SCREEN_DATA_DIR": str(data),
        "BEARING_SCREEN_DATABASE_URL": database_url_for(data),  # the tokens' database too
    }
    server = start_server(data.parent, env=env)
    server.data_dir = data
    try:
        qa, rig = token_header(data, "qa"), token_header(data, "rig")
        with httpx.Client(base_url=server.url, timeout=30) as c:
            assert c.post("/api/v1/lots", json={"code": "H"}, headers=qa).status_code == 201
        yield server, qa, rig
    finally:
        stop_server(server)


@pytest.mark.parametrize("path", ["/login", "/healthz", "/docs", "/static/app.js", "/nope"])
def test_every_answer_carries_the_security_headers(live: Live, path: str) -> None:
    server, _, _ = live
    r = httpx.get(server.url + path)
    assert r.headers["x-frame-options"] == "DENY"
    assert r.headers["x-content-type-options"] == "nosniff"
    assert r.headers["referrer-policy"] == "same-origin"
    csp = r.headers["content-security-policy"]
    assert "frame-ancestors 'none'" in csp and "default-src 'self'" in csp
    scripts = csp.split("script-src", 1)[1]
    assert "unsafe-inline" not in scripts and "sha256-" not in scripts  # self and the nonce
    nonce = re.search(r"'nonce-([\w-]+)'", scripts).group(1)
    assert csp == policy_for(nonce)
    again = httpx.get(server.url + path).headers["content-security-policy"]
    assert nonce not in again  # a fresh nonce per answer
    if r.headers["content-type"].startswith("text/html"):
        inline = re.findall(r"<script(?![^>]*\bsrc=)([^>]*)>", r.text)
        assert all(f'nonce="{nonce}"' in attrs for attrs in inline), inline


def test_options_lists_every_method_and_405_too(live: Live) -> None:
    server, qa, _ = live
    r = httpx.options(server.url + "/api/v1/lots")
    assert r.status_code == 204 and r.headers["allow"] == "GET, OPTIONS, POST"
    r = httpx.delete(server.url + "/api/v1/lots", headers=qa)
    assert r.status_code == 405 and r.headers["allow"] == "GET, OPTIONS, POST"
    assert "use GET, POST" in r.json()["detail"]
    assert httpx.options(server.url + "/api/v1/nothing-here").status_code == 404


def test_data_files_are_the_service_users_alone(live: Live) -> None:
    server, _, rig = live
    body = np.random.default_rng(1).normal(size=8192).astype("<f4").tobytes()
    r = httpx.post(
        f"{server.url}/api/v1/lots/H/bearings",
        json={"serial": "F1"},
        headers=rig,
    )
    assert r.status_code == 201, r.text
    r = httpx.post(
        f"{server.url}/api/v1/lots/H/bearings/F1/recordings?speed_rpm=3000&sample_rate_hz=25600",
        content=body,
        headers=rig | {"Content-Type": "application/octet-stream"},
    )
    assert r.status_code == 201, r.text
    data = server.data_dir

    def mode(p: Path) -> int:
        return stat.S_IMODE(p.stat().st_mode)

    assert mode(data) == 0o700
    for name in ("bearing-screen.sqlite3", "bearing-screen.sqlite3-wal", "secret_key"):
        if (data / name).exists():
            assert mode(data / name) == 0o600, name
    assert mode(data / "raw") == 0o700 and mode(data / "tmp") == 0o700
    raw = [p for p in (data / "raw").rglob("*") if p.is_file()]
    assert raw and all(mode(p) == 0o400 for p in raw)


def test_only_qa_or_admin_add_reference_bearings(live: Live) -> None:
    server, qa, rig = live
    with httpx.Client(base_url=server.url, timeout=30) as c:
        r = c.post(
            "/api/v1/lots/H/bearings",
            json={"serial": "R1", "role": "reference", "grease_fraction": 1.0},
            headers=rig,
        )
        assert r.status_code == 403 and "qa or admin" in r.json()["detail"], r.text
        assert c.get("/api/v1/lots/H/bearings/R1", headers=qa).status_code == 404
        r = c.post(
            "/api/v1/lots/H/bearings",
            json={"serial": "R1", "role": "reference", "grease_fraction": 1.0},
            headers=qa,
        )
        assert r.status_code == 201
        # ... nor through a lot zip's role column.
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as zf:
            zf.writestr(
                "manifest.csv",
                "serial,speed_rpm,file,sample_rate_hz,role,grease_fraction\nR2,3000,a.f32,25600,reference,1\n",
            )
            zf.writestr("a.f32", bytes(4 * 4096))
        r = c.post(
            "/api/v1/lots/H/uploads",
            content=buf.getvalue(),
            headers=rig | {"Content-Type": "application/zip"},
        )
        assert r.status_code == 403 and "manifest.csv line 2" in r.json()["detail"], r.text


def _read_all(sock: socket.socket) -> bytes:
    """Everything the server sends until it closes the connection (or 15 s)."""
    sock.settimeout(15)
    chunks = []
    try:
        while chunk := sock.recv(65536):
            chunks.append(chunk)
    except TimeoutError:
        pass
    return b"".join(chunks)


def _raw(server: LiveServer) -> socket.socket:
    url = urlsplit(server.url)
    return socket.create_connection((url.hostname, url.port), timeout=15)


def test_idle_keep_alive_connections_are_closed(live: Live) -> None:
    server, _, _ = live
    with _raw(server) as sock:
        sock.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        answer = b""
        while b'"ok"}' not in answer:  # the head and the body may come in two packets
            chunk = sock.recv(65536)
            assert chunk, answer
            answer += chunk
        assert answer.startswith(b"HTTP/1.1 200")
        t0 = time.monotonic()
        assert sock.recv(1) == b""  # the server closes the idle connection
        idle_s = time.monotonic() - t0
    print(f"\nidle keep-alive connection closed after {idle_s:.1f} s")
    # The 5 s keep-alive: not much before (the server's clock starts before this one), and
    # late by at most a loaded machine's margin; the socket's own timeout is 15 s.
    assert 4 <= idle_s <= 12


def test_a_stalled_body_is_a_408(live: Live) -> None:
    server, qa, _ = live
    with _raw(server) as sock:
        head = (
            "POST /api/v1/lots HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            f"Authorization: {qa['Authorization']}\r\nContent-Length: 100\r\n\r\n"
        )
        sock.sendall(head.encode() + b'{"code": ')  # ... and nothing more
        t0 = time.monotonic()
        answer = _read_all(sock)
    assert answer.startswith(b"HTTP/1.1 408"), answer[:200]
    assert b"BEARING_SCREEN_BODY_IDLE_S" in answer
    assert time.monotonic() - t0 < 12  # a 1 s body deadline, with a loaded machine's margin


def test_oversized_request_headers_are_refused(live: Live) -> None:
    server, _, _ = live
    with _raw(server) as sock:
        # 20 kB of header that never ends: h11 keeps at most 16 KiB of an unfinished head.
        sock.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Big: " + b"a" * 20_000)
        answer = sock.recv(65536)
    assert answer.startswith((b"HTTP/1.1 400", b"HTTP/1.1 431")), answer[:200]


def test_a_whole_head_over_16_kib_is_refused_and_one_under_it_taken(live: Live) -> None:
    server, _, _ = live
    for size, status in ((20_000, b"HTTP/1.1 400"), (15_000, b"HTTP/1.1 200")):
        with _raw(server) as sock:  # the head whole, in one send
            sock.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Big: " + b"a" * size + b"\r\n\r\n")
            answer = sock.recv(65536)
        assert answer.startswith(status), (size, answer[:200])


def test_bodies_on_a_kept_connection_are_not_counted_as_a_head(live: Live) -> None:
    # The head limit counts a head's bytes only: two 1 MB recordings and a request sent
    # right behind them (pipelined, its head in the last body's packets) on one
    # connection are all answered.
    server, _, rig = live
    rng = np.random.default_rng(7)
    bodies = [rng.normal(size=262_144).astype("<f4").tobytes() for _ in range(2)]
    sent = b"".join(
        f"POST /api/v1/lots/H/bearings/KEPT/recordings?speed_rpm={600 * (i + 1)}"
        f"&sample_rate_hz=51200&bearing_role=unknown HTTP/1.1\r\nHost: x\r\n"
        f"Authorization: {rig['Authorization']}\r\nContent-Type: application/octet-stream\r\n"
        f"Content-Length: {len(body)}\r\n\r\n".encode()
        + body
        for i, body in enumerate(bodies)
    )
    with _raw(server) as sock:
        sock.sendall(sent + b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        sock.settimeout(30)
        answer = b""
        while answer.count(b"HTTP/1.1 ") < 3 or not answer.endswith(b"}"):
            chunk = sock.recv(65536)
            assert chunk, answer[-300:]
            answer += chunk
    statuses = re.findall(rb"HTTP/1.1 (\d{3})", answer)
    assert statuses == [b"201", b"201", b"200"], answer[-500:]
