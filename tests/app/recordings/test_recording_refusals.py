"""Ingest over HTTP: every bad input answered with a 4xx that names the problem and
leaves no row and no file behind."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np
import pytest

from tests.app.recordings.samples import (
    FS,
    REC,
    csv_bytes,
    make_lot,
    npy_bytes,
    sample_signal,
    wav_bytes,
)
from tests.servers import Service


@pytest.fixture(scope="module")
def lot(service: Service):
    return make_lot(service)


def _zip(files: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return buf.getvalue()


F32 = {"Content-Type": "application/octet-stream"}
GOOD = sample_signal(seed=3).astype("<f4").tobytes()
WAV_OK = wav_bytes(sample_signal(seed=4))


def _nan_csv() -> bytes:
    x = sample_signal(seed=6).astype(float)
    x[100] = np.nan
    return csv_bytes(x)


def _inf_f32() -> bytes:
    x = sample_signal(seed=7)
    x[10] = np.inf
    return x.astype("<f4").tobytes()


def _zip_patched(
    files: dict[str, bytes], *, method: int | None = None, encrypted: bool = False
) -> bytes:
    """A stored zip whose headers then claim another compression method, or encryption."""
    data = bytearray(_zip(files))
    for sig, flag_at, method_at in ((b"PK\x03\x04", 6, 8), (b"PK\x01\x02", 8, 10)):
        i = data.find(sig)
        while i >= 0:
            if encrypted:
                data[i + flag_at] |= 1
            if method is not None:
                data[i + method_at : i + method_at + 2] = method.to_bytes(2, "little")
            i = data.find(sig, i + 4)
    return bytes(data)


def _zip_bad_crc() -> bytes:
    data = bytearray(_zip({"manifest.csv": MANIFEST_OK, "a.f32": GOOD}))
    at = data.find(b"serial,")
    data[at] = ord("S")  # the stored manifest no longer matches its CRC-32
    return bytes(data)


def _zip_big_manifest() -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("manifest.csv", b"serial,speed_rpm,file\n" + b"\n" * (65 << 20))
    return buf.getvalue()  # about 65 kB: under the upload limit, 65 MiB unpacked


MANIFEST_OK = b"serial,speed_rpm,file,sample_rate_hz\nB1,3815,a.f32,10000\n"
ZIP_CT = {"Content-Type": "application/zip"}


def _npy_huge() -> bytes:
    return npy_bytes(np.full(4096, 1e200) * np.sign(sample_signal(seed=9)))


QUERY = "speed_rpm=3815&sample_rate_hz=10000"
CSV = {"Content-Type": "text/csv"}
MULTIPART_ABC = {"Content-Type": "multipart/form-data; boundary=abc"}


def _upload(
    name: str,
    words: list[str],
    content: bytes = GOOD,
    *,
    query: str = QUERY,
    headers: dict[str, str] = F32,
    url: str = REC,
    status: int = 422,
) -> tuple:
    """A refused recording upload: (name, url, request kwargs, status, words of the detail)."""
    return (name, f"{url}?{query}", {"content": content, "headers": headers}, status, words)


def _lot_upload(
    name: str, words: list[str], content: bytes, *, lot: str = "R1", status: int = 422
) -> tuple:
    """A refused lot zip: (name, url, request kwargs, status, words of the detail)."""
    return (
        name,
        f"/api/v1/lots/{lot}/uploads",
        {"content": content, "headers": ZIP_CT},
        status,
        words,
    )


def _manifest_zip(manifest: bytes, **more: bytes) -> bytes:
    """A lot zip of ``manifest`` and a good a.f32 (and ``more`` files by name)."""
    return _zip({"manifest.csv": manifest, "a.f32": GOOD, **more})


BAD = [
    # name, url, kwargs, status, words the detail must contain
    _upload("empty file", ["empty"], b""),
    _upload("NaN sample", ["NaN"], _nan_csv(), headers=CSV),
    _upload("inf sample", ["inf"], _inf_f32()),
    _upload("non-numeric CSV", ["abc", "number"], b"acc\n0.1\n0.2\nabc\n0.3\n", headers=CSV),
    _upload(
        "wrong column count",
        ["line 102", "3 columns"],
        b"time,acc\n"
        + b"".join(f"{i / 1e4},0.1\n".encode() for i in range(100))
        + b"0.5,0.1,0.3\n",
        headers=CSV,
    ),
    _upload(
        "unknown content type",
        ["image/png", "text/csv"],
        headers={"Content-Type": "image/png"},
        status=415,
    ),
    _upload(
        "WAV truncated header",
        ["WAV"],
        WAV_OK[:30],
        query="speed_rpm=3815",
        headers={"Content-Type": "audio/wav"},
    ),
    _upload("sample rate missing", ["sample_rate_hz"], query="speed_rpm=3815"),
    _upload(
        "sample rate zero",
        ["sample_rate_hz", "greater than 0"],
        query="speed_rpm=3815&sample_rate_hz=0",
    ),
    _upload("sample rate negative", ["sample_rate_hz"], query="speed_rpm=3815&sample_rate_hz=-5"),
    _upload(
        "speed too high", ["speed_rpm", "100000"], query="speed_rpm=100001&sample_rate_hz=10000"
    ),
    _upload("speed zero", ["speed_rpm"], query="speed_rpm=0&sample_rate_hz=10000"),
    _upload("speed missing", ["speed_rpm", "required"], query="sample_rate_hz=10000"),
    _upload(
        "unknown lot",
        ["NOPE", "POST /api/v1/lots"],
        url="/api/v1/lots/NOPE/bearings/B1/recordings",
        status=404,
    ),
    _upload(
        "unknown bearing",
        ["NOPE", "bearings"],
        url="/api/v1/lots/R1/bearings/NOPE/recordings",
        status=404,
    ),
    (
        "multipart without file part",
        f"{REC}?{QUERY}",
        {"data": {"x": "1"}, "files": {"other": ("a.f32", GOOD)}},
        422,
        ["file"],
    ),
    _lot_upload("zip without manifest", ["manifest.csv"], _zip({"a.f32": GOOD})),
    _lot_upload(
        "manifest naming a missing file",
        ["missing.f32", "line 3"],
        _manifest_zip(MANIFEST_OK + b"B1,3960,missing.f32,10000\n"),
    ),
    _lot_upload(
        "zip entry with ..",
        ["../evil.f32", "outside"],
        _manifest_zip(MANIFEST_OK, **{"../evil.f32": GOOD}),
    ),
    _lot_upload(
        "manifest path with ..",
        ["../a.f32"],
        _manifest_zip(b"serial,speed_rpm,file,sample_rate_hz\nB1,3815,../a.f32,10000\n"),
    ),
    _lot_upload("not a zip", ["zip"], b"PK not really"),
    _lot_upload("zip to unknown lot", ["NOPE"], _zip({"a.f32": GOOD}), lot="NOPE", status=404),
    _upload(
        "body over the limit (declared)",
        ["5 MB", "BEARING_SCREEN_MAX_UPLOAD_MB"],
        b"\0" * 5_000_004,
        status=413,
    ),
    _upload(
        "repeat past the limit (the next one would overflow the database)",
        ["repeat", "1000000"],
        query=f"{QUERY}&repeat=9223372036854775807",
    ),
    _lot_upload(
        "manifest repeat past the limit",
        ["repeat", "line 2", "1 to 1000000"],
        _manifest_zip(
            b"serial,speed_rpm,file,sample_rate_hz,repeat\nB1,3815,a.f32,10000,9223372036854775807\n"
        ),
    ),
    _upload(
        "samples whose rms overflows",
        ["rms", "units"],
        _npy_huge(),
        headers={"Content-Type": "application/x-npy"},
    ),
    _upload(
        "multipart boundary over 256 characters",
        ["boundary"],
        b"x",
        headers={"Content-Type": "multipart/form-data; boundary=" + "a" * 300},
    ),
    _upload(
        "multipart 'file' sent as a text field",
        ["text field", "filename", "file=@"],
        b'--abc\r\nContent-Disposition: form-data; name="file"\r\n\r\n1,2,3\r\n--abc--\r\n',
        headers=MULTIPART_ABC,
    ),
    _lot_upload(
        "manifest serials the API cannot address",
        ["2 problem(s)", "line 2, column serial", "'a/b' is not allowed", "line 3", "1-100"],
        _manifest_zip(
            b"serial,speed_rpm,file,sample_rate_hz\na/b,3815,a.f32,10000\n"
            + b"Q" * 300
            + b",3960,a.f32,10000\n"
        ),
    ),
    _upload(
        "multipart cut off before its closing boundary",
        ["closing boundary", "send it again"],
        b'--abc\r\nContent-Disposition: form-data; name="file"; filename="a.f32"\r\n\r\n' + GOOD,
        headers=MULTIPART_ABC,
    ),
    _lot_upload(
        "zip with an unsupported compression method",
        ["manifest.csv", "compression"],
        _zip_patched({"manifest.csv": MANIFEST_OK, "a.f32": GOOD}, method=99),
    ),
    _lot_upload(
        "zip with an encrypted manifest",
        ["manifest.csv", "password"],
        _zip_patched({"manifest.csv": MANIFEST_OK, "a.f32": GOOD}, encrypted=True),
    ),
    _lot_upload("zip whose manifest fails its CRC", ["manifest.csv", "damaged"], _zip_bad_crc()),
    _lot_upload(
        "zip bomb manifest",
        ["manifest.csv", "65 MiB", "8 MiB", "BEARING_SCREEN_MAX_MANIFEST_MIB"],
        _zip_big_manifest(),
        status=413,
    ),
]


@pytest.mark.parametrize("name,url,kwargs,status,words", BAD, ids=[b[0] for b in BAD])
def test_bad_input_is_explained_and_leaves_nothing(lot, name, url, kwargs, status, words) -> None:
    before = lot.snapshot()
    kwargs = dict(kwargs)
    headers = {**kwargs.pop("headers", {}), **lot.headers["rig"]}
    r = lot.client.post(url, headers=headers, **kwargs)
    assert r.status_code == status, r.text
    detail = r.json()["detail"]
    assert isinstance(detail, str)
    for word in words:
        assert word.lower() in detail.lower(), f"{word!r} not in {detail!r}"
    assert lot.snapshot() == before


def test_body_over_limit_streamed_without_length(lot) -> None:
    """A chunked body (no Content-Length) is cut off at the limit while streaming."""
    before = lot.snapshot()

    def chunks():
        for _ in range(60):
            yield b"\0" * 100_000

    r = lot.client.post(
        f"{REC}?speed_rpm=3815&sample_rate_hz=10000",
        content=chunks(),
        headers=lot.headers["rig"] | F32,
    )
    assert r.status_code == 413 and "limit" in r.json()["detail"]
    assert lot.snapshot() == before


def test_duplicate_serial_and_lot_code(lot) -> None:
    c, qa = lot.client, lot.headers["qa"]
    before = lot.snapshot()
    r = c.post("/api/v1/lots/R1/bearings", json={"serial": "B1"}, headers=qa)
    assert r.status_code == 409 and "B1" in r.json()["detail"] and "unique" in r.json()["detail"]
    r = c.post("/api/v1/lots", json={"code": "R1"}, headers=qa)
    assert r.status_code == 409 and "R1" in r.json()["detail"]
    assert lot.snapshot() == before


def test_body_validation_names_the_field(lot) -> None:
    c, qa = lot.client, lot.headers["qa"]
    r = c.post("/api/v1/lots", json={"notes": "x"}, headers=qa)
    assert r.status_code == 422 and r.json()["detail"].startswith("code (body): is required")
    r = c.post("/api/v1/lots/R1/bearings", json={"serial": "X", "role": "boss"}, headers=qa)
    assert (
        r.status_code == 422
        and "role (body)" in r.json()["detail"]
        and "'boss'" in r.json()["detail"]
    )
    r = c.post("/api/v1/lots/R1/bearings", json={"serial": "X", "role": "reference"}, headers=qa)
    assert r.status_code == 422 and "grease_fraction" in r.json()["detail"]
    r = c.post("/api/v1/lots", json={"code": "a/b"}, headers=qa)
    assert r.status_code == 422 and "code" in r.json()["detail"]
    r = c.put("/api/v1/lots/R1/criterion", json={"reference_speed_rpm": 3815}, headers=qa)
    assert r.status_code == 422 and "fault_speed_rpm" in r.json()["detail"]
    r = c.post(
        "/api/v1/lots", content=b"{not json", headers=qa | {"Content-Type": "application/json"}
    )
    assert r.status_code == 422 and "json" in r.json()["detail"].lower()


def test_explicit_repeat_taken_by_other_bytes_is_409(lot) -> None:
    """As the offline manifest: one recording per bearing, speed and repeat; the same bytes
    with the same repeat are still the idempotent 200."""
    h = lot.headers["rig"] | F32
    url = f"{REC}?speed_rpm=3725&sample_rate_hz={FS:g}&repeat=1"
    first = lot.client.post(url, content=sample_signal(seed=31).astype("<f4").tobytes(), headers=h)
    assert first.status_code == 201, first.text
    before = lot.snapshot()
    r = lot.client.post(url, content=sample_signal(seed=32).astype("<f4").tobytes(), headers=h)
    assert r.status_code == 409, r.text
    detail = r.json()["detail"]
    assert (
        detail.startswith("repeat:") and "repeat 1 at 3725 rpm" in detail and "repeat 2" in detail
    )
    assert lot.snapshot() == before  # no row, no file
    again = lot.client.post(url, content=sample_signal(seed=31).astype("<f4").tobytes(), headers=h)
    assert again.status_code == 200 and again.json()["id"] == first.json()["id"]
    nxt = lot.client.post(
        url.replace("&repeat=1", ""),
        content=sample_signal(seed=32).astype("<f4").tobytes(),
        headers=h,
    )
    assert nxt.status_code == 201 and nxt.json()["repeat"] == 2


@pytest.mark.parametrize(
    ("query", "words"),
    [
        (
            "speed_rpm=3815&sample_rate_hz=10000&units=mm",
            ["units (query)", "'m/s^2'", "'g'", "'mm'"],
        ),
        ("speed_rpm=nan&sample_rate_hz=10000", ["speed_rpm (query)", "finite"]),
        ("speed_rpm=inf&sample_rate_hz=10000", ["speed_rpm (query)", "finite"]),
        ("speed_rpm=3815&sample_rate_hz=nan", ["sample_rate_hz (query)", "finite"]),
    ],
)
def test_query_errors_say_what_is_allowed(lot, query: str, words: list[str]) -> None:
    """No regular expression and no 'less than 100000' for NaN in what a rig operator reads."""
    before = lot.snapshot()
    r = lot.client.post(
        f"{REC}?{query}",
        content=sample_signal(seed=3).astype("<f4").tobytes(),
        headers=lot.headers["rig"] | F32,
    )
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    for word in words:
        assert word in detail, f"{word!r} not in {detail!r}"
    assert "pattern" not in detail and "100000" not in detail
    assert lot.snapshot() == before


def test_whole_body_errors_read_as_sentences(lot) -> None:
    c, qa = lot.client, lot.headers["qa"]
    r = c.put("/api/v1/lots/R1/criterion", json={"reference_speed_rpm": 3815}, headers=qa)
    detail = r.json()["detail"]
    assert r.status_code == 422 and detail.startswith("body: give both reference_speed_rpm"), detail
    assert "Value error" not in detail and "whole body" not in detail and "got {" not in detail
    r = c.post(
        "/api/v1/lots", content=b'{"code": ', headers=qa | {"Content-Type": "application/json"}
    )
    detail = r.json()["detail"]
    assert r.status_code == 422 and detail.startswith("body: not valid JSON at character"), detail
    assert "application/json" in detail
    r = c.post("/api/v1/lots", headers=qa)
    assert r.status_code == 422 and r.json()["detail"].startswith("body: a JSON object is required")
    r = c.post("/api/v1/lots", json=["R9"], headers=qa)
    assert r.status_code == 422 and r.json()["detail"].startswith("body: must be a JSON object")
    # curl -d without -H 'Content-Type: application/json': say which header is missing.
    r = c.post(
        "/api/v1/lots",
        content=b'{"code": "R9"}',
        headers=qa | {"Content-Type": "application/x-www-form-urlencoded"},
    )
    assert r.status_code == 422 and "Content-Type: application/json" in r.json()["detail"], r.text
    # An optional field may be sent as null.
    r = c.post("/api/v1/lots", json={"code": "R9", "notes": None}, headers=qa)
    assert r.status_code == 201 and r.json()["notes"] == "", r.text


def test_zip_problems_are_one_sentence_each(lot) -> None:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr(
            "manifest.csv", "serial,speed_rpm,file,sample_rate_hz\nZ1,3815,missing.f32,10000\n"
        )
    before = lot.snapshot()
    r = lot.client.post(
        "/api/v1/lots/R1/uploads",
        content=buf.getvalue(),
        headers=lot.headers["rig"] | {"Content-Type": "application/zip"},
    )
    assert r.status_code == 422 and "missing.f32" in r.json()["detail"]
    assert ".." not in r.json()["detail"] and ". Fix manifest.csv" in r.json()["detail"]
    assert lot.snapshot() == before


def test_zip_warnings_are_told_by_their_flag_not_their_wording(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from app.recordings import formats, service

    path = tmp_path / "lot.zip"
    path.write_bytes(
        _zip(
            {
                "manifest.csv": "serial,speed_rpm,file,sample_rate_hz\nZ1,3815,a.f32,10000\n",
                "a.f32": GOOD,
            }
        )
    )
    real = formats.read_lot_manifest

    def with_extra(zf, *a, **k):
        rows, errors = real(zf, *a, **k)
        return rows, [
            *errors,
            formats.LotError("manifest.csv", 1, None, "A note; nothing is left out.", warning=True),
        ]

    monkeypatch.setattr(formats, "read_lot_manifest", with_extra)
    summary = service.check_lot_zip(path)
    assert summary["recordings"] == 1 and summary["warnings"] == [
        "manifest.csv, manifest line 1: A note; nothing is left out."
    ]

    def with_fatal(zf, *a, **k):
        rows, errors = real(zf, *a, **k)
        return rows, [
            *errors,
            formats.LotError("manifest.csv", 2, "x", "Unknown column wording, but a refusal."),
        ]

    monkeypatch.setattr(formats, "read_lot_manifest", with_fatal)
    with pytest.raises(Exception, match="1 problem"):
        service.check_lot_zip(path)


def test_a_concurrent_identical_upload_meets_the_unique_key_and_gets_200(
    lot, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Two identical uploads racing on a server database can both miss the repeat look-up;
    # the second insert then hits uq_recordings_bearing_speed_sha. Simulated here by
    # hiding the first recording from the look-up once: the answer must be the 200 of
    # a repeat, with the existing id, and nothing new stored.
    from app.recordings import write

    body = sample_signal(seed=41).astype("<f4").tobytes()
    url = f"{REC}?speed_rpm=3515&sample_rate_hz={FS:g}"
    h = lot.headers["rig"] | F32
    first = lot.client.post(url, content=body, headers=h)
    assert first.status_code == 201, first.text
    before = lot.snapshot()
    real, calls = write.same_recording_and_top_repeat, []

    def missed_once(*args):
        calls.append(args)
        same, top = real(*args)
        return (None, top) if len(calls) == 1 else (same, top)

    monkeypatch.setattr(write, "same_recording_and_top_repeat", missed_once)
    again = lot.client.post(url, content=body, headers=h)
    assert len(calls) == 2  # the insert failed on the unique key, the retry found the row
    assert again.status_code == 200, again.text
    assert again.json()["id"] == first.json()["id"] and again.json()["duplicate"] is True
    assert lot.snapshot() == before


def test_ingest_workers_0_analyses_in_threads(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import asyncio
    from concurrent.futures import ThreadPoolExecutor

    from app.core.settings import Settings
    from app.jobs.pool import IngestPool
    from app.recordings import service

    monkeypatch.setenv("BEARING_SCREEN_INGEST_WORKERS", "0")
    assert Settings().ingest_workers == 0
    path = tmp_path / "a.f32"
    path.write_bytes(GOOD)
    kwargs = {
        "filename": None,
        "content_type": "application/octet-stream",
        "sample_rate_hz": FS,
        "units": "m/s^2",
    }
    pool = IngestPool(0)
    try:
        pool.warm_up()
        # A loop of its own in a thread of its own: this worker's thread may already run one
        # (Playwright's sync API, kept for the session by the browser tests).
        with ThreadPoolExecutor(1) as thread:
            got = thread.submit(asyncio.run, pool.run(service.analyse, path, **kwargs)).result()
    finally:
        pool.shutdown()
    assert got == service.analyse(path, **kwargs)


@pytest.mark.parametrize("path", ["/api/v1/recordings/{}", "/api/v1/recordings/{}/raw"])
def test_recording_id_beyond_the_database_range_is_422(lot, path: str) -> None:
    """An id over SQLite's INTEGER range is refused naming the field, not a 500."""
    r = lot.client.get(path.format(2**63), headers=lot.headers["viewer"])
    assert r.status_code == 422, r.text
    assert "recording_id" in r.json()["detail"]
    assert str(2**53 - 1) in r.json()["detail"]
    r = lot.client.get(path.format(-(2**70)), headers=lot.headers["viewer"])
    assert r.status_code == 422 and "recording_id" in r.json()["detail"], r.text


