"""Turn the bytes of a recording, or a lot zip and its manifest, into samples.

Pure functions: no database, no network, no files written. The offline CLI
(``bearing-screen screen``, ``inspect``) and the service share them
(docs/INTERFACES.md). Every refusal is a :class:`RecordingError` (or, for the
lot zip, a :class:`LotError` / :class:`LotZipError`) whose message says what
is wrong and how to fix it, in words a QA technician can act on.

Formats (by content type, else by file extension):

========  =================================================  ======================
format    content types                                      sample rate from
========  =================================================  ======================
``csv``   text/csv                                           a ``time`` column [s]
``wav``   audio/wav, audio/x-wav, audio/wave                 the header
``npy``   application/x-npy                                  (argument)
``f32``   application/octet-stream (raw float32 LE)          (argument)
``tdms``  application/x-tdms                                 ``wf_increment``
``mat``   application/x-matlab-data                          a scalar ``fs`` variable
========  =================================================  ======================

A rate in the file wins over the argument; when both are given they must
agree within 0.1 %. PCM WAV samples are read as a fraction of full scale
(int16 / 32768, ...), the same convention as float WAV, so 1.0 full scale is
1 unit (``m/s^2`` or ``g``).
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
import posixpath
import re
import struct
import warnings
import zipfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from engine import finite_or_none

__all__ = [
    "CONTENT_TYPES",
    "EXTENSIONS",
    "G_M_S2",
    "MIN_SAMPLES",
    "LotEntry",
    "LotError",
    "LotZipError",
    "ManifestRow",
    "ParsedRecording",
    "RecordingError",
    "detect_format",
    "iter_lot_zip",
    "parse_recording",
    "read_lot_manifest",
    "units_factor",
]

G_M_S2 = 9.80665
"""Standard gravity [m/s^2] (CGPM 1901): the factor from ``g`` to m/s^2."""

MIN_SAMPLES = 64
"""Fewest samples a recording may have; below this rms and spectra mean little."""

RATE_TOLERANCE = 1e-3
"""Largest relative disagreement between the file's and the given sample rate (0.1 %)."""

CONTENT_TYPES: dict[str, str] = {
    "text/csv": "csv",
    "audio/wav": "wav",
    "audio/x-wav": "wav",
    "audio/wave": "wav",
    "application/x-npy": "npy",
    "application/octet-stream": "f32",
    "application/x-tdms": "tdms",
    "application/x-matlab-data": "mat",
}
"""Content type -> format (DESIGN.md's REST contract)."""

EXTENSIONS: dict[str, str] = {
    ".csv": "csv",
    ".wav": "wav",
    ".npy": "npy",
    ".f32": "f32",
    ".tdms": "tdms",
    ".mat": "mat",
}
"""File extension -> format."""

_UNITS: dict[str, float] = {"m/s^2": 1.0, "m/s2": 1.0, "m/s²": 1.0, "g": G_M_S2}

_SUPPORTED_TEXT = (
    ".csv (text/csv), .wav (audio/wav), .npy (application/x-npy), "
    ".f32 (raw float32 little-endian, application/octet-stream), "
    ".tdms (application/x-tdms), .mat (application/x-matlab-data)"
)


class RecordingError(ValueError):
    """A recording that cannot be used; the message says why and what to do.

    Attributes
    ----------
    field : str or None
        The input at fault when it is not the file's content itself:
        ``sample_rate_hz``, ``units``, ``variable``, ``content_type``.
    """

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.field = field


@dataclass(frozen=True)
class ParsedRecording:
    """Samples of one recording, in SI.

    Attributes
    ----------
    samples_m_s2 : ndarray
        Acceleration [m/s^2], float64, 1-D, all finite.
    sample_rate_hz : float
        Sample rate [Hz].
    source_format : str
        ``csv``, ``wav``, ``npy``, ``f32``, ``tdms`` or ``mat``.
    channel : str or None
        Which variable / channel / column the samples came from, when the file had a choice.
    speed_rpm : float or None
        Shaft speed stored in the file (a CWRU ``X###RPM`` variable), else None.
    """

    samples_m_s2: np.ndarray
    sample_rate_hz: float
    source_format: str
    channel: str | None = None
    speed_rpm: float | None = None


# --- helpers shared by the formats ---------------------------------------------


def units_factor(units: str | None) -> float:
    """Factor from the given units to m/s^2 (``m/s^2`` -> 1, ``g`` -> 9.80665).

    Raises
    ------
    RecordingError
        Units other than m/s^2 or g.
    """
    key = "m/s^2" if units is None or str(units).strip() == "" else str(units).strip()
    if key.lower() == "g":
        key = "g"
    if key not in _UNITS:
        raise RecordingError(
            f"Unknown units {units!r}. Use 'm/s^2' (acceleration in metres per second squared) "
            f"or 'g' (multiples of standard gravity, 9.80665 m/s^2).",
            field="units",
        )
    return _UNITS[key]


def _check_rate_argument(sample_rate_hz: Any) -> float | None:
    """The sample-rate argument as a float, or None; refuses <= 0, NaN, text."""
    if sample_rate_hz is None:
        return None
    try:
        rate = float(sample_rate_hz)
    except (TypeError, ValueError):
        raise RecordingError(
            f"The sample rate {sample_rate_hz!r} is not a number. Give it in Hz "
            f"(samples per second), e.g. 51200.",
            field="sample_rate_hz",
        ) from None
    if not math.isfinite(rate) or rate <= 0:
        raise RecordingError(
            f"The sample rate must be a positive number of samples per second (Hz), "
            f"got {sample_rate_hz!r}.",
            field="sample_rate_hz",
        )
    return rate


