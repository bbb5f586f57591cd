"""Ingest over HTTP: every format, stored once by sha256, and idempotent.

The refusals (a 4xx that names the problem and leaves no row and no file behind)
are in test_recording_refusals.py.
"""

from __future__ import annotations

import hashlib

import pytest

from app.recordings.formats import G_M_S2
from engine.signals import recording_features
from tests.app.recordings.samples import FORMATS, FS, REC, make_lot, sample_signal
from tests.servers import Service


@pytest.fixture(scope="module")
def lot(service: Service):
    return make_lot(service)


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_every_format_raw_and_multipart(lot, fmt: str) -> None:
    ctype, encode, needs_rate = FORMATS[fmt]
    x = sample_signal(seed=hash(fmt) % 1000)
    body = encode(x)
    rate = f"&sample_rate_hz={FS:g}" if needs_rate else ""
    rig = lot.headers["rig"]
    r = lot.client.post(
        f"{REC}?speed_rpm=3815{rate}", content=body, headers=rig | {"Content-Type": ctype}
    )
    assert r.status_code == 201, r.text
    got = r.json()
    assert got["sha256"] == hashlib.sha256(body).hexdigest()
    assert (
        got["source_format"] == fmt and got["n_samples"] == x.size and got["sample_rate_hz"] == FS
    )
    expected = recording_features(x.astype(float), FS)["rms_m_s2"]
    assert got["rms_m_s2"] == pytest.approx(expected, rel=1e-5)
    # The raw bytes are kept exactly as sent, read-only.
    raw = lot.client.get(f"/api/v1/recordings/{got['id']}/raw", headers=rig)
    assert raw.content == body
    path = (
        lot.settings.resolved_data_dir
        / "raw"
        / got["sha256"][:2]
        / got["sha256"][2:4]
        / got["sha256"]
    )
    assert path.read_bytes() == body and not (path.stat().st_mode & 0o222)
    # The same bytes as a multipart file at another speed: a new recording, the same blob.
    r2 = lot.client.post(
        f"{REC}?speed_rpm=3960{rate}", files={"file": (f"rec.{fmt}", body)}, headers=rig
    )
    assert r2.status_code == 201, r2.text
    assert r2.json()["sha256"] == got["sha256"] and r2.json()["filename"] == f"rec.{fmt}"


def test_units_g(lot) -> None:
    x = sample_signal(seed=5)
    r = lot.client.post(
        f"{REC}?speed_rpm=4100&sample_rate_hz={FS:g}&units=g",
        content=x.astype("<f4").tobytes(),
        headers=lot.headers["rig"] | {"Content-Type": "application/octet-stream"},
    )
    assert r.status_code == 201
    expected = recording_features(x.astype(float) * G_M_S2, FS)["rms_m_s2"]
    assert r.json()["rms_m_s2"] == pytest.approx(expected, rel=1e-5)


def test_same_bytes_same_bearing_and_speed_stored_once(lot) -> None:
    body = sample_signal(seed=11).astype("<f4").tobytes()
    url = f"{REC}?speed_rpm=3650&sample_rate_hz={FS:g}"
    h = lot.headers["rig"] | {"Content-Type": "application/octet-stream"}
    first = lot.client.post(url, content=body, headers=h)
    assert first.status_code == 201
    before = lot.snapshot()
    again = lot.client.post(url, content=body, headers=h)
    assert again.status_code == 200 and again.json()["id"] == first.json()["id"]
    assert again.json()["duplicate"] is True
    assert lot.snapshot() == before


def test_idempotency_key_replays_the_first_answer(lot) -> None:
    url = f"{REC}?speed_rpm=3480&sample_rate_hz={FS:g}"
    h = lot.headers["rig"] | {
        "Content-Type": "application/octet-stream",
        "Idempotency-Key": "rig7-0001",
    }
    first = lot.client.post(url, content=sample_signal(seed=21).astype("<f4").tobytes(), headers=h)
    assert first.status_code == 201
    before = lot.snapshot()
    # A retry of the same request gets the same answer, and stores nothing more.
    retry = lot.client.post(url, content=sample_signal(seed=21).astype("<f4").tobytes(), headers=h)
    assert retry.status_code == 201 and retry.json() == first.json()
    assert lot.snapshot() == before
    # The key with other bytes is refused (422, IETF Idempotency-Key draft), not answered
    # for the first body, which would silently drop these.
    changed = lot.client.post(
        url, content=sample_signal(seed=22).astype("<f4").tobytes(), headers=h
    )
    assert changed.status_code == 422, changed.text
    assert (
        "Idempotency-Key" in changed.json()["detail"] and "same bytes" in changed.json()["detail"]
    )
    assert lot.snapshot() == before
    # The key used on another request is a conflict, named.
    other = lot.client.post(
        f"{REC}?speed_rpm=3481&sample_rate_hz={FS:g}",
        content=sample_signal(seed=23).astype("<f4").tobytes(),
        headers=h,
    )
    assert other.status_code == 409 and "Idempotency-Key" in other.json()["detail"]
    assert lot.snapshot() == before
