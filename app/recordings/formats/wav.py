"""WAV recordings, read by hand (RIFF/WAVE): PCM 8/16/24/32-bit and float 32/64, first channel.

PCM samples are read as a fraction of full scale (int16 / 32768, ...), the
same convention as float WAV, so 1.0 full scale is 1 unit (``m/s^2`` or ``g``).
The sample rate is the header's.
"""

from __future__ import annotations

import struct

import numpy as np

from app.recordings.formats._decoded import TRUNCATED, Decoded, RecordingError

_WAVE_PCM, _WAVE_FLOAT, _WAVE_EXTENSIBLE = 1, 3, 0xFFFE


def decode(data: bytes) -> Decoded:
    """The first channel of a WAV file, as a fraction of full scale, and its rate.

    Parameters
    ----------
    data : bytes
        The file's bytes.

    Returns
    -------
    Decoded
        Samples (float64, full scale = 1), ``rate_hz`` [Hz] from the header,
        ``channel`` ``"channel 1 of N"`` when the file has N > 1 channels.

    Raises
    ------
    RecordingError
        Not RIFF/WAVE, cut short, or a sample format other than PCM 8-32 bit or float 32/64.
    """
    if len(data) < 12:
        raise RecordingError(
            f"The WAV header is cut short: the file has only {len(data)} bytes, fewer than the "
            f"12 of a RIFF/WAVE header. {TRUNCATED}"
        )
    if data[:4] != b"RIFF" or data[8:12] != b"WAVE":
        raise RecordingError(
            "This is not a WAV file: it does not start with a RIFF/WAVE header. Check the file, "
            "or send it with its real format's extension or content type."
        )
    (tag, channels, rate, bits), pcm = _format_and_data(data)
    if channels < 1:
        raise RecordingError("The WAV header says the file has 0 channels. Re-export it.")
    width = bits // 8
    if bits % 8 or width == 0:
        raise RecordingError(f"{bits}-bit WAV samples are not supported; export 16, 24 or 32-bit.")
    frame = width * channels
    n = len(pcm) // frame
    raw = np.frombuffer(pcm[: n * frame], dtype=np.uint8).reshape(n, channels, width)[:, 0, :]
    x = _full_scale(raw, tag, bits)
    channel = f"channel 1 of {channels}" if channels > 1 else None
    return Decoded(x, float(rate), channel)


def _format_and_data(data: bytes) -> tuple[tuple[int, int, int, int], memoryview]:
    """((format tag, channels, rate [Hz], bits), the data chunk's bytes), walking the chunks."""
    fmt: tuple[int, int, int, int] | None = None  # (tag, channels, rate, bits)
    pcm: memoryview | None = None
    pos = 12
    view = memoryview(data)
    while pos + 8 <= len(data):
        chunk_id = bytes(data[pos : pos + 4])
        (size,) = struct.unpack_from("<I", data, pos + 4)
        body_at = pos + 8
        if chunk_id == b"fmt ":
            fmt = _fmt_chunk(data, body_at, size)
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
                    f"{available} are there. {TRUNCATED}"
                )
            pcm = view[body_at : body_at + size]
            break
        pos = body_at + size + (size & 1)  # chunks are padded to even length
    if fmt is None:
        raise RecordingError(
            f"The WAV header is cut short: no format ('fmt ') chunk was found. {TRUNCATED}"
        )
    if pcm is None:
        raise RecordingError(f"The WAV file has no data chunk (no samples). {TRUNCATED}")
    return fmt, pcm


def _fmt_chunk(data: bytes, body_at: int, size: int) -> tuple[int, int, int, int]:
    """(format tag, channels, rate [Hz], bits) of the 'fmt ' chunk (extensible: its sub-format)."""
    if size < 16 or body_at + 16 > len(data):
        raise RecordingError(
            f"The WAV header is cut short: its 'fmt ' chunk needs 16 bytes, but only "
            f"{max(0, min(size, len(data) - body_at))} are there. {TRUNCATED}"
        )
    tag, channels, rate, _, _, bits = struct.unpack_from("<HHIIHH", data, body_at)
    if tag == _WAVE_EXTENSIBLE:
        if size < 40 or body_at + 26 > len(data):
            raise RecordingError(
                f"The WAV header is cut short: its extensible 'fmt ' chunk is incomplete. "
                f"{TRUNCATED}"
            )
        (tag,) = struct.unpack_from("<H", data, body_at + 24)  # sub-format GUID's first 2 bytes
    return tag, channels, rate, bits


def _full_scale(raw: np.ndarray, tag: int, bits: int) -> np.ndarray:
    """Samples (n, width bytes) as float64 fractions of full scale (PCM) or as stored (float)."""
    n, width = raw.shape
    if tag == _WAVE_PCM:
        if width == 1:  # 8-bit WAV is unsigned, offset 128
            return (raw[:, 0].astype(np.float64) - 128.0) / 128.0
        if width in (2, 4):
            ints = np.ascontiguousarray(raw).view(f"<i{width}").reshape(-1)
            return ints.astype(np.float64) / float(1 << (bits - 1))
        if width == 3:
            # 24-bit: little-endian bytes into the top of an int32, then shift back (sign kept)
            wide = np.zeros((n, 4), dtype=np.uint8)
            wide[:, 1:] = raw
            shifted: np.ndarray = wide.view("<i4").reshape(-1) >> 8
            return shifted.astype(np.float64) / float(1 << 23)
        raise RecordingError(f"{bits}-bit PCM WAV is not supported; export 16, 24 or 32-bit.")
    if tag == _WAVE_FLOAT and width in (4, 8):
        return np.ascontiguousarray(raw).view(f"<f{width}").reshape(-1).astype(np.float64)
    raise RecordingError(
        f"WAV sample format {tag} with {bits} bits is not supported; export PCM (16, 24 or "
        f"32-bit) or 32-bit float."
    )