def _resolve_rate(file_rate: float | None, given: float | None, what: str) -> float:
    """File's rate wins; a given rate must agree within 0.1 %; one of them is needed."""
    if file_rate is not None:
        if not math.isfinite(file_rate) or file_rate <= 0:
            raise RecordingError(
                f"The {what} states a sample rate of {file_rate!r} Hz, which is not a positive "
                f"number. Re-export the recording, or export it without a rate and give "
                f"sample_rate_hz.",
                field="sample_rate_hz",
            )
        if given is not None and abs(given - file_rate) > RATE_TOLERANCE * file_rate:
            raise RecordingError(
                f"The {what} says the sample rate is {file_rate:g} Hz, but {given:g} Hz was "
                f"given; they differ by more than 0.1 %. Leave the sample rate out (the file's "
                f"own value is used) or correct it.",
                field="sample_rate_hz",
            )
        return float(file_rate)
    if given is None:
        raise RecordingError(
            f"The sample rate is missing: a {what} does not store it. Give it as "
            f"sample_rate_hz in Hz (the lot manifest's sample_rate_hz column, or the upload's "
            f"sample rate), e.g. 51200.",
            field="sample_rate_hz",
        )
    return given


def _describe_nonfinite(value: float) -> str:
    return "NaN (not a number)" if math.isnan(value) else "infinite"


def _check_samples(x: np.ndarray, what: str) -> np.ndarray:
    """1-D float64, at least MIN_SAMPLES, all finite (naming the first bad sample)."""
    x = np.asarray(x)
    # sum(x^2) is finite only when every sample is (NaN and inf propagate); einsum
    # allocates nothing, is 3x faster than np.sum(x * x) and, unlike np.dot, calls no
    # threaded BLAS (whose ddot/sdot of a long record takes 5-10 ms instead of 0.1 ms
    # when the other cores are busy). Taken on the samples as stored (float32: half the
    # bytes). The exact, slower search runs only when it is not finite (which may also
    # be an overflow of huge but finite samples).
    flat = x.reshape(-1)
    all_finite = x.dtype.kind in "iu" or math.isfinite(float(np.einsum("i,i->", flat, flat)))
    x = np.ascontiguousarray(x, dtype=np.float64).reshape(-1)
    if not x.flags.writeable:  # a view into the upload's bytes: hand out an array of our own
        x = x.copy()
    if x.size == 0:
        raise RecordingError(
            f"The {what} holds no samples. Check that the recording finished and that the "
            f"right file was exported."
        )
    if x.size < MIN_SAMPLES:
        raise RecordingError(
            f"The {what} holds only {x.size} samples; at least {MIN_SAMPLES} are needed to "
            f"compute rms and spectra. Check that the whole recording was exported."
        )
    finite = None if all_finite else np.isfinite(x)
    if finite is not None and not finite.all():
        i = int(np.argmin(finite))
        raise RecordingError(
            f"Sample {i + 1} (counting from 1) of the {what} is {_describe_nonfinite(x[i])}. "
            f"The recording has a gap or a sensor overload there; re-export it or cut the bad "
            f"part out."
        )
    return x


# --- format detection ------------------------------------------------------------


def detect_format(filename: str | None = None, content_type: str | None = None) -> str:
    """The format of a recording from its content type, else its file extension.

    A specific content type decides; ``application/octet-stream`` or an
    unknown/generic type (browsers send ``text/plain`` or
    ``application/octet-stream`` for files they do not know) gives way to a
    known extension; ``application/octet-stream`` alone means raw float32.

    Returns
    -------
    str
        ``csv``, ``wav``, ``npy``, ``f32``, ``tdms`` or ``mat``.

    Raises
    ------
    RecordingError
        Neither names a supported format; the message lists them.
    """
    ct = (content_type or "").split(";")[0].strip().lower()
    ext = Path(filename).suffix.lower() if filename else ""
    if ct in CONTENT_TYPES and ct != "application/octet-stream":
        return CONTENT_TYPES[ct]
    if ext in EXTENSIONS:
        return EXTENSIONS[ext]
    if ct == "application/octet-stream":
        return "f32"
    named = " and ".join(
        p
        for p in (
            f"file name {filename!r}" if filename else "",
            f"content type {ct!r}" if ct else "",
        )
        if p
    )
    raise RecordingError(
        f"Cannot tell the recording's format from its {named or 'missing file name and content type'}. "
        f"Supported: {_SUPPORTED_TEXT}. Rename the file with one of these extensions or send one "
        f"of these content types.",
        field="content_type",
    )


# --- CSV ---------------------------------------------------------------------------

_DELIMITERS = (";", "\t", ",")
"""Tried in this order: a semicolon or tab file may use decimal commas inside its fields."""
_DECIMAL_COMMA = re.compile(r"^[-+]?\d+,\d+([eE][-+]?\d+)?$")


def _pick_delimiter(line: str) -> str | None:
    return next((d for d in _DELIMITERS if d in line), None)


def _refuse_decimal_commas(fields: list[str], line_no: int) -> None:
    """'0,5' in a semicolon file is a decimal comma: say so, not 'header' or 'not a number'."""
    for j, f in enumerate(fields):
        if _DECIMAL_COMMA.match(f):
            raise RecordingError(
                f"Line {line_no}, column {j + 1} of the CSV file uses a decimal comma ({f!r}). "
                f"Export the recording with a decimal point (e.g. 0.5), for instance by choosing "
                f"an English number format in the export."
            )


def _split_fields(line: str, delimiter: str | None) -> list[str]:
    parts = line.split(delimiter) if delimiter else [line]
    return [p.strip().strip('"').strip("'").strip() for p in parts]


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _is_time_name(name: str) -> bool:
    n = name.strip().lower()
    return n in ("t", "t_s", "t [s]", "t (s)") or n.startswith("time")


