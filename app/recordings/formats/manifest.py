"""The lot zip's manifest.csv: where it is, what its header and lines say, every problem named.

A lot is a zip of recordings with one ``manifest.csv`` (at the top, or in the
one folder the zip holds), one line per recording: ``serial,speed_rpm,file``
and optional columns. :func:`read_lot_manifest` checks every line and lists
each problem as a :class:`LotError` (file, manifest line, column, message);
a manifest that cannot be read at all is a :class:`LotZipError`.
"""

from __future__ import annotations

import csv
import io
import posixpath
import re
import zipfile
import zlib
from dataclasses import dataclass
from typing import Any

from app.core.bearing_roles import BEARING_ROLES, REFERENCE, TO_SCREEN
from app.recordings.formats._decoded import RecordingError, units_factor
from app.recordings.formats.zip_limits import (
    LotZipError,
    ZipLimitError,
    ZipLimits,
    check_lines,
    read_bounded,
)
from engine import finite_or_none

__all__ = ["LotError", "LotZipError", "ManifestRow", "read_lot_manifest"]

MANIFEST_NAME = "manifest.csv"
REQUIRED_COLUMNS = ("serial", "speed_rpm", "file")
OPTIONAL_COLUMNS = ("sample_rate_hz", "units", "repeat", "role", "grease_fraction", "variable")
KNOWN_COLUMNS = REQUIRED_COLUMNS + OPTIONAL_COLUMNS
MAX_SPEED_RPM = 100_000
"""Fastest shaft speed set point accepted [rpm] (manifest, upload and screening)."""
MAX_REPEAT = 1_000_000
"""Largest repeat number (query or manifest): the next one is max + 1, kept far from the
database's INTEGER limit."""
ZIP_READ_ERRORS = (
    zipfile.BadZipFile,
    OSError,
    EOFError,
    ValueError,
    NotImplementedError,
    RuntimeError,
    zlib.error,
)
"""What reading a damaged, encrypted or oddly compressed zip entry raises (bad CRC, no
password, an unsupported compression method, a corrupt deflate stream)."""


@dataclass(frozen=True)
class LotError:
    """One problem in a lot zip, pointing at the file, manifest line and column.

    Attributes
    ----------
    file : str or None
        The recording (as the manifest names it) or ``manifest.csv``.
    row : int or None
        Line number in manifest.csv (the header is line 1).
    column : str or None
        Manifest column at fault.
    message : str
        What is wrong and what to do.
    warning : bool
        True for a problem that refuses nothing (an unknown manifest column,
        which is ignored); False when a recording or line was left out.
    """

    file: str | None
    row: int | None
    column: str | None
    message: str
    warning: bool = False

    def __str__(self) -> str:
        where = ", ".join(
            p
            for p in (
                self.file or "",
                f"manifest line {self.row}" if self.row is not None else "",
                f"column {self.column}" if self.column else "",
            )
            if p
        )
        return f"{where}: {self.message}" if where else self.message


@dataclass(frozen=True)
class ManifestRow:
    """One valid line of manifest.csv.

    Attributes
    ----------
    serial : str
    speed_rpm : float
        Speed set point [rpm].
    file : str
        The recording's path as the manifest gives it (relative to manifest.csv).
    member : str
        Its member name inside the zip.
    sample_rate_hz : float or None
        [Hz], when the manifest gives it.
    units : str
        ``m/s^2`` or ``g``.
    repeat : int
        1, 2, ... per (serial, speed).
    role : str
        ``reference`` or ``unknown``.
    grease_fraction : float or None
        Known grease fraction of a reference (1.0 nominal, 0.5, 0.25 ...).
    variable : str or None
        .mat variable / TDMS channel.
    row : int
        Line number in manifest.csv (the header is line 1).
    """

    serial: str
    speed_rpm: float
    file: str
    member: str
    sample_rate_hz: float | None = None
    units: str = "m/s^2"
    repeat: int = 1
    role: str = TO_SCREEN
    grease_fraction: float | None = None
    variable: str | None = None
    row: int = 0


