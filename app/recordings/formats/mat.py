"""MATLAB ``.mat`` recordings (v4-v7, scipy.io): one vector, a scalar rate, a CWRU ``X###RPM``."""

from __future__ import annotations

import io
import re
from typing import Any

import numpy as np

from app.recordings.formats._common import Decoded, RecordingError, vector_or_none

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
    try:
        contents = scipy.io.loadmat(io.BytesIO(data))
    except Exception as exc:  # scipy raises ValueError, TypeError, OSError on damage
        raise RecordingError(
            f"The .mat file cannot be read ({type(exc).__name__}: {exc}). It is cut short or not "
            f"a MATLAB file; save it again with save(name, '-v7')."
        ) from None
    return {k: v for k, v in contents.items() if not k.startswith("__")}