def _csv_layout(text_lines: list[tuple[int, str]]) -> tuple[str | None, bool, list[str], int]:
    """(delimiter, has_header, header names, number of columns) from the first lines."""
    first_no, first = text_lines[0]
    delimiter = _pick_delimiter(first)
    fields = _split_fields(first, delimiter)
    if delimiter != ",":
        _refuse_decimal_commas(fields, first_no)
    has_header = not all(_is_number(f) for f in fields)
    if has_header:
        if len(text_lines) < 2:
            raise RecordingError(
                f"The CSV file has a header (line {first_no}) but no samples below it. Export "
                f"the recording's values, one sample per line."
            )
        data_no, data_line = text_lines[1]
        if delimiter is None:
            delimiter = _pick_delimiter(data_line)
            fields = _split_fields(first, delimiter)
        data_fields = _split_fields(data_line, delimiter)
        if delimiter != ",":
            _refuse_decimal_commas(data_fields, data_no)
        n_cols = len(data_fields)
        if len(fields) != n_cols:
            raise RecordingError(
                f"The CSV header (line {first_no}) has {len(fields)} columns but line {data_no} "
                f"has {n_cols}. A recording CSV has one column of samples, or a time column and "
                f"one value column."
            )
        return delimiter, True, fields, n_cols
    return delimiter, False, [], len(fields)


def _csv_slow(lines: list[tuple[int, str]], delimiter: str | None, n_cols: int) -> np.ndarray:
    """Line by line, naming the first bad line and column; also the fallback parser."""
    values = np.empty((len(lines), n_cols))
    for i, (line_no, line) in enumerate(lines):
        # In a one-column file, a separator on some line means extra columns there.
        fields = _split_fields(line, delimiter or _pick_delimiter(line))
        if len(fields) != n_cols:
            raise RecordingError(
                f"Line {line_no} of the CSV file has {len(fields)} columns, but {n_cols} "
                f"{'is' if n_cols == 1 else 'are'} expected (as on the first data line). A "
                f"recording CSV has one column of samples, or a time column and one value "
                f"column; check that line."
            )
        for j, text in enumerate(fields):
            try:
                v = float(text)
            except ValueError:
                shown = text if len(text) <= 40 else text[:37] + "..."
                raise RecordingError(
                    f"Line {line_no}, column {j + 1} of the CSV file: {shown!r} is not a number. "
                    f"Every line after the optional header must hold numbers only (use a "
                    f"decimal point, not a comma)."
                ) from None
            if not math.isfinite(v):
                raise RecordingError(
                    f"Line {line_no}, column {j + 1} of the CSV file is {_describe_nonfinite(v)} "
                    f"({text!r}). The recording has a gap or a sensor overload there; re-export "
                    f"it or cut the bad part out."
                )
            values[i, j] = v
    return values


def _csv_fast_pyarrow(body: bytes, delimiter: str | None, n_cols: int) -> np.ndarray | None:
    """pyarrow's multi-threaded CSV reader when installed; None on any doubt."""
    try:
        import pyarrow as pa
        import pyarrow.csv as pacsv
    except ImportError:
        return None
    names = [f"c{j}" for j in range(n_cols)]
    try:
        table = pacsv.read_csv(
            io.BytesIO(body),
            # Arrow's worker threads can outlive the interpreter and abort it at exit
            # ("terminate called without an active exception", exit 134; apache/arrow#34314):
            # the offline CLI exited 134 after a good screening in ~7% of runs. One thread.
            read_options=pacsv.ReadOptions(column_names=names, use_threads=False),
            parse_options=pacsv.ParseOptions(delimiter=delimiter or ","),
            convert_options=pacsv.ConvertOptions(
                column_types={n: pa.float64() for n in names},
                null_values=[],  # an empty field is an error, not a silent NaN
                strings_can_be_null=False,
            ),
        )
    except (pa.ArrowInvalid, ValueError):
        return None
    return np.column_stack([table.column(n).to_numpy() for n in names])


def _csv_fast_numpy(body: bytes, delimiter: str | None, n_cols: int) -> np.ndarray | None:
    """Pure-numpy fast path (np.fromstring in C); None unless the layout is exactly regular."""
    body = body.rstrip()
    n_lines = body.count(b"\n") + 1
    if delimiter is None:
        if any(d.encode() in body for d in _DELIMITERS):
            return None
        flat_text = body
    else:
        d = delimiter.encode()
        raw = np.frombuffer(body, dtype=np.uint8)
        newline_at = np.flatnonzero(raw == 10)
        delim_at = np.flatnonzero(raw == d[0])
        # every line must hold exactly n_cols - 1 delimiters (vectorised per-line count)
        per_line = np.bincount(np.searchsorted(newline_at, delim_at), minlength=n_lines)
        if per_line.size != n_lines or np.any(per_line != n_cols - 1):
            return None
        flat_text = body.replace(d, b" ")
    try:
        with warnings.catch_warnings():
            # numpy < 2.3 only warns (and stops early) on a bad token; the count check catches it
            warnings.simplefilter("ignore", DeprecationWarning)
            flat = np.fromstring(flat_text, dtype=np.float64, sep=" ")
    except ValueError:
        return None
    if flat.size != n_lines * n_cols:
        return None  # a blank line, a stray token: let the slow path decide and explain
    return flat.reshape(n_lines, n_cols)


