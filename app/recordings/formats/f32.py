"""Raw float32 little-endian recordings (``application/octet-stream``): samples only, no rate."""

from __future__ import annotations

import numpy as np

from app.recordings.formats._decoded import Decoded, RecordingError


def decode(data: bytes) -> Decoded:
    """The samples of a raw float32 little-endian file (it stores no sample rate).

    Parameters
    ----------
    data : bytes
        4 bytes per sample.

    Returns
    -------
    Decoded
        The samples (a float32 view into ``data``), ``rate_hz`` None.

    Raises
    ------
    RecordingError
        The length is not a multiple of 4.
    """
    if len(data) % 4:
        raise RecordingError(
            f"A raw float32 file holds 4 bytes per sample, but this one has {len(data)} bytes "
            f"(not a multiple of 4). It is cut short or not raw float32 little-endian; export "
            f"it again."
        )
    return Decoded(np.frombuffer(data, dtype="<f4"), None, None)
