"""A recording's bytes -> samples [m/s^2] and rate [Hz]: the format, then its decoder.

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

from collections.abc import Callable
from pathlib import Path

from app.recordings.formats import csv, f32, mat, npy, tdms, wav
from app.recordings.formats._decoded import (
    Decoded,
    ParsedRecording,
    RecordingError,
    check_rate_argument,
    check_samples,
    resolve_rate,
    units_factor,
)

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
"""Content type -> format (docs/ARCHITECTURE.md's REST contract)."""

FORMAT_CONTENT_TYPES: dict[str, str] = {fmt: ct for ct, fmt in reversed(CONTENT_TYPES.items())}
"""Format -> the first content type above that names it (to parse a stored file again)."""

EXTENSIONS: dict[str, str] = {
    ".csv": "csv",
    ".wav": "wav",
    ".npy": "npy",
    ".f32": "f32",
    ".tdms": "tdms",
    ".mat": "mat",
}
"""File extension -> format."""

_SUPPORTED_TEXT = (
    ".csv (text/csv), .wav (audio/wav), .npy (application/x-npy), "
    ".f32 (raw float32 little-endian, application/octet-stream), "
    ".tdms (application/x-tdms), .mat (application/x-matlab-data)"
)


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
    given_rate = check_rate_argument(sample_rate_hz)
    if data is None or len(data) == 0:
        raise RecordingError(
            "The file is empty (0 bytes). Check that the recording finished and was saved, then "
            "upload it again."
        )
    data = bytes(data) if not isinstance(data, bytes) else data
    what = _FORMAT_NAMES[fmt]
    decoded = _decode(fmt, data, variable)
    samples = check_samples(decoded.samples, what)
    rate = resolve_rate(decoded.rate_hz, given_rate, what)
    if factor != 1.0:
        samples = samples * factor
    return ParsedRecording(samples, rate, fmt, decoded.channel, decoded.speed_rpm)


_DECODERS: dict[str, Callable[[bytes], Decoded]] = {
    "csv": csv.decode,
    "wav": wav.decode,
    "npy": npy.decode,
    "f32": f32.decode,
}
"""Format -> decoder of a file that holds one channel."""

_CHANNEL_DECODERS: dict[str, Callable[[bytes, str | None], Decoded]] = {
    "tdms": tdms.decode,
    "mat": mat.decode,
}
"""Format -> decoder of a file that may hold several channels (``variable`` picks one)."""


def _decode(fmt: str, data: bytes, variable: str | None) -> Decoded:
    """The format's decoder on the bytes."""
    if fmt in _CHANNEL_DECODERS:
        return _CHANNEL_DECODERS[fmt](data, variable)
    return _DECODERS[fmt](data)
