"""MATLAB ``.mat`` recordings (v4-v7, scipy.io): one vector, a scalar rate, a CWRU ``X###RPM``."""

from __future__ import annotations

import io
import re
import struct
import zlib
from typing import Any

import numpy as np

from app.recordings.formats._decoded import Decoded, RecordingError, vector_or_none

MAX_MAT_INFLATED_BYTES = 64 << 20
"""Most bytes the compressed variables of one .mat file may inflate to (a zlib bomb: scipy
would inflate each whole); the same 64 MiB as a lot zip's recording by default."""
_MI_COMPRESSED = 15  # MATLAB 5 "miCOMPRESSED" element (MAT-File Format, Table 1-1)

_RATE_VARIABLES = {"fs", "sample_rate", "sample_rate_hz", "samplerate", "sampling_rate", "sr"}
_RPM_VARIABLE = re.compile(r"^X\d+RPM$")


def decode(data: bytes, variable: str | None) -> Decoded:
    """One vector variable of a .mat file, its sample rate and shaft speed when stored.

    Parameters
    ----------
    data : bytes
        The file's bytes (MATLAB v4 to v7; v7.3 is HDF5 and refused).
    variable : str or None
        The vector to read; None: a CWRU drive-end ``*_DE_time``, else the first vector.

    Returns
    -------
    Decoded
        The vector; ``rate_hz`` [Hz] from a scalar ``fs`` (or ``sample_rate``, ...)
        variable, else None; ``channel`` the variable's name; ``speed_rpm`` from a
        CWRU ``X###RPM`` scalar, else None.

    Raises
    ------
    RecordingError
        v7.3, damaged, no vector, or no such variable (``field="variable"``).
    """
    variables = _variables(data)
    vectors = {
        k: vec
        for k, v in variables.items()
        if isinstance(v, np.ndarray) and (vec := vector_or_none(v)) is not None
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
    return Decoded(vectors[name], rate, name, speed)


def _variables(data: bytes) -> dict[str, Any]:
    """The file's variables by name (scipy.io.loadmat, without its ``__header__`` entries)."""
    # scipy.io takes a while to import: only when a .mat file comes.
    import scipy.io

    if data.startswith(b"\x89HDF") or data[512:516] == b"\x89HDF":
        raise RecordingError(
            "This is a MATLAB v7.3 (HDF5) file, which is not supported. Save it again in MATLAB "
            "with save(name, '-v7')."
        )
    _check_inflated_size(data)
    try:
        contents = scipy.io.loadmat(io.BytesIO(data))
    except Exception as exc:  # scipy raises ValueError, TypeError, OSError on damage
        raise RecordingError(
            f"The .mat file cannot be read ({type(exc).__name__}: {exc}). It is cut short or not "
            f"a MATLAB file; save it again with save(name, '-v7')."
        ) from None
    return {k: v for k, v in contents.items() if not k.startswith("__")}


def _check_inflated_size(data: bytes, limit: int = MAX_MAT_INFLATED_BYTES) -> None:
    """Refuse a MATLAB 5 file whose compressed variables inflate past ``limit`` bytes.

    Walks the top-level elements (a 128-byte header, then tag = type, size; MAT-File
    Format, "Data Element Format") and inflates each miCOMPRESSED one 1 MiB at a time,
    counting, without keeping what comes out.
    """
    if len(data) < 136 or data[126:128] not in (b"IM", b"MI"):
        return  # MATLAB 4 (no compression) or damaged: scipy says what is wrong
    order = "<" if data[126:128] == b"IM" else ">"
    pos, inflated = 128, 0
    while pos + 8 <= len(data):
        kind, size = struct.unpack_from(f"{order}II", data, pos)
        if kind >> 16:  # a "small data element" packs its size in the tag's upper half
            pos += 8
            continue
        if kind == _MI_COMPRESSED:
            inflated += _inflated_size(data[pos + 8 : pos + 8 + size], limit - inflated)
        pos += 8 + size + (0 if kind == _MI_COMPRESSED else -size % 8)


def _inflated_size(stream: bytes, budget: int) -> int:
    inflater = zlib.decompressobj()
    total, rest = 0, stream
    try:
        while rest and not inflater.eof:
            total += len(inflater.decompress(rest, 1 << 20))
            rest = inflater.unconsumed_tail
            if total > budget:
                raise RecordingError(
                    f"The .mat file's compressed variables inflate to more than "
                    f"{MAX_MAT_INFLATED_BYTES >> 20} MiB (a recording is smaller); save the "
                    "recording alone with save(name, 'x', '-v7'), or send it as .f32 or .npy."
                )
    except zlib.error:
        return total  # damaged: scipy's own error says so
    return total
