"""A lot zip read one recording at a time: its manifest checked first, then each file parsed.

Only one recording is in memory at a time; a recording that cannot be read
or parsed is a :class:`LotError` and the others go on.
"""

from __future__ import annotations

import hashlib
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np

from app.recordings.formats._common import RecordingError
from app.recordings.formats.manifest import (
    ZIP_READ_ERRORS,
    LotError,
    LotZipError,
    ManifestRow,
    read_lot_manifest,
)
from app.recordings.formats.recording import parse_recording

DEFAULT_MAX_MEMBER_BYTES = 1 << 30
"""Largest uncompressed recording read from a zip (1 GiB), against zip bombs."""


@dataclass(frozen=True)
class LotEntry:
    """A manifest row with its recording read and parsed.

    The row's fields (``file`` as the manifest names it), plus ``data`` (the
    member's raw bytes), ``sha256`` (hex of ``data``), ``samples_m_s2``,
    ``sample_rate_hz`` (resolved: the file's or the manifest's) and
    ``source_format``.
    """

    serial: str
    speed_rpm: float
    file: str
    units: str
    repeat: int
    role: str
    grease_fraction: float | None
    variable: str | None
    row: int
    data: bytes = field(repr=False)
    sha256: str
    samples_m_s2: np.ndarray = field(repr=False)
    sample_rate_hz: float
    source_format: str


_FROM_ROW = (
    "serial",
    "speed_rpm",
    "file",
    "units",
    "repeat",
    "role",
    "grease_fraction",
    "variable",
    "row",
)
"""The fields a LotEntry takes from its ManifestRow as they are."""


def iter_lot_zip(
    source: str | Path | BinaryIO, *, max_member_bytes: int = DEFAULT_MAX_MEMBER_BYTES
) -> Iterator[LotEntry | LotError]:
    """Read a lot zip one recording at a time.

    The zip and its manifest are opened and checked at once (so a zip that
    cannot be read raises here, not on the first ``next``). Manifest problems
    come first, as :class:`LotError`; then each valid manifest row gives a
    :class:`LotEntry`, or a :class:`LotError` when its recording cannot be
    read or parsed (the others go on). Only one recording is in memory at a
    time.

    Parameters
    ----------
    source : str, Path or binary file
        The zip (a seekable file object is read in place).
    max_member_bytes : int
        Largest uncompressed recording accepted [bytes] (zip bombs).

    Returns
    -------
    iterator of LotEntry or LotError

    Raises
    ------
    LotZipError
        Not a zip, or no usable manifest.csv.
    """
    try:
        zf = zipfile.ZipFile(source)
    except (zipfile.BadZipFile, OSError) as exc:
        raise LotZipError(
            f"The lot cannot be read as a zip file ({exc}). Zip the folder with the recordings "
            f"and manifest.csv, and upload the .zip."
        ) from None
    try:
        rows, errors = read_lot_manifest(zf)
    except BaseException:
        zf.close()
        raise
    return _iter_entries(zf, rows, errors, max_member_bytes)


def _iter_entries(
    zf: zipfile.ZipFile, rows: list[ManifestRow], errors: list[LotError], max_member_bytes: int
) -> Iterator[LotEntry | LotError]:
    with zf:
        yield from errors
        for row in rows:
            yield _read_entry(zf, row, max_member_bytes)


def _read_entry(
    zf: zipfile.ZipFile, row: ManifestRow, max_member_bytes: int
) -> LotEntry | LotError:
    """The row's recording read from the zip and parsed, or the reason it cannot be."""
    info = zf.getinfo(row.member)
    if info.file_size > max_member_bytes:
        return LotError(
            row.file,
            row.row,
            "file",
            f"The recording is {info.file_size / 2**20:.0f} MiB uncompressed, more than "
            f"the {max_member_bytes / 2**20:.0f} MiB allowed; split it into shorter "
            f"recordings.",
        )
    try:
        data = zf.read(info)
    except ZIP_READ_ERRORS as exc:
        return LotError(
            row.file,
            row.row,
            "file",
            f"The recording cannot be read from the zip ({exc}); the zip is "
            f"damaged. Zip the lot again.",
        )
    try:
        parsed = parse_recording(
            data,
            filename=row.member,
            sample_rate_hz=row.sample_rate_hz,
            units=row.units,
            variable=row.variable,
        )
    except RecordingError as exc:
        return LotError(row.file, row.row, exc.field or "file", exc.message)
    return LotEntry(
        **{name: getattr(row, name) for name in _FROM_ROW},
        data=data,
        sha256=hashlib.sha256(data).hexdigest(),
        samples_m_s2=parsed.samples_m_s2,
        sample_rate_hz=parsed.sample_rate_hz,
        source_format=parsed.source_format,
    )