def _parse_csv(data: bytes) -> tuple[np.ndarray, float | None, str | None]:
    """One column of samples, or a time column [s] and one value column; header optional."""
    if data.startswith(b"\xef\xbb\xbf"):  # Excel's UTF-8 byte-order mark
        data = data[3:]
    try:
        text_head = data[: 1 << 16].decode("utf-8")
    except UnicodeDecodeError:
        try:
            text_head = data[: (1 << 16) - 8].decode("utf-8")  # cut inside a character
        except UnicodeDecodeError:
            raise RecordingError(
                "The CSV file is not text (it does not decode as UTF-8). Check that it is a "
                "CSV export and not a binary file with a .csv name."
            ) from None
    head_lines = [(i + 1, ln) for i, ln in enumerate(text_head.splitlines()) if ln.strip()]
    if not head_lines:
        raise RecordingError(
            "The CSV file holds no samples (only blank lines). Export the recording's values, "
            "one sample per line."
        )
    delimiter, has_header, names, n_cols = _csv_layout(head_lines[:2])
    if n_cols > 2:
        line_no = head_lines[1][0] if has_header else head_lines[0][0]
        raise RecordingError(
            f"Line {line_no} of the CSV file has {n_cols} columns. A recording CSV has one "
            f"column of samples, or a time column and one value column; export one channel."
        )
    time_col: int | None = None
    if n_cols == 2:
        if has_header:
            timed = [j for j, n in enumerate(names) if _is_time_name(n)]
            if len(timed) != 1:
                raise RecordingError(
                    f"The CSV file has two columns ({', '.join(repr(n) for n in names)}) but "
                    f"{'none' if not timed else 'both'} is named 'time'. Name the time column "
                    f"'time' (in seconds), or export only the samples."
                )
            time_col = timed[0]
        else:
            time_col = 0  # no header: time first, value second
    # Skip to the first data line in the bytes (header line and leading blank lines).
    first_data_no = head_lines[1][0] if has_header else head_lines[0][0]
    body_start = 0
    for _ in range(first_data_no - 1):
        body_start = data.index(b"\n", body_start) + 1
    body = data[body_start:]
    values = _csv_fast_pyarrow(body, delimiter, n_cols)
    if values is None:
        values = _csv_fast_numpy(body, delimiter, n_cols)
    if values is None or not np.isfinite(values).all():
        # Slow path: decode all and go line by line, to name the bad line and column
        # (or to accept irregular but valid files: blank lines, quotes).
        try:
            text = body.decode("utf-8")
        except UnicodeDecodeError as exc:
            line_no = first_data_no + body[: exc.start].count(b"\n")
            raise RecordingError(
                f"Line {line_no} of the CSV file is not text (not UTF-8). Check that the file "
                f"is a CSV export."
            ) from None
        lines = [(first_data_no + i, ln) for i, ln in enumerate(text.splitlines()) if ln.strip()]
        values = _csv_slow(lines, delimiter, n_cols)
    if time_col is None:
        return values[:, 0], None, None
    value_col = 1 - time_col
    t = values[:, time_col]
    file_rate = _rate_from_time(t, first_data_no)
    return values[:, value_col], file_rate, (names[value_col] if names else "column 2")


def _rate_from_time(t: np.ndarray, first_line: int) -> float:
    """Sample rate from a time column [s]: evenly spaced within half a sample."""
    if t.size < 2:
        raise RecordingError("The CSV time column has fewer than two values; export more samples.")
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.argmax(dt <= 0))
        raise RecordingError(
            f"The CSV time column does not increase at line {first_line + i + 1} "
            f"({float(t[i])!r} then {float(t[i + 1])!r}). The time column must increase from line to line, "
            f"in seconds."
        )
    span = float(t[-1] - t[0])
    rate = (t.size - 1) / span
    # Printed times are rounded; allow that, but not gaps or a changing rate.
    off = np.abs(t - (t[0] + np.arange(t.size) / rate))
    worst = int(np.argmax(off))
    if off[worst] > 0.5 / rate:
        raise RecordingError(
            f"The CSV time column is not evenly spaced: line {first_line + worst} is "
            f"{off[worst]:.3g} s off the even grid of {rate:.6g} Hz (more than half a sample). "
            f"The recording has a gap or a changing rate; export it without gaps, or without "
            f"the time column and give the sample rate."
        )
    return rate


# --- WAV -----------------------------------------------------------------------------

_WAVE_PCM, _WAVE_FLOAT, _WAVE_EXTENSIBLE = 1, 3, 0xFFFE
_TRUNCATED = "The file was probably not copied or exported completely; copy or export it again."


