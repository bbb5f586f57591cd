"""Spectra of records: the ISO velocity bands and the amplitude spectrum (part of engine.signals).

:mod:`engine.signals` re-exports every public name here.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy import fft as _fft
from scipy import signal as _signal

from engine._records import as_records, float_or_array

__all__ = [
    "ISO_VELOCITY_BANDS_HZ",
    "amplitude_spectrum",
    "band_velocity_rms",
    "band_velocity_rms_centred",
]

ISO_VELOCITY_BANDS_HZ: dict[str, tuple[float, float]] = {
    "low": (50.0, 300.0),
    "medium": (300.0, 1800.0),
    "high": (1800.0, 10000.0),
}
"""ISO 15242-1 style velocity bands [Hz]: Low, Medium, High."""


def band_velocity_rms(
    samples_m_s2: NDArray[np.float64],
    sample_rate_hz: float,
    bands_hz: dict[str, tuple[float, float]] | None = None,
    axis: int = -1,
) -> dict[str, float | NDArray[np.float64] | None]:
    """Velocity rms in the ISO 15242-style bands, from acceleration [mm/s].

    The acceleration spectrum is integrated in the frequency domain,
    V(f) = A(f) / (i 2 pi f), and the band's mean square follows from
    Parseval's theorem on the one-sided spectrum of the whole record
    (rectangular window, no padding, so a sine on any bin in the band gives
    exactly A / (2 pi f) / sqrt(2)).

    Parameters
    ----------
    samples_m_s2 : ndarray
        Acceleration records along ``axis`` [m/s^2].
    sample_rate_hz : float
        Sample rate [Hz].
    bands_hz : dict, optional
        name -> (lo, hi) [Hz], each band half-open [lo, hi); default
        :data:`ISO_VELOCITY_BANDS_HZ` (``low`` 50-300, ``medium`` 300-1800,
        ``high`` 1800-10000 Hz).
    axis : int
        The axis of the samples (default -1).

    Returns
    -------
    dict
        name -> velocity rms [mm/s] (a float for a 1-D record, else one per
        record), or None when the band's upper edge is above the Nyquist
        frequency (not measurable at this sample rate).

    Examples
    --------
    1 m/s^2 at 100 Hz is a velocity of amplitude 1 / (2 pi 100) m/s, rms 1.1254 mm/s:

    >>> t = np.arange(5000) / 5000.0
    >>> v = band_velocity_rms(np.sin(2 * np.pi * 100 * t), 5000.0)
    >>> round(v["low"], 4), round(v["medium"], 4), v["high"]
    (1.1254, 0.0, None)
    """
    a = as_records(samples_m_s2, axis)
    return band_velocity_rms_centred(a - a.mean(axis=-1, keepdims=True), sample_rate_hz, bands_hz)


def _bin_at_or_above(f_hz: float, step_hz: float, size: int) -> int:
    """The first k in [0, size] with k * step_hz >= f_hz: ``searchsorted(freq, f, "left")``
    on freq = arange(size) * step_hz, found without building freq (same float products)."""
    k = min(max(math.ceil(f_hz / step_hz), 0), size)
    while k > 0 and (k - 1) * step_hz >= f_hz:
        k -= 1
    while k < size and k * step_hz < f_hz:
        k += 1
    return k


def band_velocity_rms_centred(
    centred: NDArray[np.float64],
    sample_rate_hz: float,
    bands_hz: dict[str, tuple[float, float]] | None = None,
) -> dict[str, float | NDArray[np.float64] | None]:
    """:func:`band_velocity_rms` of records whose mean is removed already (float64, samples last).

    Only the bins inside a band are squared and weighted (the default bands
    end at 10 kHz, 39 % of the bins at 51.2 kHz); ``centred`` is not changed.
    """
    fs = float(sample_rate_hz)
    if not fs > 0:
        raise ValueError(f"sample rate must be > 0 Hz, got {sample_rate_hz}")
    bands = ISO_VELOCITY_BANDS_HZ if bands_hz is None else bands_hz
    n = centred.shape[-1]
    nyquist = 0.5 * fs
    size = n // 2 + 1  # bins of the one-sided spectrum
    step = fs / n  # freq[k] = k * step, as rfftfreq(n, 1/fs)
    spectrum = None
    out: dict[str, float | NDArray[np.float64] | None] = {}
    for name, (lo, hi) in bands.items():
        if hi > nyquist:
            out[name] = None  # not measurable: do not pretend it is zero
            continue
        if spectrum is None:
            spectrum = _fft.rfft(centred, axis=-1)
        # half-open [lo, hi): a line exactly on a shared edge counts in one band only
        i0 = _bin_at_or_above(lo, step, size)
        i1 = _bin_at_or_above(hi, step, size)
        band = spectrum[..., i0:i1]
        power = band.real * band.real + band.imag * band.imag
        omega = np.arange(i0, i1) * step * (2.0 * np.pi)
        # |V|^2 = |A|^2 / (2 pi f)^2; one-sided Parseval: mean square =
        # (2 / N^2) sum |X_k|^2 over 0 < k < N/2; the Nyquist bin (even N) is
        # not mirrored, so it counts once.
        total = 2.0 * np.einsum("...i,i->...", power, 1.0 / (omega * omega))
        if n % 2 == 0 and i1 == size and i1 > i0:
            total = total - power[..., -1] / (omega[-1] * omega[-1])
        out[name] = float_or_array(1e3 * np.sqrt(total / (n * n)))  # m/s -> mm/s
    return out


def amplitude_spectrum(
    x: NDArray[np.float64], fs: float, window: str | None = "hann", axis: int = -1
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Single-sided amplitude spectrum, amplitude-correct for a sine.

    amplitude_k = 2 |X_k| / sum(w) for 0 < f < Nyquist (DC and Nyquist not
    doubled), X = FFT(w (x - mean x)): a sine of amplitude A on a bin shows
    its peak A at its frequency whatever the window.

    Parameters
    ----------
    x : ndarray
        Records along ``axis`` (unit u).
    fs : float
        Sample rate [Hz].
    window : str or None
        A ``scipy.signal.get_window`` name (default Hann); None: rectangular.
    axis : int
        The axis of the samples (default -1); the spectrum runs along it.

    Returns
    -------
    freq_hz : ndarray
        Bin frequencies [Hz], resolution fs / N.
    amplitude : ndarray
        Peak amplitude per bin [u], shaped like ``x`` with N // 2 + 1 bins along ``axis``.

    Examples
    --------
    >>> t = np.arange(1000) / 1000.0
    >>> freq, amp = amplitude_spectrum(2.5 * np.sin(2 * np.pi * 50 * t), 1000.0)
    >>> float(freq[np.argmax(amp)]), round(float(amp.max()), 6)
    (50.0, 2.5)
    """
    r = as_records(x, axis)
    n = r.shape[-1]
    w = np.ones(n) if window is None else _signal.get_window(window, n, fftbins=True)
    spectrum = np.abs(_fft.rfft((r - r.mean(axis=-1, keepdims=True)) * w, axis=-1, workers=-1))
    amplitude = spectrum * (2.0 / np.sum(w))  # coherent gain of the window
    amplitude[..., 0] *= 0.5  # DC has no negative-frequency twin
    if n % 2 == 0:
        amplitude[..., -1] *= 0.5  # nor has the Nyquist bin
    return _fft.rfftfreq(n, 1.0 / fs), np.moveaxis(amplitude, -1, axis)