def _unsafe_path(name: str) -> bool:
    """Absolute, drive-lettered or ``..`` paths would escape the lot: refuse them."""
    n = name.replace("\\", "/")
    return n.startswith("/") or bool(re.match(r"^[A-Za-z]:", n)) or ".." in n.split("/")


def _normalise(name: str) -> str:
    """Zip member names compared as forward-slash paths without ``./``."""
    n = name.replace("\\", "/")
    while n.startswith("./"):
        n = n[2:]
    return posixpath.normpath(n) if n else n


def _find_manifest(zf: zipfile.ZipFile) -> tuple[str, str]:
    """(manifest member, its folder): at the root, or in the one top folder of a zipped folder."""
    found = [
        n
        for n in zf.namelist()
        if not _unsafe_path(n)
        and posixpath.basename(n.replace("\\", "/")).lower() == MANIFEST_NAME
        and not n.startswith("__MACOSX/")
    ]
    if not found:
        raise LotZipError(
            f"The zip has no {MANIFEST_NAME}. Add a {MANIFEST_NAME} at the top of the zip with "
            f"the columns serial,speed_rpm,file (optional: {','.join(OPTIONAL_COLUMNS)}), one "
            f"line per recording.",
            file=MANIFEST_NAME,
        )
    depth = min(n.count("/") for n in found)
    top = [n for n in found if n.count("/") == depth]
    if len(top) > 1:
        raise LotZipError(
            f"The zip holds {len(top)} {MANIFEST_NAME} files ({', '.join(top)}); put one lot "
            f"per zip.",
            file=MANIFEST_NAME,
        )
    return top[0], posixpath.dirname(top[0].replace("\\", "/"))