def _parse_wav(data: bytes) -> tuple[np.ndarray, float, str | None]:
    """RIFF/WAVE by hand: PCM 8/16/24/32-bit and float 32/64, first channel."""
    if len(data) < 12:
        raise RecordingError(
            f"The WAV header is cut short: the file has only {len(data)} bytes, fewer than the "
            f"12 of a RIFF/WAVE header. {_TRUNCATED}"
        )
    if data[:4] != b"RIFF" or data[8:12] != b"WAVE":
        raise RecordingError(
            "This is not a WAV file: it does not start with a RIFF/WAVE header. Check the file, "
            "or send it with its real format's extension or content type."
        )
    fmt: tuple[int, int, int, int] | None = None  # (tag, channels, rate, bits)
    pcm: memoryview | None = None
    pos = 12
    view = memoryview(data)
    while pos + 8 <= len(data):
        chunk_id = bytes(data[pos : pos + 4])
        (size,) = struct.unpack_from("<I", data, pos + 4)
        body_at = pos + 8
        if chunk_id == b"fmt ":
            if size < 16 or body_at + 16 > len(data):
                raise RecordingError(
                    f"The WAV header is cut short: its 'fmt ' chunk needs 16 bytes, but only "
                    f"{max(0, min(size, len(data) - body_at))} are there. {_TRUNCATED}"
                )
            tag, channels, rate, _, _, bits = struct.unpack_from("<HHIIHH", data, body_at)
            if tag == _WAVE_EXTENSIBLE:
                if size < 40 or body_at + 26 > len(data):
                    raise RecordingError(
                        f"The WAV header is cut short: its extensible 'fmt ' chunk is incomplete. "
                        f"{_TRUNCATED}"
                    )
                (tag,) = struct.unpack_from(
                    "<H", data, body_at + 24
                )  # sub-format GUID's first 2 bytes
            fmt = (tag, channels, rate, bits)
        elif chunk_id == b"data":
            if fmt is None:
                raise RecordingError(
                    "The WAV file's data come before its format ('fmt ' chunk), or it has none. "
                    "Re-export it with a standard WAV writer."
                )
            available = len(data) - body_at
            if size in (0, 0xFFFFFFFF):  # placeholder of a writer that streamed and never closed
                size = available
            elif size > available:
                raise RecordingError(
                    f"The WAV file is cut short: its data chunk says {size} bytes, but only "
                    f"{available} are there. {_TRUNCATED}"
                )
            pcm = view[body_at : body_at + size]
            break
        pos = body_at + size + (size & 1)  # chunks are padded to even length
    if fmt is None:
        raise RecordingError(
            f"The WAV header is cut short: no format ('fmt ') chunk was found. {_TRUNCATED}"
        )
    if pcm is None:
        raise RecordingError(f"The WAV file has no data chunk (no samples). {_TRUNCATED}")
    tag, channels, rate, bits = fmt
    if channels < 1:
        raise RecordingError("The WAV header says the file has 0 channels. Re-export it.")
    width = bits // 8
    if bits % 8 or width == 0:
        raise RecordingError(f"{bits}-bit WAV samples are not supported; export 16, 24 or 32-bit.")
    frame = width * channels
    n = len(pcm) // frame
    raw = np.frombuffer(pcm[: n * frame], dtype=np.uint8).reshape(n, channels, width)[:, 0, :]
    if tag == _WAVE_PCM:
        if width == 1:  # 8-bit WAV is unsigned, offset 128
            x = (raw[:, 0].astype(np.float64) - 128.0) / 128.0
        elif width in (2, 4):
            ints = np.ascontiguousarray(raw).view(f"<i{width}").reshape(-1)
            x = ints.astype(np.float64) / float(1 << (bits - 1))
        elif width == 3:
            # 24-bit: little-endian bytes into the top of an int32, then shift back (sign kept)
            wide = np.zeros((n, 4), dtype=np.uint8)
            wide[:, 1:] = raw
            x = (wide.view("<i4").reshape(-1) >> 8).astype(np.float64) / float(1 << 23)
        else:
            raise RecordingError(f"{bits}-bit PCM WAV is not supported; export 16, 24 or 32-bit.")
    elif tag == _WAVE_FLOAT and width in (4, 8):
        x = np.ascontiguousarray(raw).view(f"<f{width}").reshape(-1).astype(np.float64)
    else:
        raise RecordingError(
            f"WAV sample format {tag} with {bits} bits is not supported; export PCM (16, 24 or "
            f"32-bit) or 32-bit float."
        )
    channel = f"channel 1 of {channels}" if channels > 1 else None
    return x, float(rate), channel


# --- NPY, raw float32 ------------------------------------------------------------


def _vector_or_none(arr: np.ndarray) -> np.ndarray | None:
    """A 1-D view of a numeric real vector (N, 1xN, Nx1), else None."""
    if arr.dtype.kind not in "iuf" or arr.size < 2:
        return None
    if arr.ndim == 1:
        return arr
    if arr.ndim == 2 and 1 in arr.shape:
        return arr.reshape(-1)
    return None


def _npy_array(data: bytes) -> np.ndarray:
    """The array of a .npy file, read in place from the bytes (np.load would copy them twice)."""
    from numpy.lib import format as npy_format

    head = io.BytesIO(data[: 1 << 16])
    version = npy_format.read_magic(head)
    if version == (1, 0):
        shape, fortran, dtype = npy_format.read_array_header_1_0(head)
    elif version in ((2, 0), (3, 0)):
        shape, fortran, dtype = npy_format.read_array_header_2_0(head)
    else:
        raise ValueError(f"unknown .npy version {version}")
    if dtype.hasobject:
        raise ValueError("the array holds Python objects")
    count = math.prod(shape)
    offset = head.tell()
    if len(data) - offset < count * dtype.itemsize:
        raise ValueError(
            f"the header announces {count} values but only {len(data) - offset} bytes follow"
        )
    flat = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
    return flat.reshape(shape, order="F" if fortran else "C")


def _parse_npy(data: bytes) -> tuple[np.ndarray, None, None]:
    if not data.startswith(b"\x93NUMPY"):
        raise RecordingError(
            "This is not a .npy file (it lacks the NumPy header). Save it with numpy.save, or "
            "send it with its real format's extension or content type."
        )
    try:
        arr = _npy_array(data)
    except (ValueError, EOFError) as exc:
        raise RecordingError(
            f"The .npy file cannot be read ({exc}). It is cut short or holds Python objects; "
            f"save a plain numeric array with numpy.save."
        ) from None
    vec = _vector_or_none(arr)
    if vec is None:
        raise RecordingError(
            f"The .npy file holds an array of shape {arr.shape} and type {arr.dtype}; a "
            f"recording is one numeric vector (N, 1xN or Nx1). Save one channel."
        )
    return vec, None, None


def _parse_f32(data: bytes) -> tuple[np.ndarray, None, None]:
    if len(data) % 4:
        raise RecordingError(
            f"A raw float32 file holds 4 bytes per sample, but this one has {len(data)} bytes "
            f"(not a multiple of 4). It is cut short or not raw float32 little-endian; export "
            f"it again."
        )
    return np.frombuffer(data, dtype="<f4"), None, None


# --- TDMS, MAT ---------------------------------------------------------------------


