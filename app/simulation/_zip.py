"""A simulated lot as a zip in the lot format: ``manifest.csv`` + one file per recording.

The zip is read by ``app.recordings.formats`` (``iter_lot_zip``), so the demo,
the tests and the benchmarks feed the same code path the QA staff use.
"""

from __future__ import annotations

import csv
import io
import zipfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import IO

import numpy as np
from nptdms import ChannelObject, TdmsWriter
from scipy.io import savemat, wavfile

from app.recordings.formats import G_M_S2
from app.simulation._lot import SimulatedLot

__all__ = [
    "FORMATS",
    "MANIFEST_COLUMNS",
    "encode_recording",
    "lot_zip_bytes",
    "recording_formats",
    "write_lot_zip",
]

FORMATS = ("csv", "wav", "npy", "f32", "tdms", "mat")
"""Every recording format a lot zip may hold, as :func:`encode_recording` writes them."""
MANIFEST_COLUMNS = (
    "serial",
    "speed_rpm",
    "file",
    "sample_rate_hz",
    "units",
    "repeat",
    "role",
    "grease_fraction",
)
"""The manifest.csv header of a simulated lot."""


def encode_recording(
    samples: np.ndarray, rate_hz: float, fmt: str, *, with_time: bool = False
) -> bytes:
    """The bytes of one recording in a lot file format (values in the caller's unit).

    Parameters
    ----------
    samples : ndarray
    rate_hz : float
        Sample rate [Hz].
    fmt : str
        ``csv`` (one value column with a header, or ``time_s`` + value when
        ``with_time``), ``wav`` (float32), ``npy``, ``f32`` (raw LE), ``tdms``
        (``wf_increment`` set), ``mat`` (an Nx1 variable and a scalar ``fs``).

    Returns
    -------
    bytes
    """
    x = np.asarray(samples, dtype=np.float32)
    buf = io.BytesIO()
    if fmt == "f32":
        return x.astype("<f4").tobytes()
    if fmt == "npy":
        np.save(buf, x)
    elif fmt == "csv":
        if with_time:
            t = np.arange(x.size) / rate_hz
            body = "\n".join(f"{a:.9g},{v:.7g}" for a, v in zip(t, x, strict=True))
            return ("time_s,acceleration\n" + body + "\n").encode()
        return ("acceleration\n" + "\n".join(f"{v:.7g}" for v in x) + "\n").encode()
    elif fmt == "wav":
        wavfile.write(buf, int(round(rate_hz)), x)
    elif fmt == "tdms":
        channel = ChannelObject(
            "vibration", "acceleration", x, properties={"wf_increment": 1.0 / rate_hz}
        )
        with TdmsWriter(buf) as writer:
            writer.write_segment([channel])
    elif fmt == "mat":
        savemat(buf, {"acceleration": x.astype(float)[:, None], "fs": float(rate_hz)})
    else:
        raise ValueError(f"unknown format {fmt!r}; expected one of {', '.join(FORMATS)}")
    return buf.getvalue()


def _formats(fmt: str | Sequence[str]) -> tuple[str, ...]:
    formats = (fmt,) if isinstance(fmt, str) else tuple(fmt)
    bad = set(formats) - set(FORMATS)
    if bad or not formats:
        raise ValueError(f"unknown formats {sorted(bad)}; expected some of {FORMATS}")
    return formats


def recording_formats(n_recordings: int, fmt: str | Sequence[str]) -> dict[str, int]:
    """How many of ``n_recordings`` :func:`write_lot_zip` writes in each format of ``fmt``."""
    formats = _formats(fmt)
    counts = dict.fromkeys(formats, 0)
    for k in range(n_recordings):
        counts[formats[k % len(formats)]] += 1
    return counts


def _write_zip(
    target: Path | IO[bytes],
    lot: SimulatedLot,
    formats: tuple[str, ...],
    serials: Iterable[str] | None,
    g_every: int,
    csv_time: bool,
    compress: bool,
) -> None:
    """The zip of :func:`write_lot_zip` to a path or a binary file."""
    wanted = set(serials) if serials is not None else None
    bearings = {b.serial: b for b in lot.bearings}
    manifest = io.StringIO()
    writer = csv.writer(manifest, lineterminator="\n")
    writer.writerow(MANIFEST_COLUMNS)
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    recordings = [r for r in lot.recordings if wanted is None or r.serial in wanted]
    with zipfile.ZipFile(target, "w", compression=method) as zf:
        for k, rec in enumerate(recordings):
            fmt = formats[k % len(formats)]
            in_g = g_every > 0 and k % g_every == g_every - 1
            with_time = csv_time and (k // len(formats)) % 2 == 1
            samples = rec.samples_m_s2.astype(np.float64) / G_M_S2 if in_g else rec.samples_m_s2
            name = f"recordings/{rec.serial}/{rec.serial}_{rec.speed_rpm:g}rpm_r{rec.repeat}.{fmt}"
            zf.writestr(
                name, encode_recording(samples, rec.sample_rate_hz, fmt, with_time=with_time)
            )
            grease = bearings[rec.serial].grease_fraction
            writer.writerow(
                [
                    rec.serial,
                    f"{rec.speed_rpm:g}",
                    name,
                    f"{rec.sample_rate_hz:g}",
                    "g" if in_g else "m/s^2",
                    rec.repeat,
                    bearings[rec.serial].role,
                    "" if grease is None else f"{grease:g}",
                ]
            )
        zf.writestr("manifest.csv", manifest.getvalue())


def write_lot_zip(
    lot: SimulatedLot,
    path: str | Path,
    *,
    fmt: str | Sequence[str] = "f32",
    serials: Iterable[str] | None = None,
    g_every: int = 0,
    csv_time: bool = False,
    compress: bool = False,
) -> Path:
    """Write the lot (or the named bearings of it) as a zip in the lot format.

    Parameters
    ----------
    lot : SimulatedLot
    path : str or Path
        The zip to write (parent folders created).
    fmt : str or sequence of str
        The recordings' file format, or formats taken in turn (recording k in
        ``fmt[k % len(fmt)]``; :data:`FORMATS`).
    serials : iterable of str, optional
        Only these bearings.
    g_every : int
        Every ``g_every``-th recording in g instead of m/s^2 (``units`` column ``g``;
        0: never).
    csv_time : bool
        Half of the CSV files (every other round of the formats) with a ``time_s`` column.
    compress : bool
        Deflate the members (default: stored, as rigs' zips of float data mostly are).

    Returns
    -------
    Path
    """
    formats = _formats(fmt)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _write_zip(path, lot, formats, serials, g_every, csv_time, compress)
    return path


def lot_zip_bytes(
    lot: SimulatedLot,
    *,
    fmt: str | Sequence[str] = "f32",
    serials: Iterable[str] | None = None,
    g_every: int = 0,
    csv_time: bool = False,
    compress: bool = False,
) -> bytes:
    """The zip of :func:`write_lot_zip` as bytes."""
    buf = io.BytesIO()
    _write_zip(buf, lot, _formats(fmt), serials, g_every, csv_time, compress)
    return buf.getvalue()
