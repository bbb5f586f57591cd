"""Signal features of acceleration records: rms, band-pass, spectra (MODEL.md section 4).

Pure functions on arrays; the sample rate is always a parameter. The same
band-pass serves the model's rms and the measurement pipeline, so simulated
and measured rms compare like with like.
"""

from __future__ import annotations

import numpy as np
from scipy import signal as _signal

__all__ = ["BANDPASS_ORDER", "bandpass", "rms"]

BANDPASS_ORDER = 4
"""Butterworth order of every band-pass here (as the shared data README's method)."""


def bandpass(
    x: np.ndarray, sample_rate_hz: float, band_hz: tuple[float, float], axis: int = -1
) -> np.ndarray:
    """Zero-phase Butterworth band-pass (``butter(..., output='sos')`` + ``sosfiltfilt``).

    Parameters
    ----------
    x : ndarray
        Samples; filtered along ``axis``.
    sample_rate_hz : float
        Sample rate [Hz].
    band_hz : (float, float)
        Pass band [lo, hi] in Hz, 0 < lo < hi < sample_rate_hz / 2.

    Returns
    -------
    ndarray
        The filtered samples, same shape as ``x``.
    """
    lo, hi = (float(b) for b in band_hz)
    nyquist = 0.5 * sample_rate_hz
    if not 0.0 < lo < hi < nyquist:
        raise ValueError(f"band {lo}-{hi} Hz must satisfy 0 < lo < hi < Nyquist ({nyquist} Hz)")
    sos = _signal.butter(BANDPASS_ORDER, [lo, hi], btype="bandpass", fs=sample_rate_hz, output="sos")
    return _signal.sosfiltfilt(sos, x, axis=axis)


def rms(
    x: np.ndarray,
    sample_rate_hz: float | None = None,
    band_hz: tuple[float, float] | None = None,
    axis: int = -1,
) -> np.ndarray:
    """rms = sqrt(mean((a - mean(a))^2)) with 1/N (MODEL.md section 4).

    With ``band_hz`` the mean-removed signal is band-passed first (:func:`bandpass`).

    Parameters
    ----------
    x : ndarray
        Samples along ``axis`` (e.g. acceleration [m/s^2]).
    sample_rate_hz : float, optional
        Needed only with ``band_hz``.
    band_hz : (float, float), optional
        Measurement band [Hz].

    Returns
    -------
    ndarray or float
        rms in the unit of ``x``, reduced along ``axis``.
    """
    x = np.asarray(x, dtype=float)
    centred = x - x.mean(axis=axis, keepdims=True)
    if band_hz is not None:
        if sample_rate_hz is None:
            raise ValueError("a band needs the sample rate")
        centred = bandpass(centred, sample_rate_hz, band_hz, axis=axis)
    return np.sqrt(np.mean(centred * centred, axis=axis))
