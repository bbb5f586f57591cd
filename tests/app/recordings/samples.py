"""Recordings the ingest tests post: a test signal in every format, and the lot they go to.

Shared by tests/app/recordings/test_recordings.py (what is stored) and
tests/app/recordings/test_recording_refusals.py (what is refused).
"""

from __future__ import annotations

import io

import numpy as np
import scipy.io
from nptdms import ChannelObject, TdmsWriter
from scipy.io import wavfile

from tests.servers import Service

FS = 10_000.0
REC = "/api/v1/lots/R1/bearings/B1/recordings"


def sample_signal(seed: int = 0, n: int = 4096) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    return (0.3 * np.sin(2 * np.pi * 700 * t) + 0.05 * rng.normal(size=n)).astype(np.float32)


def npy_bytes(x: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, x)
    return buf.getvalue()


def wav_bytes(x: np.ndarray) -> bytes:
    buf = io.BytesIO()
    wavfile.write(buf, int(FS), x)
    return buf.getvalue()


def mat_bytes(x: np.ndarray) -> bytes:
    buf = io.BytesIO()
    scipy.io.savemat(buf, {"acc": x.reshape(-1, 1), "fs": FS})
    return buf.getvalue()


def tdms_bytes(x: np.ndarray) -> bytes:
    buf = io.BytesIO()
    with TdmsWriter(buf) as w:
        w.write_segment(
            [ChannelObject("g", "acc", x.astype(np.float64), properties={"wf_increment": 1.0 / FS})]
        )
    return buf.getvalue()


def csv_bytes(x: np.ndarray) -> bytes:
    return ("acceleration\n" + "\n".join(f"{v!r}" for v in x.tolist()) + "\n").encode()


FORMATS = {
    "csv": ("text/csv", csv_bytes, True),
    "wav": ("audio/wav", wav_bytes, False),
    "npy": ("application/x-npy", npy_bytes, True),
    "f32": ("application/octet-stream", lambda x: x.astype("<f4").tobytes(), True),
    "tdms": ("application/x-tdms", tdms_bytes, False),
    "mat": ("application/x-matlab-data", mat_bytes, False),
}


def make_lot(service: Service):
    """Lot R1 with bearing B1 in ``service`` (each test module has its own service)."""
    c, qa = service.client, service.headers["qa"]
    assert c.post("/api/v1/lots", json={"code": "R1"}, headers=qa).status_code == 201
    assert c.post("/api/v1/lots/R1/bearings", json={"serial": "B1"}, headers=qa).status_code == 201
    return service