@pytest.mark.parametrize(
    "body,words",
    [(b'{"code": "\xe9"}', ["byte 11", "UTF-8"]), (b"[" * 100_000 + b"]" * 100_000, ["nested"])],
    ids=["not utf-8", "nested too deep"],
)
def test_json_body_that_is_not_text_is_a_422_that_says_so(
    lot, body: bytes, words: list[str]
) -> None:
    """FastAPI's bare 400 'There was an error parsing the body' (undocumented, says nothing
    of the fix) is a 422 like any other invalid JSON body."""
    before = lot.snapshot()
    r = lot.client.post(
        "/api/v1/lots",
        content=body,
        headers=lot.headers["qa"] | {"Content-Type": "application/json"},
    )
    detail = r.json()["detail"]
    assert r.status_code == 422 and detail.startswith("body: not valid JSON"), r.text
    for word in words + ["application/json"]:
        assert word in detail, f"{word!r} not in {detail!r}"
    assert lot.snapshot() == before


def test_a_target_not_found_is_asked_again_once_it_exists(lot) -> None:
    # Found lots and bearings are remembered (they are never deleted); a miss is not: the
    # upload to a bearing made after its 404 is taken, and the next one too.
    c, qa, rig = lot.client, lot.headers["qa"], lot.headers["rig"] | F32
    url = "/api/v1/lots/R1/bearings/LATER/recordings?speed_rpm={}&sample_rate_hz=" + f"{FS:g}"
    missing = c.post(url.format(1200), content=GOOD, headers=rig)
    assert missing.status_code == 404, missing.text
    made = c.post("/api/v1/lots/R1/bearings", json={"serial": "LATER"}, headers=qa)
    assert made.status_code == 201, made.text
    for speed in (1200, 1300):
        taken = c.post(url.format(speed), content=GOOD, headers=rig)
        assert taken.status_code == 201, taken.text