class _RowReader:
    """Checks one manifest line, collecting every problem on it (not only the first)."""

    def __init__(
        self,
        cells: list[str],
        index: dict[str, int],
        n_header: int,
        row_no: int,
        base: str,
        members: dict[str, str],
    ) -> None:
        self.cells, self.index, self.row_no = cells, index, row_no
        self.base, self.members = base, members
        self.errors: list[LotError] = []
        self.file = self.cell("file")
        if any(c.strip() for c in cells[n_header:]):  # empty trailing fields (Excel) are harmless
            self.bad(
                "file",
                f"This line has {len(cells)} fields but the header has {n_header}; "
                f"check for a stray comma (quote values that contain commas).",
            )

    def cell(self, col: str) -> str:
        """The stripped text of a column on this line ("" when the line or header lacks it)."""
        j = self.index.get(col)
        return self.cells[j].strip() if j is not None and j < len(self.cells) else ""

    def bad(self, col: str, message: str) -> None:
        """Note a problem in a column of this line."""
        self.errors.append(LotError(self.file or None, self.row_no, col, message))

    def read(self) -> dict[str, Any]:
        """The line's values by :class:`ManifestRow` field (``repeat`` None when not given);
        every problem found is in :attr:`errors`, in column order."""
        serial = self.serial()
        speed = self.speed_rpm()
        member = self.member()
        rate = self.sample_rate_hz()
        units = self.units()
        bearing_role = self.role()
        grease = self.grease_fraction(bearing_role)
        repeat = self.repeat()
        return {
            "serial": serial,
            "speed_rpm": speed,
            "file": self.file,
            "member": member,
            "sample_rate_hz": rate,
            "units": units,
            "repeat": repeat,
            "role": bearing_role,
            "grease_fraction": grease,
            "variable": self.cell("variable") or None,
            "row": self.row_no,
        }

    def serial(self) -> str:
        """The bearing's serial (not empty)."""
        serial = self.cell("serial")
        if not serial:
            self.bad("serial", "The serial is empty; every line needs the bearing's serial number.")
        return serial

    def speed_rpm(self) -> float | None:
        """The speed set point [rpm], in (0, MAX_SPEED_RPM]."""
        speed_text = self.cell("speed_rpm")
        speed = finite_or_none(speed_text)
        if speed is None:
            self.bad(
                "speed_rpm",
                f"The speed {speed_text!r} is not a number; give the shaft "
                f"speed in rpm, e.g. 3815.",
            )
        elif not 0 < speed <= MAX_SPEED_RPM:
            self.bad(
                "speed_rpm",
                f"The speed {speed_text} rpm is outside (0, "
                f"{MAX_SPEED_RPM:.0f}] rpm; give the shaft speed in rpm.",
            )
        return speed

    def member(self) -> str | None:
        """The zip member the ``file`` column names (relative to manifest.csv, inside the lot)."""
        if not self.file:
            self.bad("file", "The file is empty; name the recording's path inside the zip.")
            return None
        if _unsafe_path(self.file):
            self.bad(
                "file",
                f"The path {self.file!r} points outside the lot (an absolute path or "
                f"'..'); it was refused. Name files relative to manifest.csv.",
            )
            return None
        member = self.members.get(
            _normalise(posixpath.join(self.base, self.file.replace("\\", "/")))
        )
        if member is None:
            self.bad(
                "file",
                f"The zip has no file {self.file!r}. Check the name's spelling "
                f"and folder (paths are relative to manifest.csv).",
            )
        return member

    def sample_rate_hz(self) -> float | None:
        """The sample rate [Hz] when given (> 0), else None."""
        rate_text = self.cell("sample_rate_hz")
        if not rate_text:
            return None
        rate = finite_or_none(rate_text)
        if rate is None or rate <= 0:
            self.bad(
                "sample_rate_hz",
                f"The sample rate {rate_text!r} is not a positive "
                f"number of Hz; give it in samples per second, e.g. "
                f"51200.",
            )
        return rate

    def units(self) -> str:
        """The samples' units (default m/s^2)."""
        units = self.cell("units") or "m/s^2"
        try:
            units_factor(units)
        except RecordingError as exc:
            self.bad("units", exc.message)
        return units

    def role(self) -> str:
        """``reference`` or ``unknown`` (the default), lower case."""
        bearing_role = (self.cell("role") or TO_SCREEN).lower()
        if bearing_role not in BEARING_ROLES:
            self.bad(
                "role",
                f"The role {self.cell('role')!r} is not one of reference, unknown. "
                f"Use 'reference' for a bearing of known grease, 'unknown' for one "
                f"to screen.",
            )
        return bearing_role

    def grease_fraction(self, bearing_role: str) -> float | None:
        """The known grease fraction in (0, 1]; a reference needs one."""
        grease_text = self.cell("grease_fraction")
        if grease_text:
            grease = finite_or_none(grease_text)
            if grease is None or not 0 < grease <= 1:
                self.bad(
                    "grease_fraction",
                    f"The grease fraction {grease_text!r} is outside "
                    f"(0, 1]; give e.g. 1.0 (nominal), 0.5 or 0.25.",
                )
            return grease
        if bearing_role == REFERENCE:
            self.bad(
                "grease_fraction",
                "A reference bearing needs its grease_fraction (1.0 for "
                "nominal, e.g. 0.5 or 0.25 for under-lubricated).",
            )
        return None

    def repeat(self) -> int | None:
        """The repeat number when given (1 to MAX_REPEAT), else None."""
        repeat_text = self.cell("repeat")
        if not repeat_text:
            return None
        rv = finite_or_none(repeat_text)
        if rv is None or rv < 1 or rv != int(rv) or rv > MAX_REPEAT:
            self.bad(
                "repeat",
                f"The repeat {repeat_text!r} is not a whole number from 1 to {MAX_REPEAT}.",
            )
            return None
        return int(rv)