def _parse_tdms(data: bytes, variable: str | None) -> tuple[np.ndarray, float | None, str]:
    if not data.startswith(b"TDSm"):
        raise RecordingError(
            "This is not a TDMS file (it lacks the 'TDSm' lead-in). Check the file, or send it "
            "with its real format's extension or content type."
        )
    from nptdms import TdmsFile

    try:
        tdms = TdmsFile.read(io.BytesIO(data))
        channels = [(g.name, c) for g in tdms.groups() for c in g.channels()]
        found = None
        names = [f"{g}/{c.name}" for g, c in channels]
        for g, c in channels:
            if variable is not None and variable not in (c.name, f"{g}/{c.name}"):
                continue
            values = c[:]
            if variable is not None or (len(values) > 0 and np.asarray(values).dtype.kind in "iuf"):
                found = (g, c, np.asarray(values))
                break
    except RecordingError:
        raise
    except Exception as exc:  # npTDMS raises many kinds on a damaged file
        raise RecordingError(
            f"The TDMS file cannot be read ({type(exc).__name__}: {exc}). It is probably cut "
            f"short; copy or export it again."
        ) from None
    if found is None:
        if variable is not None:
            raise RecordingError(
                f"The TDMS file has no channel {variable!r}. Its channels: "
                f"{', '.join(names) or 'none'}. Give one of these as variable.",
                field="variable",
            )
        raise RecordingError("The TDMS file has no channel with numeric samples.")
    g, c, values = found
    if values.dtype.kind not in "iuf":
        raise RecordingError(f"TDMS channel {g}/{c.name} is not numeric ({values.dtype}).")
    inc = c.properties.get("wf_increment")
    if inc is not None and not float(inc) > 0:
        raise RecordingError(
            f"TDMS channel {g}/{c.name} has wf_increment {inc!r} s, which is not a positive "
            f"time step. Fix the acquisition's time step, or remove it and give the sample rate.",
            field="sample_rate_hz",
        )
    rate = 1.0 / float(inc) if inc is not None else None  # wf_increment is the time step [s]
    return values.reshape(-1), rate, f"{g}/{c.name}"


_RATE_VARIABLES = {"fs", "sample_rate", "sample_rate_hz", "samplerate", "sampling_rate", "sr"}
_RPM_VARIABLE = re.compile(r"^X\d+RPM$")


def _parse_mat(
    data: bytes, variable: str | None
) -> tuple[np.ndarray, float | None, str, float | None]:
    import scipy.io

    if data.startswith(b"\x89HDF") or data[512:516] == b"\x89HDF":
        raise RecordingError(
            "This is a MATLAB v7.3 (HDF5) file, which is not supported. Save it again in MATLAB "
            "with save(name, '-v7')."
        )
    try:
        contents = scipy.io.loadmat(io.BytesIO(data))
    except Exception as exc:  # scipy raises ValueError, TypeError, OSError on damage
        raise RecordingError(
            f"The .mat file cannot be read ({type(exc).__name__}: {exc}). It is cut short or not "
            f"a MATLAB file; save it again with save(name, '-v7')."
        ) from None
    variables = {k: v for k, v in contents.items() if not k.startswith("__")}
    vectors = {
        k: vec
        for k, v in variables.items()
        if isinstance(v, np.ndarray) and (vec := _vector_or_none(v)) is not None
    }
    rate = speed = None
    for k, v in variables.items():
        if isinstance(v, np.ndarray) and v.size == 1 and v.dtype.kind in "iuf":
            if k.lower() in _RATE_VARIABLES:
                rate = float(v.reshape(-1)[0])
            elif _RPM_VARIABLE.match(k):  # CWRU stores the shaft speed as X###RPM
                speed = float(v.reshape(-1)[0])
    if variable is not None:
        if variable not in vectors:
            raise RecordingError(
                f"The .mat file has no vector variable {variable!r}. Its vectors: "
                f"{', '.join(vectors) or 'none'}. Give one of these as variable.",
                field="variable",
            )
        name = variable
    else:
        if not vectors:
            raise RecordingError(
                f"The .mat file has no numeric vector (1xN or Nx1); its variables: "
                f"{', '.join(variables) or 'none'}. Save the recording as one vector."
            )
        # CWRU files hold DE, FE (and BA) channels: the drive-end one is the test bearing's.
        name = next((k for k in vectors if k.endswith("_DE_time")), next(iter(vectors)))
    return vectors[name], rate, name, speed


# --- public entry point -------------------------------------------------------------

_FORMAT_NAMES = {
    "csv": "CSV file",
    "wav": "WAV file",
    "npy": ".npy file",
    "f32": "raw float32 file",
    "tdms": "TDMS file",
    "mat": ".mat file",
}


def parse_recording(
    data: bytes,
    *,
    filename: str | None = None,
    content_type: str | None = None,
    sample_rate_hz: float | None = None,
    units: str | None = "m/s^2",
    variable: str | None = None,
) -> ParsedRecording:
    """Samples [m/s^2] and sample rate [Hz] from a recording's bytes.

    Parameters
    ----------
    data : bytes
        The file's bytes, unaltered.
    filename : str, optional
        Used for its extension when ``content_type`` does not decide.
    content_type : str, optional
        One of :data:`CONTENT_TYPES` (parameters like ``; charset`` ignored).
    sample_rate_hz : float, optional
        [Hz]; needed when the file stores none (npy, f32, CSV without time,
        mat/tdms without a rate); must agree with the file's within 0.1 %.
    units : str
        ``m/s^2`` (default) or ``g`` (x 9.80665).
    variable : str, optional
        The .mat variable or TDMS channel (``name`` or ``group/name``) to read.

    Returns
    -------
    ParsedRecording

    Raises
    ------
    RecordingError
        The message says what is wrong and how to fix it.
    """
    fmt = detect_format(filename, content_type)
    factor = units_factor(units)
    given_rate = _check_rate_argument(sample_rate_hz)
    if data is None or len(data) == 0:
        raise RecordingError(
            "The file is empty (0 bytes). Check that the recording finished and was saved, then "
            "upload it again."
        )
    data = bytes(data) if not isinstance(data, bytes) else data
    what = _FORMAT_NAMES[fmt]
    speed = None
    if fmt == "csv":
        x, file_rate, channel = _parse_csv(data)
    elif fmt == "wav":
        x, file_rate, channel = _parse_wav(data)
    elif fmt == "npy":
        x, file_rate, channel = _parse_npy(data)
    elif fmt == "f32":
        x, file_rate, channel = _parse_f32(data)
    elif fmt == "tdms":
        x, file_rate, channel = _parse_tdms(data, variable)
    else:
        x, file_rate, channel, speed = _parse_mat(data, variable)
    samples = _check_samples(x, what)
    rate = _resolve_rate(file_rate, given_rate, what)
    if factor != 1.0:
        samples = samples * factor
    return ParsedRecording(samples, rate, fmt, channel, speed)


