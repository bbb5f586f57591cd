"""One recording's features and its envelope spectrum's lines, as a plain dict.

The ingest features (rms, peak, crest factor, kurtosis, ISO velocity bands),
then the envelope spectrum (kurtosis-selected band unless one is given): the
kinematic fault lines scored as the shared data README does, and the strongest
peaks named by the characteristic frequency they match. The bytes are read by
:func:`app.recordings.formats.parse_recording`, exactly as the service reads an
upload. Pure: bytes and parameters in, a JSON-safe dict out; no files, no database.

What ``bearing-screen inspect`` prints and writes with ``--json``; the messages
name that command's options for the parameters they set (``speed_rpm`` is
``--speed-rpm``, ``band_hz`` ``--band``, ``n_peaks`` ``--peaks``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.recordings.formats import MAX_SPEED_RPM, ParsedRecording, parse_recording
from engine import finite_json, signals
from engine.design import BearingDesign, characteristic_frequencies

__all__ = ["inspect_recording"]


def _shaft_speed(speed_rpm: float | None, rec: ParsedRecording) -> float:
    """The speed given, else the file's own; refused outside the REST API's range."""
    speed = speed_rpm if speed_rpm is not None else rec.speed_rpm
    if speed is None:
        raise ValueError(
            "the shaft speed is needed to name the envelope lines: give --speed-rpm "
            "(the file stores no X###RPM variable)"
        )
    if not 0 < speed <= MAX_SPEED_RPM:
        # inf used to pass `> 0` and then exhaust memory naming envelope lines.
        raise ValueError(
            f"the shaft speed must be > 0 and <= {MAX_SPEED_RPM:g} rpm (as the REST API's "
            f"speed_rpm), got {speed}; give --speed-rpm"
        )
    return float(speed)


def _check_signal(x: np.ndarray, fs: float, band_hz: tuple[float, float] | None) -> None:
    """Refuse a recording with no vibration, and a band that does not fit its sample rate."""
    if float(np.ptp(x)) == 0.0:
        raise ValueError(
            f"every one of the {x.size} samples is {float(x[0]):g}: the recording holds no "
            "vibration (a disconnected sensor or the wrong channel); nothing to analyse"
        )
    if band_hz is not None and not 0 < band_hz[0] < band_hz[1] < fs / 2:
        raise ValueError(
            f"--band {band_hz[0]:g}:{band_hz[1]:g}: the envelope band needs 0 < LO < HI < "
            f"{fs / 2:g} Hz (half the sample rate of {fs:g} Hz)"
        )


def _envelope(
    rec: ParsedRecording,
    design: BearingDesign,
    speed: float,
    band_hz: tuple[float, float] | None,
    n_peaks: int,
) -> dict[str, Any]:
    """The envelope band, its strongest peaks, the fault lines and the README's verdict."""
    freq, amp, band = signals.envelope_spectrum(rec.samples_m_s2, rec.sample_rate_hz, band_hz)
    lines = signals.characteristic_amplitudes(freq, amp, design, speed, harmonics=3)
    peaks = signals.envelope_peaks(freq, amp, design, speed, n=n_peaks)
    return {
        "envelope_band_hz": [band[0], band[1]],
        "envelope_peaks": [
            {k: p[k] for k in ("frequency_hz", "amplitude", "match", "prominence_db")}
            for p in peaks
        ],
        "fault_lines": {
            k: {x: v[x] for x in ("target_hz", "frequency_hz", "amplitude", "prominence_db")}
            for k, v in lines.items()
        },
        "fault_line": signals.fault_line_verdict(lines),
    }


def inspect_recording(
    data: bytes,
    *,
    filename: str | None = None,
    sample_rate_hz: float | None = None,
    speed_rpm: float | None = None,
    units: str = "m/s^2",
    variable: str | None = None,
    design: BearingDesign | None = None,
    band_hz: tuple[float, float] | None = None,
    n_peaks: int = 10,
) -> dict[str, Any]:
    """Features and envelope lines of one recording, as the ``--json`` output.

    Parameters
    ----------
    data : bytes
        The recording file's bytes.
    filename : str, optional
        For the format (extension).
    sample_rate_hz : float, optional
        [Hz], for formats that do not store it.
    speed_rpm : float, optional
        Shaft speed [rpm]; default the file's own (CWRU ``X###RPM``).
    units : str
        ``m/s^2`` or ``g``.
    variable : str, optional
        .mat variable / TDMS channel.
    design : BearingDesign, optional
        Default: the Table 1 design.
    band_hz : (float, float), optional
        Envelope band [Hz]; default kurtosis-selected.
    n_peaks : int
        Envelope peaks to report.

    Returns
    -------
    dict
        ``rms_m_s2``, ``band_velocity_rms_mm_s``, ``crest_factor``, ``kurtosis``,
        ``envelope_band_hz``, ``envelope_peaks`` (strongest first) and, besides,
        ``peak_m_s2``, ``sample_rate_hz``, ``speed_rpm``, ``n_samples``,
        ``channel``, ``characteristic_frequencies_hz``, ``fault_lines``,
        ``fault_line`` (the README's verdict). NaN and infinity are None.

    Raises
    ------
    RecordingError
        The file cannot be read.
    ValueError
        No shaft speed, or a band that does not fit the sample rate.
    """
    design = BearingDesign() if design is None else design
    rec = parse_recording(
        data, filename=filename, sample_rate_hz=sample_rate_hz, units=units, variable=variable
    )
    speed = _shaft_speed(speed_rpm, rec)
    if n_peaks < 1:
        raise ValueError(f"--peaks must be a whole number >= 1, got {n_peaks}")
    fs = rec.sample_rate_hz
    _check_signal(rec.samples_m_s2, fs, band_hz)
    features = signals.recording_features(rec.samples_m_s2, fs)
    envelope = _envelope(rec, design, speed, band_hz, n_peaks)
    cf = {k: float(v) for k, v in characteristic_frequencies(design, speed).items()}
    out = {
        "rms_m_s2": features["rms_m_s2"],
        "band_velocity_rms_mm_s": features["band_velocity_rms_mm_s"],
        "crest_factor": features["crest_factor"],
        "kurtosis": features["kurtosis"],
        "envelope_band_hz": envelope["envelope_band_hz"],
        "envelope_peaks": envelope["envelope_peaks"],
        "peak_m_s2": features["peak_m_s2"],
        "sample_rate_hz": fs,
        "speed_rpm": speed,
        "n_samples": int(rec.samples_m_s2.size),
        "source_format": rec.source_format,
        "channel": rec.channel,
        "characteristic_frequencies_hz": {**cf, "2xbsf": 2 * cf["bsf"], "shaft": speed / 60.0},
        "fault_lines": envelope["fault_lines"],
        "fault_line": envelope["fault_line"],
    }
    report: dict[str, Any] = finite_json(out)
    return report