def read_lot_manifest(
    zf: zipfile.ZipFile, limits: ZipLimits | None = None
) -> tuple[list[ManifestRow], list[LotError]]:
    """Read and check manifest.csv of an open lot zip.

    Parameters
    ----------
    zf : zipfile.ZipFile
        The lot, open for reading.
    limits : ZipLimits, optional
        Bytes and lines the manifest may have (default: :class:`ZipLimits`'s).

    Returns
    -------
    rows : list of ManifestRow
        The valid lines, in manifest order.
    errors : list of LotError
        One per problem (file, manifest line, column, message); a line with
        errors is left out of ``rows`` and does not stop the others. Zip
        entries with an absolute or ``..`` path are listed here and never read.

    Raises
    ------
    LotZipError
        No manifest.csv, it is not text, or it lacks a required column.
    ZipLimitError
        The manifest inflates past ``limits``' bytes or lines, or is a bomb.
    """
    manifest_name, base = _find_manifest(zf)
    members, errors = _safe_members(zf)
    text = _manifest_text(zf, manifest_name, limits or ZipLimits())
    lines = list(csv.reader(io.StringIO(text)))
    header_index, header = _header(lines)
    errors += _unknown_columns(header, header_index + 1, lines[header_index + 1 :])
    index = {c: header.index(c) for c in KNOWN_COLUMNS if c in header}
    rows: list[ManifestRow] = []
    repeats = _Repeats()
    for i in range(header_index + 1, len(lines)):
        if not any(c.strip() for c in lines[i]):
            continue
        reader = _RowReader(lines[i], index, len(header), i + 1, base, members)
        values = reader.read()
        if reader.errors:
            errors.extend(reader.errors)
            continue
        duplicate = repeats.number(values)
        if duplicate is not None:
            errors.append(duplicate)
            continue
        rows.append(ManifestRow(**values))
    return rows, errors


def _safe_members(zf: zipfile.ZipFile) -> tuple[dict[str, str], list[LotError]]:
    """The zip's files by normalised name, and a refusal of each that would leave the lot."""
    errors: list[LotError] = []
    members: dict[str, str] = {}
    for info in zf.infolist():
        if info.is_dir():
            continue
        if _unsafe_path(info.filename):
            errors.append(
                LotError(
                    info.filename,
                    None,
                    None,
                    f"The zip entry {info.filename!r} points outside the lot (an absolute path or "
                    f"'..'); it was refused and not read. Zip the lot's folder with relative paths.",
                )
            )
            continue
        members[_normalise(info.filename)] = info.filename
    return members, errors


def _manifest_text(zf: zipfile.ZipFile, manifest_name: str, limits: ZipLimits) -> str:
    """The manifest as text (UTF-8, an Excel byte-order mark dropped), within ``limits``."""
    try:
        raw = read_bounded(
            zf,
            zf.getinfo(manifest_name),
            limits,
            limit=limits.max_manifest_bytes,
            setting="BEARING_SCREEN_MAX_MANIFEST_MIB",
            check_ratio=False,
        )
    except ZipLimitError:
        raise
    except ZIP_READ_ERRORS as exc:
        raise LotZipError(
            f"{MANIFEST_NAME} cannot be unpacked from the zip ({exc}); the zip is damaged, "
            f"encrypted or uses a compression other than deflate. Zip the lot again without "
            f"a password.",
            file=MANIFEST_NAME,
        ) from None
    check_lines(raw, limits)
    if raw.startswith(b"\xef\xbb\xbf"):  # Excel's UTF-8 byte-order mark
        raw = raw[3:]
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line_no = raw[: exc.start].count(b"\n") + 1
        raise LotZipError(
            f"{MANIFEST_NAME} is not UTF-8 text (line {line_no} has a byte that UTF-8 does not "
            f"allow, e.g. an accented letter saved as Latin-1); save it as CSV (UTF-8).",
            file=MANIFEST_NAME,
            row=line_no,
        ) from None