# --- lot zip -----------------------------------------------------------------------

MANIFEST_NAME = "manifest.csv"
REQUIRED_COLUMNS = ("serial", "speed_rpm", "file")
OPTIONAL_COLUMNS = ("sample_rate_hz", "units", "repeat", "role", "grease_fraction", "variable")
ROLES = ("reference", "unknown")
MAX_SPEED_RPM = 100_000.0
MAX_REPEAT = 1_000_000
"""Largest repeat number (query or manifest): the next one is max + 1, kept far from the
database's INTEGER limit."""
DEFAULT_MAX_MEMBER_BYTES = 1 << 30
"""Largest uncompressed recording read from a zip (1 GiB), against zip bombs."""
MAX_MANIFEST_BYTES = 64 << 20
"""A manifest over this (uncompressed) is refused before it is unpacked (a zip bomb)."""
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


class LotZipError(ValueError):
    """A lot zip that cannot be read at all (not a zip, no manifest, unreadable manifest)."""

    def __init__(
        self,
        message: str,
        file: str | None = None,
        row: int | None = None,
        column: str | None = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        self.file = file
        self.row = row
        self.column = column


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
    role: str = "unknown"
    grease_fraction: float | None = None
    variable: str | None = None
    row: int = 0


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
        j = self.index.get(col)
        return self.cells[j].strip() if j is not None and j < len(self.cells) else ""

    def bad(self, col: str, message: str) -> None:
        self.errors.append(LotError(self.file or None, self.row_no, col, message))

    def read(self) -> dict[str, Any]:
        serial = self.cell("serial")
        if not serial:
            self.bad("serial", "The serial is empty; every line needs the bearing's serial number.")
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
        member = None
        if not self.file:
            self.bad("file", "The file is empty; name the recording's path inside the zip.")
        elif _unsafe_path(self.file):
            self.bad(
                "file",
                f"The path {self.file!r} points outside the lot (an absolute path or "
                f"'..'); it was refused. Name files relative to manifest.csv.",
            )
        else:
            member = self.members.get(
                _normalise(posixpath.join(self.base, self.file.replace("\\", "/")))
            )
            if member is None:
                self.bad(
                    "file",
                    f"The zip has no file {self.file!r}. Check the name's spelling "
                    f"and folder (paths are relative to manifest.csv).",
                )
        rate = None
        rate_text = self.cell("sample_rate_hz")
        if rate_text:
            rate = finite_or_none(rate_text)
            if rate is None or rate <= 0:
                self.bad(
                    "sample_rate_hz",
                    f"The sample rate {rate_text!r} is not a positive "
                    f"number of Hz; give it in samples per second, e.g. "
                    f"51200.",
                )
        units = self.cell("units") or "m/s^2"
        try:
            units_factor(units)
        except RecordingError as exc:
            self.bad("units", exc.message)
        role = (self.cell("role") or "unknown").lower()
        if role not in ROLES:
            self.bad(
                "role",
                f"The role {self.cell('role')!r} is not one of reference, unknown. "
                f"Use 'reference' for a bearing of known grease, 'unknown' for one "
                f"to screen.",
            )
        grease = None
        grease_text = self.cell("grease_fraction")
        if grease_text:
            grease = finite_or_none(grease_text)
            if grease is None or not 0 < grease <= 1:
                self.bad(
                    "grease_fraction",
                    f"The grease fraction {grease_text!r} is outside "
                    f"(0, 1]; give e.g. 1.0 (nominal), 0.5 or 0.25.",
                )
        elif role == "reference":
            self.bad(
                "grease_fraction",
                "A reference bearing needs its grease_fraction (1.0 for "
                "nominal, e.g. 0.5 or 0.25 for under-lubricated).",
            )
        repeat = None
        repeat_text = self.cell("repeat")
        if repeat_text:
            rv = finite_or_none(repeat_text)
            if rv is None or rv < 1 or rv != int(rv) or rv > MAX_REPEAT:
                self.bad(
                    "repeat",
                    f"The repeat {repeat_text!r} is not a whole number from 1 to {MAX_REPEAT}.",
                )
            else:
                repeat = int(rv)
        return {
            "serial": serial,
            "speed_rpm": speed,
            "file": self.file,
            "member": member,
            "sample_rate_hz": rate,
            "units": units,
            "repeat": repeat,
            "role": role,
            "grease_fraction": grease,
            "variable": self.cell("variable") or None,
            "row": self.row_no,
        }


def read_lot_manifest(zf: zipfile.ZipFile) -> tuple[list[ManifestRow], list[LotError]]:
    """Read and check manifest.csv of an open lot zip.

    Parameters
    ----------
    zf : zipfile.ZipFile
        The lot, open for reading.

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
    """
    manifest_name, base = _find_manifest(zf)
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
    size = zf.getinfo(manifest_name).file_size
    if size > MAX_MANIFEST_BYTES:
        raise LotZipError(
            f"{MANIFEST_NAME} is {size / 2**20:.0f} MiB uncompressed, more than the "
            f"{MAX_MANIFEST_BYTES / 2**20:.0f} MiB a manifest may have (one short line per "
            f"recording); check that the right file is named {MANIFEST_NAME}.",
            file=MANIFEST_NAME,
        )
    try:
        raw = zf.read(manifest_name)
    except ZIP_READ_ERRORS as exc:
        raise LotZipError(
            f"{MANIFEST_NAME} cannot be unpacked from the zip ({exc}); the zip is damaged, "
            f"encrypted or uses a compression other than deflate. Zip the lot again without "
            f"a password.",
            file=MANIFEST_NAME,
        ) from None
    if raw.startswith(b"\xef\xbb\xbf"):  # Excel's UTF-8 byte-order mark
        raw = raw[3:]
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line_no = raw[: exc.start].count(b"\n") + 1
        raise LotZipError(
            f"{MANIFEST_NAME} is not UTF-8 text (line {line_no} has a byte that UTF-8 does not "
            f"allow, e.g. an accented letter saved as Latin-1); save it as CSV (UTF-8).",
            file=MANIFEST_NAME,
            row=line_no,
        ) from None
    lines = list(csv.reader(io.StringIO(text)))
    header_index = next((i for i, r in enumerate(lines) if any(c.strip() for c in r)), None)
    if header_index is None:
        raise LotZipError(
            f"{MANIFEST_NAME} is empty; its first line must be the header serial,speed_rpm,file.",
            file=MANIFEST_NAME,
            row=1,
        )
    header = [c.strip().lower() for c in lines[header_index]]
    header_row = header_index + 1
    known = REQUIRED_COLUMNS + OPTIONAL_COLUMNS
    if len(header) == 1:
        sep = next((d for d in (";", "\t", "|") if d in header[0]), None)
        if sep is not None and set(REQUIRED_COLUMNS) <= {c.strip() for c in header[0].split(sep)}:
            shown = "a tab" if sep == "\t" else repr(sep)
            raise LotZipError(
                f"{MANIFEST_NAME} separates its columns with {shown}, not with commas (its "
                f"header is {lines[header_index][0]!r}). Save it as comma-separated CSV, e.g. "
                f"serial,speed_rpm,file.",
                file=MANIFEST_NAME,
                row=header_index + 1,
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
    for col in header:
        if col and col not in known:  # an unnamed column (a trailing comma) is no news
            errors.append(
                LotError(
                    MANIFEST_NAME,
                    header_row,
                    col or None,
                    f"Unknown column {col!r}; it is ignored. Known columns: {','.join(known)}.",
                    warning=True,
                )
            )
    unnamed = [j for j, c in enumerate(header) if not c]
    used = [
        j for j in unnamed if any(j < len(r) and r[j].strip() for r in lines[header_index + 1 :])
    ]
    if used:  # an unnamed column left empty (a trailing comma) is no news; one with values is
        errors.append(
            LotError(
                MANIFEST_NAME,
                header_row,
                None,
                f"Unknown column: column {used[0] + 1} has values but no name in the header; they "
                f"are ignored. "
                f"Name it (known columns: {','.join(known)}) or remove it.",
                warning=True,
            )
        )
    index = {c: header.index(c) for c in known if c in header}
    rows: list[ManifestRow] = []
    seen: dict[tuple[str, float, int], int] = {}
    counts: dict[tuple[str, float], int] = {}
    for i in range(header_index + 1, len(lines)):
        if not any(c.strip() for c in lines[i]):
            continue
        reader = _RowReader(lines[i], index, len(header), i + 1, base, members)
        values = reader.read()
        if reader.errors:
            errors.extend(reader.errors)
            continue
        key = (values["serial"], values["speed_rpm"])
        counts[key] = counts.get(key, 0) + 1
        if values["repeat"] is None:
            values["repeat"] = counts[key]  # order of appearance per serial and speed
        dup = seen.get((*key, values["repeat"]))
        if dup is not None:
            errors.append(
                LotError(
                    values["file"],
                    values["row"],
                    "repeat",
                    f"Bearing {key[0]} at {key[1]:g} rpm, repeat {values['repeat']}, is already on "
                    f"manifest line {dup}. Give the repeats distinct numbers in the repeat column, "
                    f"or remove the duplicate line.",
                )
            )
            continue
        seen[(*key, values["repeat"])] = values["row"]
        rows.append(ManifestRow(**values))
    return rows, errors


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
            info = zf.getinfo(row.member)
            if info.file_size > max_member_bytes:
                yield LotError(
                    row.file,
                    row.row,
                    "file",
                    f"The recording is {info.file_size / 2**20:.0f} MiB uncompressed, more than "
                    f"the {max_member_bytes / 2**20:.0f} MiB allowed; split it into shorter "
                    f"recordings.",
                )
                continue
            try:
                data = zf.read(info)
            except ZIP_READ_ERRORS as exc:
                yield LotError(
                    row.file,
                    row.row,
                    "file",
                    f"The recording cannot be read from the zip ({exc}); the zip is "
                    f"damaged. Zip the lot again.",
                )
                continue
            try:
                parsed = parse_recording(
                    data,
                    filename=row.member,
                    sample_rate_hz=row.sample_rate_hz,
                    units=row.units,
                    variable=row.variable,
                )
            except RecordingError as exc:
                yield LotError(row.file, row.row, exc.field or "file", exc.message)
                continue
            yield LotEntry(
                serial=row.serial,
                speed_rpm=row.speed_rpm,
                file=row.file,
                units=row.units,
                repeat=row.repeat,
                role=row.role,
                grease_fraction=row.grease_fraction,
                variable=row.variable,
                row=row.row,
                data=data,
                sha256=hashlib.sha256(data).hexdigest(),
                samples_m_s2=parsed.samples_m_s2,
                sample_rate_hz=parsed.sample_rate_hz,
                source_format=parsed.source_format,
            )
