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

from app.recordings.formats._decoded import RecordingError
from app.recordings.formats.manifest import (
    ZIP_READ_ERRORS,
    LotError,
    LotZipError,
    ManifestRow,
    read_lot_manifest,
)
from app.recordings.formats.recording import parse_recording
from app.recordings.formats.zip_limits import ZipLimitError, ZipLimits, read_bounded

DEFAULT_MAX_MEMBER_BYTES = ZipLimits().max_member_bytes
"""Largest recording inflated from a zip by default (64 MiB), against zip bombs."""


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
    source: str | Path | BinaryIO, *, limits: ZipLimits | None = None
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
    limits : ZipLimits, optional
        What a member and the manifest may inflate to (zip bombs); default
        :class:`ZipLimits`'s. Actual inflated bytes are counted, not declared sizes.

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
        rows, errors = read_lot_manifest(zf, limits)
    except BaseException:
        zf.close()
        raise
    return _iter_entries(zf, rows, errors, limits or ZipLimits())


def _iter_entries(
    zf: zipfile.ZipFile, rows: list[ManifestRow], errors: list[LotError], limits: ZipLimits
) -> Iterator[LotEntry | LotError]:
    with zf:
        yield from errors
        for row in rows:
            yield _read_entry(zf, row, limits)


def _read_entry(zf: zipfile.ZipFile, row: ManifestRow, limits: ZipLimits) -> LotEntry | LotError:
    """The row's recording read from the zip and parsed, or the reason it cannot be."""
    info = zf.getinfo(row.member)
    try:
        data = read_bounded(
            zf,
            info,
            limits,
            limit=limits.max_member_bytes,
            setting="BEARING_SCREEN_MAX_MEMBER_MIB",
        )
    except ZipLimitError as exc:
        return LotError(row.file, row.row, "file", f"The recording is refused: {exc.message}.")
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