def _header(lines: list[list[str]]) -> tuple[int, list[str]]:
    """(index of the header line, its column names in lower case): the first non-blank line,
    with the required columns, separated by commas."""
    header_index = next((i for i, r in enumerate(lines) if any(c.strip() for c in r)), None)
    if header_index is None:
        raise LotZipError(
            f"{MANIFEST_NAME} is empty; its first line must be the header serial,speed_rpm,file.",
            file=MANIFEST_NAME,
            row=1,
        )
    header = [c.strip().lower() for c in lines[header_index]]
    header_row = header_index + 1
    if len(header) == 1:
        sep = next((d for d in (";", "\t", "|") if d in header[0]), None)
        if sep is not None and set(REQUIRED_COLUMNS) <= {c.strip() for c in header[0].split(sep)}:
            shown = "a tab" if sep == "\t" else repr(sep)
            raise LotZipError(
                f"{MANIFEST_NAME} separates its columns with {shown}, not with commas (its "
                f"header is {lines[header_index][0]!r}). Save it as comma-separated CSV, e.g. "
                f"serial,speed_rpm,file.",
                file=MANIFEST_NAME,
                row=header_row,
            )
    for col in REQUIRED_COLUMNS:
        if col not in header:
            raise LotZipError(
                f"{MANIFEST_NAME} has no column {col!r} (its header is {','.join(header)}). The "
                f"header needs serial,speed_rpm,file; optional: {','.join(OPTIONAL_COLUMNS)}.",
                file=MANIFEST_NAME,
                row=header_row,
                column=col,
            )
    return header_index, header


def _unknown_columns(header: list[str], header_row: int, body: list[list[str]]) -> list[LotError]:
    """Warnings (nothing refused) for named columns the manifest does not know, and for an
    unnamed column that holds values; an unnamed empty one (a trailing comma) is no news."""
    warnings = [
        LotError(
            MANIFEST_NAME,
            header_row,
            col or None,
            f"Unknown column {col!r}; it is ignored. Known columns: {','.join(KNOWN_COLUMNS)}.",
            warning=True,
        )
        for col in header
        if col and col not in KNOWN_COLUMNS
    ]
    unnamed = [j for j, c in enumerate(header) if not c]
    used = [j for j in unnamed if any(j < len(r) and r[j].strip() for r in body)]
    if used:
        warnings.append(
            LotError(
                MANIFEST_NAME,
                header_row,
                None,
                f"Unknown column: column {used[0] + 1} has values but no name in the header; they "
                f"are ignored. "
                f"Name it (known columns: {','.join(KNOWN_COLUMNS)}) or remove it.",
                warning=True,
            )
        )
    return warnings


class _Repeats:
    """Repeat numbers per bearing and speed: the next by order of appearance, no two alike."""

    def __init__(self) -> None:
        self.seen: dict[tuple[str, float, int], int] = {}
        self.counts: dict[tuple[str, float], int] = {}

    def number(self, values: dict[str, Any]) -> LotError | None:
        """Set ``values["repeat"]`` when the line gives none; the error of a repeat already
        on an earlier line (that line is then left out), else None."""
        key = (values["serial"], values["speed_rpm"])
        self.counts[key] = self.counts.get(key, 0) + 1
        if values["repeat"] is None:
            values["repeat"] = self.counts[key]  # order of appearance per serial and speed
        dup = self.seen.get((*key, values["repeat"]))
        if dup is not None:
            return LotError(
                values["file"],
                values["row"],
                "repeat",
                f"Bearing {key[0]} at {key[1]:g} rpm, repeat {values['repeat']}, is already on "
                f"manifest line {dup}. Give the repeats distinct numbers in the repeat column, "
                f"or remove the duplicate line.",
            )
        self.seen[(*key, values["repeat"])] = values["row"]
        return None
