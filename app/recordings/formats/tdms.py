"""NI TDMS recordings (npTDMS): one channel, its rate from ``wf_increment`` when stored."""

from __future__ import annotations

import io
from typing import Any

import numpy as np

from app.recordings.formats._decoded import Decoded, RecordingError


def decode(data: bytes, variable: str | None) -> Decoded:
    """One channel of a TDMS file and its rate.

    Parameters
    ----------
    data : bytes
        The file's bytes.
    variable : str or None
        The channel, ``name`` or ``group/name``; None: the first non-empty numeric one.

    Returns
    -------
    Decoded
        The channel's samples; ``rate_hz`` [Hz] = 1 / ``wf_increment`` [s] when the
        channel has one, else None; ``channel`` ``group/name``.

    Raises
    ------
    RecordingError
        Not TDMS, damaged, no such channel (``field="variable"``), not numeric, or a
        ``wf_increment`` that is not a positive time step.
    """
    if not data.startswith(b"TDSm"):
        raise RecordingError(
            "This is not a TDMS file (it lacks the 'TDSm' lead-in). Check the file, or send it "
            "with its real format's extension or content type."
        )
    group, channel, values = _channel(data, variable)
    if values.dtype.kind not in "iuf":
        raise RecordingError(
            f"TDMS channel {group}/{channel.name} is not numeric ({values.dtype})."
        )
    inc = channel.properties.get("wf_increment")
    if inc is not None and not float(inc) > 0:
        raise RecordingError(
            f"TDMS channel {group}/{channel.name} has wf_increment {inc!r} s, which is not a "
            f"positive time step. Fix the acquisition's time step, or remove it and give the "
            f"sample rate.",
            field="sample_rate_hz",
        )
    rate = 1.0 / float(inc) if inc is not None else None  # wf_increment is the time step [s]
    return Decoded(values.reshape(-1), rate, f"{group}/{channel.name}")


def _channel(data: bytes, variable: str | None) -> tuple[str, Any, np.ndarray]:
    """(group name, channel, values) of the named channel, or of the first numeric one."""
    # npTDMS takes a while to import: only when a TDMS file comes.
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
    return found
